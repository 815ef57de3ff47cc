"""Numeric kernel: integrate a Bishop (parallel-transport) frame from sampled curvature.

Each step between samples i and i+1 is a circular arc whose curvature is the
mean of the two end samples, so a piecewise-constant curvature is integrated
exactly (no truncation error, only rounding). Written in the moving frame
``F = [T | N1 | N2]`` (columns, world = F @ body), the step is the fixed body
rotation R_i about the arc's binormal ``T x kappa`` by ``|kappa| ds``
(Rodrigues) and the exact arc chord c_i:

    F_{i+1} = F_i R_i,        p_{i+1} = p_i + F_i c_i.

The products F_i = R_0 ... R_{i-1} are formed by a log-depth prefix product
(Hillis-Steele scan over batched 3x3 products), which gives the same frames as
the sequential loop up to rounding and keeps the Python overhead to ~log2(n)
numpy calls.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Below this bend angle per step the closed forms lose digits (1 - cos) or
# divide by zero; the two-term series is exact to < 1e-17 there.
SERIES_ANGLE_RAD = 1e-4


def arc_coefficients(angle_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(sin t / t, (1 - cos t) / t^2)`` elementwise, with a series near t = 0."""
    t = np.asarray(angle_rad, dtype=np.float64)
    small = t < SERIES_ANGLE_RAD
    safe = np.where(small, 1.0, t)
    t2 = t * t
    sin_over = np.where(small, 1.0 - t2 / 6.0, np.sin(safe) / safe)
    # 1 - cos t = 2 sin^2(t/2) avoids the cancellation for moderate t too.
    versin_over = np.where(small, 0.5 - t2 / 24.0, 2.0 * (np.sin(0.5 * safe) / safe) ** 2)
    return sin_over, versin_over


def prefix_products(mats: FloatArray, *, left: bool = False) -> FloatArray:
    """Inclusive prefix products of a stack of (n, 3, 3) matrices.

    ``left=False``: out[i] = M_0 M_1 ... M_i (right-multiplied in order).
    ``left=True``:  out[i] = M_i ... M_1 M_0 (left-multiplied in order).
    Cost: ceil(log2 n) batched products, O(n log n) flops, allocates O(n).
    """
    out = np.array(mats, dtype=np.float64, copy=True)
    n = out.shape[0]
    d = 1
    while d < n:
        # The right-hand side is evaluated before the assignment, so every
        # level reads the previous level's values only.
        if left:
            out[d:] = out[d:] @ out[:-d]
        else:
            out[d:] = out[:-d] @ out[d:]
        d *= 2
    return out


def integrate_bishop(k1k2: ArrayLike, spacing_mm: float) -> tuple[FloatArray, FloatArray]:
    """Integrate points and Bishop frames from curvature samples.

    Parameters
    ----------
    k1k2:
        (n, 2) curvature in 1/mm at samples ``spacing_mm`` apart, components
        along N1 and N2 (the curvature vector points to the centre of
        curvature).
    spacing_mm:
        Arc length between samples (> 0).

    Returns
    -------
    points:
        (n, 3) mm; sample 0 at the origin.
    frames:
        (n, 3, 3); ``frames[i][:, 0] = T``, ``[:, 1] = N1``, ``[:, 2] = N2``
        (columns, so world = frames[i] @ local cross-section coordinates).
        ``frames[0]`` is the identity: T = +x, N1 = +y, N2 = +z.

    Each step uses the mean curvature of its two ends as a circular arc
    (exact for constant curvature). Cost: O(n log n) flops in ~log2(n) + 10
    numpy calls; no Python loop over samples.
    Raises ValueError on a wrong shape, non-finite values or spacing <= 0.
    """
    k = np.asarray(k1k2, dtype=np.float64)
    if k.ndim != 2 or k.shape[1] != 2 or k.shape[0] < 1:
        raise ValueError(f"k1k2 must have shape (n, 2) with n >= 1, got {k.shape}")
    if not np.all(np.isfinite(k)):
        raise ValueError("k1k2 must be finite")
    ds = float(spacing_mm)
    if not (np.isfinite(ds) and ds > 0.0):
        raise ValueError(f"spacing_mm must be a positive finite number, got {spacing_mm!r}")
    n = k.shape[0]
    frames = np.empty((n, 3, 3))
    frames[0] = np.eye(3)
    points = np.zeros((n, 3))
    if n == 1:
        return points, frames

    km = 0.5 * (k[1:] + k[:-1])  # (n-1, 2) per-step constant curvature
    k1, k2 = km[:, 0], km[:, 1]
    angle = np.hypot(k1, k2) * ds
    a, b = arc_coefficients(angle)

    # Body rotation vector w = (T x kappa) ds = (0, -k2, k1) ds, |w| = angle.
    # Rodrigues: R = I + a [w]x + b [w]x^2 with a = sin/|w|, b = (1-cos)/|w|^2.
    wy, wz = -k2 * ds, k1 * ds
    rot = np.empty((n - 1, 3, 3))
    rot[:, 0, 0] = 1.0 - b * (wy * wy + wz * wz)
    rot[:, 0, 1] = -a * wz
    rot[:, 0, 2] = a * wy
    rot[:, 1, 0] = a * wz
    rot[:, 1, 1] = 1.0 - b * wz * wz
    rot[:, 1, 2] = b * wy * wz
    rot[:, 2, 0] = -a * wy
    rot[:, 2, 1] = b * wy * wz
    rot[:, 2, 2] = 1.0 - b * wy * wy

    # Exact chord of the arc in the body frame at the step's start:
    # (sin t / kappa) T + ((1 - cos t) / kappa^2) kappa_vec.
    chord = np.column_stack([a * ds, b * ds * ds * k1, b * ds * ds * k2])

    frames[1:] = prefix_products(rot)
    steps = np.einsum("nij,nj->ni", frames[:-1], chord)
    np.cumsum(steps, axis=0, out=points[1:])
    return points, frames
