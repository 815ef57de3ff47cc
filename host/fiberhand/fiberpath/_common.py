"""Definitions the fiber routes share (the rod route and the spline it replaced)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dgtsv

FloatArray = NDArray[np.float64]

#: Length of the straight run along the distal phalanx behind the distal
#: grating (mm): longer than the paper's 5-sample direction baseline.
DISTAL_RUN_MM = 6.0
#: Dense sampling step of the path before arc-length resampling (mm). The
#: chord of a 0.2 mm step on the tightest wrap (about 8 mm radius) is 0.6 um
#: off the arc; measured against 0.05 mm: points within 0.3 um.
DENSE_STEP_MM = 0.2


@dataclass(frozen=True)
class FiberRoute:
    """A fiber's centerline for one pose, in the hub frame.

    points_mm (n_points, 3): index 0 proximal, n_points-1 the distal grating.
    tunnel_start_mm: arc position (in fiber samples from index 0) of the
        tunnel's first point (its outlet end); registration's 1 mm start index
        should find round(tunnel_start_mm).
    complete: False when the fiber's sensed length ends inside the tunnel
        (the outlet end of the tunnel is not covered).
    converged: False when the rod solve stopped at its iteration bound.
    rod_nodes_mm (N + 1, 3): the rod's nodes from the end of the distal run
        to its clamp in the hub's bore (the tunnel entrance with the rigid
        clamp, ``bore_mm=0``; None for the spline route); a warm start.
    loops_mm: role ("intermediate", "proximal") -> (3,) hub frame: where each
        fabric loop's centre sits once the rod has pushed it (its rest
        locator plus the spring's displacement, `rod.displaced_loops`); None
        for the spline route, which passes through the rest locators.
    """

    points_mm: FloatArray
    tunnel_start_mm: float
    complete: bool
    converged: bool = True
    rod_nodes_mm: FloatArray | None = None
    loops_mm: dict[str, FloatArray] | None = None


# np.linalg.norm's own arithmetic (sqrt of x.dot(x); of add.reduce(x * x) along rows)
# without its dispatch, which dominates on 3-vectors and short point lists.
def norm(v: FloatArray) -> float:
    return math.sqrt(v.dot(v))


def row_norms(v: FloatArray) -> FloatArray:
    return np.asarray(np.sqrt(np.add.reduce(v * v, axis=1)))


def linspace(start: float, stop: float, num: int) -> FloatArray:
    """np.linspace(start, stop, num) for float ends and num >= 2: its arithmetic, not its checks."""
    y = np.arange(num, dtype=np.float64) * ((stop - start) / (num - 1))
    y += start
    y[-1] = stop
    return y


def clamped_cubic(
    x: FloatArray, y: FloatArray, start_dir: FloatArray, end_dir: FloatArray, xs: FloatArray
) -> FloatArray:
    """``CubicSpline(x, y, bc_type=((1, start_dir), (1, end_dir)))(xs)``: y (n, 3), xs within x.

    scipy's arithmetic step for step (so the same values), without its input
    checks and PPoly object, which cost more than the spline itself at the
    routes' sizes.
    """
    n = y.shape[0] - 1
    dx = x[1:] - x[:-1]
    if not np.all(dx > 0.0):
        raise ValueError("clamped_cubic: x must be strictly increasing")
    dxr = dx[:, None]
    slope = (y[1:] - y[:-1]) / dxr
    # The tridiagonal system for the knot tangents (first derivative given at both ends).
    diag = np.ones(n + 1)
    diag[1:-1] = 2 * (dx[:-1] + dx[1:])
    upper = np.zeros(n)
    upper[1:] = dx[:-1]
    lower = np.zeros(n)
    lower[:-1] = dx[1:]
    rhs = np.empty((n + 1, 3))
    rhs[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
    rhs[0], rhs[-1] = start_dir, end_dir
    *_, tangent, info = dgtsv(lower, diag, upper, rhs, 1, 1, 1, 1)
    if info != 0:
        raise np.linalg.LinAlgError(f"clamped_cubic: tridiagonal solve failed (info {info})")
    # Hermite coefficients per interval, highest power first (CubicHermiteSpline).
    t = (tangent[:-1] + tangent[1:] - 2 * slope) / dxr
    c3, c2, c1, c0 = t / dxr, (slope - tangent[:-1]) / dxr - t, tangent[:-1], y[:-1]
    # PPoly's interval: x[i] <= xs < x[i + 1], the last one closed on the right.
    i = np.minimum(np.searchsorted(x, xs, side="right") - 1, n - 1)
    u = (xs - x[i])[:, None]
    u2 = u * u
    # np.take: several times faster than fancy indexing for gathering rows.
    c0, c1, c2, c3 = (np.take(c, i, axis=0) for c in (c0, c1, c2, c3))
    return np.asarray(c0 + c1 * u + c2 * u2 + c3 * (u2 * u))


def arc_length(points: FloatArray) -> float:
    return float(np.sum(row_norms(points[1:] - points[:-1])))


def unit(v: FloatArray) -> FloatArray:
    return np.asarray(v / norm(v))


def line(a: FloatArray, b: FloatArray) -> FloatArray:
    n = max(int(np.ceil(norm(b - a) / DENSE_STEP_MM)), 1)
    return np.asarray(a + np.outer(linspace(0.0, 1.0, n + 1), b - a))
