"""Numeric kernels of the fiber-to-hub registration (paper Algorithm 1).

Each kernel is a pure function of its arrays: no state, no I/O, no
randomness, so the fixed-point firmware can replicate it stage by stage and
each can be tested against an analytic or scipy oracle on its own. The
per-frame decisions (search window, resets) live in ``tracker.py``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import make_interp_spline

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def _as_points(points: ArrayLike, name: str, min_rows: int = 0) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {p.shape}")
    if p.shape[0] < min_rows:
        raise ValueError(f"{name} needs at least {min_rows} points, got {p.shape[0]}")
    return p


def discrete_curvature(points: ArrayLike) -> FloatArray:
    """Curvature 1/R (1/mm) of the circumcircle of each consecutive point triplet.

    ``kappa[i]`` belongs to the middle point ``points[i + 1]`` of the triplet
    ``(points[i], points[i + 1], points[i + 2])``; the two endpoints get no
    value, so ``n`` points give ``n - 2`` curvatures. With side vectors
    ``u = b - a``, ``v = c - b``, ``w = c - a``::

        kappa = 4 * area / (|u| |v| |w|) = 2 |u x v| / (|u| |v| |w|)

    Collinear triplets give 0 (the cross product vanishes); a triplet with a
    repeated point has no unique circle and also gives 0.

    Cost: O(n), about 30 flops per triplet; allocates O(n) temporaries.
    """
    p = _as_points(points, "points", min_rows=3)
    a, b, c = p[:-2], p[1:-1], p[2:]
    u = b - a
    v = c - b
    w = c - a
    twice_area = np.linalg.norm(np.cross(u, v), axis=1)
    den = np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1) * np.linalg.norm(w, axis=1)
    out = np.zeros(p.shape[0] - 2)
    nz = den > 0.0
    out[nz] = 2.0 * twice_area[nz] / den[nz]
    return out


def kabsch(
    source: ArrayLike, target: ArrayLike, weights: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray, float]:
    """Closed-form least-squares rigid transform (SVD Procrustes / Kabsch).

    Finds the proper rotation ``R`` (det +1) and translation ``t`` that
    minimise ``sum_i w_i |R source_i + t - target_i|^2``, so that
    ``target ~= R @ source + t``. When the best orthogonal map is a
    reflection, the smallest singular direction is flipped (the standard
    ``diag(1, 1, sign(det(V U^T)))`` correction), which gives the best
    *rotation*.

    Returns ``(R (3, 3), t (3,), ssr)`` where ``ssr`` is the (weighted) sum
    of squared residuals after alignment, in the squared unit of the input
    (mm^2), computed directly from the residuals (never negative).

    ``weights`` (n,) must be non-negative with a positive sum; ``None`` means
    all ones. The rotation is unique only if the (weighted, centred) source
    points are not collinear.

    Cost: O(n) to form the 3x3 cross-covariance plus one 3x3 SVD.
    """
    p = _as_points(source, "source", min_rows=1)
    q = _as_points(target, "target", min_rows=1)
    if p.shape != q.shape:
        raise ValueError(f"source {p.shape} and target {q.shape} must have the same shape")
    if weights is None:
        w = np.ones(p.shape[0])
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (p.shape[0],):
            raise ValueError(f"weights must have shape ({p.shape[0]},), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0.0):
            raise ValueError("weights must be finite and non-negative")
    w_sum = float(w.sum())
    if w_sum <= 0.0:
        raise ValueError("weights must have a positive sum")
    cp = (w @ p) / w_sum
    cq = (w @ q) / w_sum
    pc = p - cp
    qc = q - cq
    h = (pc * w[:, None]).T @ qc  # sum_i w_i pc_i qc_i^T
    u, _, vt = np.linalg.svd(h)
    d = 1.0 if np.linalg.det(vt.T @ u.T) >= 0.0 else -1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = cq - r @ cp
    resid = p @ r.T + t - q
    ssr = float(w @ np.einsum("ij,ij->i", resid, resid))
    return r, t, ssr


def upsample(points: ArrayLike, multiplier: int = 3) -> FloatArray:
    """Resample a 1 mm polyline ``multiplier`` times more densely.

    Fits the interpolating cubic B-spline through the points parametrised by
    their index ``u = 0 .. n-1`` (``scipy.interpolate.make_interp_spline``,
    ``k=3``, default not-a-knot ends) and evaluates it at ``u = i / m`` for
    ``i = 0 .. (n-1) m``: ``(n - 1) * m + 1`` points. Every m-th output row
    is the input point itself (copied, so bit-exact). ``multiplier == 1``
    returns a copy of the input. Needs n >= 4 for m > 1.

    The map is linear in the points (see :func:`upsampling_matrix`).

    Cost: one banded solve of size n plus O(n m) spline evaluations.
    """
    if isinstance(multiplier, bool) or not isinstance(multiplier, int | np.integer):
        raise ValueError(f"multiplier must be an integer, got {multiplier!r}")
    m = int(multiplier)
    if m < 1:
        raise ValueError(f"multiplier must be >= 1, got {m}")
    p = _as_points(points, "points", min_rows=1 if m == 1 else 4)
    return _upsample_columns(p, m)


def upsampling_matrix(n: int, multiplier: int = 3) -> FloatArray:
    """The ``((n-1) m + 1, n)`` matrix ``U`` with ``upsample(P, m) == U @ P``.

    Depends only on ``n`` and ``m``, so a firmware can tabulate it (its
    weights decay by about a factor 0.27 per knot away from the diagonal,
    which bounds the error of a truncated stencil).
    """
    if n < 4 or multiplier < 1:
        raise ValueError(f"need n >= 4 and multiplier >= 1, got n={n}, multiplier={multiplier}")
    return _upsample_columns(np.eye(n), int(multiplier))


def _upsample_columns(values: FloatArray, m: int) -> FloatArray:
    """Spline-resample each of the k columns of an ``(n, k)`` array at u = i / m."""
    if m == 1:
        return values.copy()
    n = values.shape[0]
    spline = make_interp_spline(np.arange(n, dtype=np.float64), values, k=3)
    out = np.asarray(spline(np.arange((n - 1) * m + 1, dtype=np.float64) / m), dtype=np.float64)
    out[::m] = values  # the knots are the input points: keep them bit-exact
    return out


def curvature_match_cost(
    kappa_fiber: ArrayLike, kappa_template: ArrayLike, lo: int, hi: int
) -> FloatArray:
    """Sliding-window curvature RMSE ``c_j`` for every start index j in [lo, hi].

    A template of L points has ``L - 2`` curvatures (its points 1 .. L-2).
    Placed at fiber start index j, it covers fiber points ``j .. j+L-1``,
    whose interior curvatures are ``kappa_fiber[j : j + L - 2]`` (curvature
    i belongs to point i + 1). So::

        c_j = sqrt(mean((kappa_fiber[j : j + L - 2] - kappa_template) ** 2))

    Returns ``c`` of length ``hi - lo + 1`` with ``c[k] = c_{lo + k}``.

    Cost: (hi - lo + 1) * (L - 2) subtract-square-adds; no data-dependent
    branches.
    """
    kf = np.asarray(kappa_fiber, dtype=np.float64)
    kt = np.asarray(kappa_template, dtype=np.float64)
    if kf.ndim != 1 or kt.ndim != 1 or kt.size < 1:
        raise ValueError("curvatures must be non-empty 1-D arrays")
    if not 0 <= lo <= hi or hi + kt.size > kf.size:
        raise ValueError(
            f"start range [{lo}, {hi}] does not fit: template needs {kt.size} curvatures, "
            f"fiber has {kf.size}"
        )
    windows = np.lib.stride_tricks.sliding_window_view(kf, kt.size)[lo : hi + 1]
    diff = windows - kt
    return np.asarray(np.sqrt(np.mean(diff * diff, axis=1)), dtype=np.float64)


def relative_minima(
    cost: ArrayLike, left: float | None = None, right: float | None = None
) -> IntArray:
    """Indices k of the relative minima of a 1-D cost curve, ascending.

    A sample is a relative minimum when it is <= both neighbours and < at
    least one of them (so a plateau's edges count, a perfectly flat run
    does not). ``left`` / ``right`` are the values just beyond the two ends
    (c at lo - 1 and hi + 1); without them (None) an end sample has only
    one neighbour and is never a relative minimum. If there is no relative
    minimum, the result is the single index of the (first) global minimum
    of ``cost``.

    Cost: O(len(cost)) comparisons.
    """
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 1 or c.size == 0:
        raise ValueError("cost must be a non-empty 1-D array")
    lft = math.nan if left is None else float(left)  # NaN compares false: never a minimum
    rgt = math.nan if right is None else float(right)
    padded = np.concatenate([[lft], c, [rgt]])
    mid, lo_n, hi_n = padded[1:-1], padded[:-2], padded[2:]
    mask = (mid <= lo_n) & (mid <= hi_n) & ((mid < lo_n) | (mid < hi_n))
    idx = np.flatnonzero(mask)
    if idx.size:
        return idx.astype(np.int64)
    return np.array([int(np.argmin(c))], dtype=np.int64)
