"""Analytic test curves with their exact Bishop curvature (test oracles, also handy for the simulator).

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
        + (r * (1.0 - np.cos(s / r)))[:, None] * u
    k = np.tile(u[1:] / r, (s.size, 1))
    return points, k
