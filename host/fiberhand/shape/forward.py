"""Forward model: Bishop-frame curvature and Bragg wavelengths of an arbitrary 3D curve.

The simulator uses this to turn a known fiber path into interrogator
readings; the tests use it as the partner of the reconstruction. Method:

1. interpolate the points with a not-a-knot cubic spline x(u) in cumulative
   chord length u (any parametrisation of the input is fine);
2. sample it finely (at most ``max_step_mm`` apart), get arc length by
   4-point Gauss-Legendre quadrature of |x'(u)| per fine interval;
3. tangent T = x'/|x'|, curvature vector (x'' - (x''.T) T) / |x'|^2;
4. transport N1 along the fine samples by the double-reflection rule
   (Wang, Juettler, Zheng, Liu 2008, "Computation of rotation minimizing
   frames", Algorithm 1), whose global error is O(h^4); N2 = T x N1;
5. k1 = kappa . N1, k2 = kappa . N2.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from fiberhand.glove import FiberSpec
from fiberhand.shape.bishop import prefix_products
from fiberhand.shape.curvature import wavelengths_from_curvature

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Tolerance on "the curve is as long as the fiber" (relative to fiber length).
LENGTH_TOLERANCE = 1e-6

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)


@dataclass(frozen=True)
class CurveCurvature:
    """Bishop frame and curvature of a curve on a fine sampling that contains the input points."""

    arclength_mm: FloatArray  # (F,) from the curve's first point
    k1k2: FloatArray  # (F, 2) 1/mm, components along N1, N2
    tangent: FloatArray  # (F, 3)
    n1: FloatArray  # (F, 3) unit, parallel transported from initial_n1
    n2: FloatArray  # (F, 3) T x N1
    input_index: IntArray  # (M,) position of each input point in the fine sampling
    points_mm: FloatArray  # (F, 3) the spline's points at the fine samples

    @property
    def length_mm(self) -> float:
        return float(self.arclength_mm[-1])

    @functools.cached_property
    def _k1k2_spline(self) -> CubicSpline:
        return CubicSpline(self.arclength_mm, self.k1k2, axis=0)

    @functools.cached_property
    def _points_spline(self) -> CubicSpline:
        # Built once per curve: a cached tunnel's curve is sampled every fiber frame.
        return CubicSpline(self.arclength_mm, self.points_mm, axis=0)

    def k1k2_at(self, arclength_mm: ArrayLike) -> FloatArray:
        """(k1, k2) at arbitrary arc lengths (cubic spline on the fine sampling), shape (..., 2).

        Raises ValueError outside [0, length_mm].
        """
        return self._at(self._k1k2_spline, arclength_mm)

    def point_at(self, arclength_mm: ArrayLike) -> FloatArray:
        """Points of the curve at arbitrary arc lengths, shape (..., 3), as :meth:`k1k2_at`."""
        return self._at(self._points_spline, arclength_mm)

    def _at(self, spline: CubicSpline, arclength_mm: ArrayLike) -> FloatArray:
        s = np.asarray(arclength_mm, dtype=np.float64)
        if np.any(s < 0.0) or np.any(s > self.length_mm) or not np.all(np.isfinite(s)):
            raise ValueError(f"arc lengths must lie in [0, {self.length_mm:.6g}] mm")
        result: FloatArray = spline(s)
        return result


def curvature_from_curve(points: ArrayLike, initial_n1: ArrayLike, *,
                         max_step_mm: float = 0.1) -> CurveCurvature:
    """Bishop-frame curvature (k1, k2) along a densely sampled 3D curve.

    Parameters
    ----------
    points:
        (M, 3) mm, M >= 4, in order along the curve; any parametrisation
        (need not be arc length); consecutive points distinct.
    initial_n1:
        (3,) direction of N1 at the first point; its component along the
        initial tangent is removed and it is normalised (it must not be
        nearly parallel to the tangent). N2 = T x N1.
    max_step_mm:
        Upper bound of the fine sampling step used for arc length and
        transport.

    The accuracy is set by how well a cubic spline through ``points``
    represents the curve (curvature error ~ h^2 for spacing h); the transport
    and quadrature errors are O(max_step^4). Cost: O(F log F) for
    F ~ length / max_step fine samples, all vectorised.
    Raises ValueError on bad shapes, non-finite or repeated points, or a bad
    ``initial_n1``.
    """
    x = np.asarray(points, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] < 4:
        raise ValueError(f"points must have shape (M, 3) with M >= 4, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("points must be finite")
    n1_in = np.asarray(initial_n1, dtype=np.float64)
    if n1_in.shape != (3,) or not np.all(np.isfinite(n1_in)):
        raise ValueError(f"initial_n1 must be a finite (3,) vector, got shape {n1_in.shape}")
    if not (math.isfinite(max_step_mm) and max_step_mm > 0.0):
        raise ValueError(f"max_step_mm must be positive, got {max_step_mm!r}")
    chords = np.linalg.norm(np.diff(x, axis=0), axis=1)
    if np.any(chords <= 1e-9 * max(float(chords.max()), 1e-300)):
        raise ValueError("consecutive points must be distinct")

    u = np.concatenate([[0.0], np.cumsum(chords)])
    spline = CubicSpline(u, x, axis=0, bc_type="not-a-knot")
    d1, d2 = spline.derivative(1), spline.derivative(2)

    n_sub = max(1, math.ceil(float(chords.max()) / max_step_mm))
    frac = np.arange(n_sub) / n_sub
    uf = np.concatenate([(u[:-1, None] + chords[:, None] * frac).ravel(), [u[-1]]])
    input_index = np.arange(x.shape[0], dtype=np.int64) * n_sub

    # Arc length: Gauss-Legendre on every fine interval.
    half = 0.5 * np.diff(uf)
    mid = 0.5 * (uf[1:] + uf[:-1])
    nodes = mid[:, None] + half[:, None] * _GAUSS_X
    speed_nodes = np.linalg.norm(d1(nodes.ravel()), axis=1).reshape(nodes.shape)
    seg = half * (speed_nodes @ _GAUSS_W)
    s = np.concatenate([[0.0], np.cumsum(seg)])

    pos = spline(uf)
    v = d1(uf)
    acc = d2(uf)
    speed = np.linalg.norm(v, axis=1)
    if np.any(speed <= 0.0):
        raise ValueError("the interpolating spline has a cusp; sample the curve more densely")
    t = v / speed[:, None]
    kappa = (acc - np.sum(acc * t, axis=1)[:, None] * t) / (speed * speed)[:, None]

    n1_0 = n1_in - np.dot(n1_in, t[0]) * t[0]
    norm0 = float(np.linalg.norm(n1_0))
    if norm0 < 1e-6 * max(float(np.linalg.norm(n1_in)), 1e-300) or norm0 == 0.0:
        raise ValueError("initial_n1 is (nearly) parallel to the curve's initial tangent")
    n1_0 /= norm0

    # Double reflection (Wang et al. 2008, Alg. 1) as one rotation per step:
    # H1 reflects in the plane normal to the chord, H2 in the plane normal to
    # T_{i+1} - H1 T_i; M_i = H2 H1 maps (T_i, N_i) to (T_{i+1}, N_{i+1}).
    v1 = np.diff(pos, axis=0)
    h1 = _householders(v1)
    t_l = np.einsum("nij,nj->ni", h1, t[:-1])
    h2 = _householders(t[1:] - t_l)
    steps = h2 @ h1
    transport = prefix_products(steps, left=True)  # transport[i] = M_i ... M_0
    n1 = np.empty_like(t)
    n1[0] = n1_0
    n1[1:] = transport @ n1_0
    # Remove the O(rounding) drift from T so the frame stays orthonormal.
    n1 -= np.sum(n1 * t, axis=1)[:, None] * t
    n1 /= np.linalg.norm(n1, axis=1)[:, None]
    n2 = np.cross(t, n1)

    k1k2 = np.column_stack([np.sum(kappa * n1, axis=1), np.sum(kappa * n2, axis=1)])
    return CurveCurvature(arclength_mm=s, k1k2=k1k2, tangent=t, n1=n1, n2=n2,
                          input_index=input_index, points_mm=pos)


def _householders(v: FloatArray) -> FloatArray:
    """Reflections I - 2 v v^T / (v.v) per row of v; the identity where v is ~0."""
    c = np.sum(v * v, axis=1)
    scale = np.where(c > 1e-30, 2.0 / np.where(c > 1e-30, c, 1.0), 0.0)
    h = np.broadcast_to(np.eye(3), (v.shape[0], 3, 3)).copy()
    h -= scale[:, None, None] * v[:, :, None] * v[:, None, :]
    return h


def wavelengths_from_curve(
    points: ArrayLike,
    initial_n1: ArrayLike,
    fiber: FiberSpec,
    temperature_delta_k: ArrayLike = 0.0,
    axial_strain: ArrayLike = 0.0,
    *,
    max_step_mm: float = 0.1,
) -> FloatArray:
    """Bragg wavelengths (3, n_gratings) in pm of a fiber laid along a curve.

    The curve's first point is shape index 0 (the proximal-most grating);
    grating k is evaluated at :attr:`FiberSpec.grating_arclength_mm` [k]
    measured along the curve from there, so the curve must be at least
    ``fiber.length_mm`` long (extra length beyond the distal grating is
    ignored). ``initial_n1`` fixes the fiber's roll (direction of N1 at the
    start); see :func:`curvature_from_curve`. Temperature and axial strain
    (scalars or per grating) add the same shift to all cores:
    ``lambda = lambda_nominal (1 + gauge (eps_bend + axial) + thermal dT)``.
    Raises ValueError for a curve shorter than the fiber or bad input.
    """
    k = grating_curvature_from_curve(points, initial_n1, fiber, max_step_mm=max_step_mm)
    return wavelengths_from_curvature(k, fiber, temperature_delta_k, axial_strain)


def grating_curvature_from_curve(points: ArrayLike, initial_n1: ArrayLike, fiber: FiberSpec, *,
                                 max_step_mm: float = 0.1) -> FloatArray:
    """The curve's Bishop curvature (n_gratings, 2) in 1/mm at each grating (0 = distal):
    the geometric half of `wavelengths_from_curve` (same arguments and errors)."""
    curve = curvature_from_curve(points, initial_n1, max_step_mm=max_step_mm)
    s = fiber.grating_arclength_mm
    need = float(s.max())
    if curve.length_mm < need * (1.0 - LENGTH_TOLERANCE):
        raise ValueError(f"the curve is {curve.length_mm:.6g} mm long but the gratings span "
                         f"{need:.6g} mm")
    return curve.k1k2_at(np.minimum(s, curve.length_mm))
