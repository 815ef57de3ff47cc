"""Analytic test curves with their exact Bishop curvature (test oracles; handy for the simulator).

Every curve is returned in the fiber's local frame at s = 0: origin at the
start, T = +x, N1 = +y, N2 = +z, parametrised by arc length s (mm).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def helix(curvature_per_mm: float, torsion_per_mm: float, arclength_mm: ArrayLike,
          phase_rad: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """Points (n, 3) and Bishop curvature (n, 2) of a circular helix.

    With N1(0) = cos(c) N - sin(c) B (Frenet N, B at s = 0, c = ``phase_rad``)
    the Bishop frame satisfies N1' = -k1 T, and the curvature is
    ``kappa (cos(tau s + c), sin(tau s + c))``.
    """
    kappa, tau = float(curvature_per_mm), float(torsion_per_mm)
    s = np.asarray(arclength_mm, dtype=np.float64)
    denom = kappa * kappa + tau * tau
    radius, pitch = kappa / denom, tau / denom  # helix x = (a cos t, a sin t, b t)
    c_len = np.hypot(radius, pitch)  # ds/dt
    t = s / c_len
    world = np.column_stack([radius * np.cos(t), radius * np.sin(t), pitch * t])
    tangent0 = np.array([0.0, radius, pitch]) / c_len
    normal0 = np.array([-1.0, 0.0, 0.0])
    binormal0 = np.cross(tangent0, normal0)
    n1 = np.cos(phase_rad) * normal0 - np.sin(phase_rad) * binormal0
    n2 = np.cross(tangent0, n1)
    rot = np.vstack([tangent0, n1, n2])  # rows: local axes in world
    local = (world - np.array([radius, 0.0, 0.0])) @ rot.T  # world point at s = 0 is (a, 0, 0)
    theta = tau * s + phase_rad
    k = np.column_stack([kappa * np.cos(theta), kappa * np.sin(theta)])
    return local, k


def planar_arc(radius_mm: float, bend_angle_rad: float,
               arclength_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Points (n, 3) and constant Bishop curvature (n, 2) of a circular arc.

    The arc bends towards ``cos(a) N1 + sin(a) N2`` (a = ``bend_angle_rad``);
    ``radius_mm = inf`` gives a straight line.
    """
    s = np.asarray(arclength_mm, dtype=np.float64)
    u = np.array([0.0, np.cos(bend_angle_rad), np.sin(bend_angle_rad)])
    if np.isinf(radius_mm):
        points = s[:, None] * np.array([1.0, 0.0, 0.0])
        k = np.zeros((s.size, 2))
        return points, k
    r = float(radius_mm)
    points = (r * np.sin(s / r))[:, None] * np.array([1.0, 0.0, 0.0]) \
        + (2.0 * r * np.sin(0.5 * s / r) ** 2)[:, None] * u  # r (1 - cos), no cancellation
    k = np.tile(u[1:] / r, (s.size, 1))
    return points, k


def random_smooth_curve(
    seed: int, n_samples: int = 700, length_scale_mm: float = 275.0,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A random smooth, non-planar curve (curvature below ~0.05 /mm), for round trips.

    ``x`` runs along the curve's length with sinusoidal y, z wiggles of
    130-300 mm period. Returns ``(samples, fine_points, fine_arclength_mm)``:
    ``samples`` (n_samples, 3) are taken at a deliberately non-uniform
    parameter (not arc length), and the fine table (~0.7 um apart, arc length
    by summed chords) is the geometric oracle for positions at given arc
    lengths (see :func:`points_at_arclength`). Not a local-frame curve: the
    caller expresses it in the local frame it wants.
    """
    rng = np.random.default_rng(seed)
    period = rng.uniform(130.0, 300.0, size=(2, 3))
    amp = rng.uniform(4.0, 12.0, size=(2, 3))
    phase = rng.uniform(0.0, 2.0 * np.pi, size=(2, 3))

    def curve(t: FloatArray) -> FloatArray:
        x = t * length_scale_mm
        wig = [np.sum(amp[i] * np.sin(2.0 * np.pi * x[:, None] / period[i] + phase[i]), axis=1)
               for i in range(2)]
        return np.column_stack([x + 2.0 * np.sin(3.0 * t), wig[0], wig[1]])

    fine = curve(np.linspace(0.0, 1.0, 400_001))
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fine, axis=0), axis=1))])
    samples = curve(np.linspace(0.0, 1.0, n_samples) ** 1.1)
    return samples, fine, s


def points_at_arclength(fine_points: FloatArray, fine_arclength_mm: FloatArray,
                        at_mm: ArrayLike, initial_n1: ArrayLike) -> FloatArray:
    """Points of a finely tabulated curve at arc lengths, in its local frame at s = 0.

    Local frame: origin at the first point, T = +x (the first chord), N1 = +y
    (``initial_n1`` made normal to T), N2 = T x N1.
    """
    s = np.asarray(at_mm, dtype=np.float64)
    t0 = fine_points[1] - fine_points[0]
    t0 /= np.linalg.norm(t0)
    n1 = np.asarray(initial_n1, dtype=np.float64)
    n1 = n1 - np.dot(n1, t0) * t0
    n1 /= np.linalg.norm(n1)
    rot = np.vstack([t0, n1, np.cross(t0, n1)])
    p = np.column_stack([np.interp(s, fine_arclength_mm, fine_points[:, i]) for i in range(3)])
    result: FloatArray = (p - fine_points[0]) @ rot.T
    return result
