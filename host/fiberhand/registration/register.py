"""Registration of one fiber frame to its hub tunnel: paper Algorithm 1.

    kappa_T <- Curvature(T)                      (precomputed in the TunnelTable)
    kappa_F <- Curvature(upsample(F))
    c_j     <- RMSE(kappa_F[j : j + L - 2], kappa_T)   for j in the search range
    M       <- RelativeMinima(c)
    j*      <- argmin_{j in M} SSR(Kabsch(F[j : j + L] -> T))
    return the transform of j*

Both curves are upsampled by the table's integer multiplier; the returned
fiber is the *original* (1 mm) one mapped into the hub frame. No state: the
temporal window and resets are decided in ``tracker.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from fiberhand.registration.kernels import (
    FloatArray,
    IntArray,
    curvature_match_cost,
    discrete_curvature,
    kabsch,
    relative_minima,
    upsample,
)
from fiberhand.registration.tables import TunnelTable

Status = Literal["ok", "failed"]


def _nan(*shape: int) -> FloatArray:
    return np.full(shape, np.nan)


@dataclass(frozen=True, eq=False)
class RegistrationResult:
    """Outcome of registering one fiber frame.

    On ``status == "ok"``: ``rotation`` (3, 3) and ``translation_mm`` (3,)
    map fiber-local points to the hub frame, ``p_hub = R @ p + t``;
    ``start_index`` is the winning start j* on the upsampled fiber and
    ``start_index_mm = j* / multiplier`` the same on the 1 mm fiber;
    ``ssr_mm2`` the post-alignment sum of squared residuals over the L
    upsampled template points and ``rmse_mm = sqrt(ssr / L)``;
    ``fiber_hub_mm`` the input (non-upsampled) fiber in the hub frame.

    Diagnosis: ``cost`` holds c_j for j in ``searched_range`` (inclusive,
    upsampled indices; ``cost[k]`` is c at j = lo + k), ``candidates`` the
    relative-minimum start indices tried and ``candidate_ssr_mm2`` their
    SSR; ``windowed`` says whether the range was narrowed by a window.

    On ``status == "failed"``: ``message`` says why, ``start_index`` is -1
    and every float field is NaN (arrays of the documented shapes, or empty
    where the failure came before they could be sized).
    """

    status: Status
    message: str
    start_index: int
    start_index_mm: float
    rotation: FloatArray
    translation_mm: FloatArray
    ssr_mm2: float
    rmse_mm: float
    fiber_hub_mm: FloatArray
    searched_range: tuple[int, int]
    windowed: bool
    cost: FloatArray = field(default_factory=lambda: np.zeros(0))
    candidates: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    candidate_ssr_mm2: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def failed_result(
    message: str, n_points: int = 0, searched_range: tuple[int, int] = (0, -1),
    windowed: bool = False,
) -> RegistrationResult:
    """A ``status="failed"`` result carrying ``message`` (NaN transform, index -1)."""
    return RegistrationResult(
        status="failed", message=message, start_index=-1, start_index_mm=math.nan,
        rotation=_nan(3, 3), translation_mm=_nan(3), ssr_mm2=math.nan, rmse_mm=math.nan,
        fiber_hub_mm=_nan(n_points, 3), searched_range=searched_range, windowed=windowed,
    )


def register_fiber(
    points: ArrayLike, table: TunnelTable, window: tuple[int, int] | None = None
) -> RegistrationResult:
    """Register one reconstructed fiber (n, 3), local frame, to ``table``'s tunnel.

    Follows Algorithm 1 exactly (module docstring). The start range searched
    is ``table.search_range``, intersected with ``window`` (inclusive
    (lo, hi), upsampled indices) when one is given. Failures are returned as
    ``status="failed"`` with a message, never raised: input not (n, 3),
    non-finite values, fewer than 4 points, an empty range after narrowing,
    or a fiber too short for the range (needs ``hi + L`` upsampled points).

    Cost, with m the multiplier, n_up = (n - 1) m + 1, W = searched range
    width and L the template length: one upsample of n points, n_up
    curvatures, W (L - 2) multiply-adds for the cost curve and one L-point
    Kabsch (3x3 SVD) per relative minimum. For n = 251, m = 3: n_up = 751.
    """
    m = table.multiplier
    n_t = table.n_points
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        return failed_result(f"fiber points are not a numeric array ({exc})")
    if p.ndim != 2 or p.shape[1] != 3:
        return failed_result(f"fiber points must have shape (n, 3), got {p.shape}")
    n = p.shape[0]
    lo, hi = table.search_range
    windowed = window is not None
    if window is not None:
        lo, hi = max(lo, int(window[0])), min(hi, int(window[1]))
    if not np.all(np.isfinite(p)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(p), axis=1)))
        return failed_result(f"fiber has {bad} non-finite point(s)", n, (lo, hi), windowed)
    if n < 4:
        return failed_result(f"fiber has {n} points; need at least 4", n, (lo, hi), windowed)
    if lo > hi:
        return failed_result(
            f"empty search range: window {window} does not overlap the digit's range "
            f"{table.search_range}", n, (lo, hi), windowed)
    n_up = (n - 1) * m + 1
    if hi + n_t > n_up:
        return failed_result(
            f"fiber too short for the search range: {n} points ({n_up} upsampled) but start "
            f"index {hi} needs {hi + n_t}", n, (lo, hi), windowed)

    fiber_up = upsample(p, m)
    kappa_f = discrete_curvature(fiber_up)
    # Relative minima are a local property of c(j): the range's end samples are
    # judged against c just outside the range (j = lo - 1, hi + 1) where the
    # fiber has it, and against +inf beyond the fiber's ends. Candidates stay
    # inside the range.
    ext_lo, ext_hi = max(lo - 1, 0), min(hi + 1, n_up - n_t)
    cost_ext = curvature_match_cost(kappa_f, table.curvature_per_mm, ext_lo, ext_hi)
    cost = cost_ext[lo - ext_lo : lo - ext_lo + hi - lo + 1]
    left = float(cost_ext[0]) if ext_lo < lo else math.inf
    right = float(cost_ext[-1]) if ext_hi > hi else math.inf
    candidates = relative_minima(cost, left, right) + lo
    ssr = np.empty(candidates.size)
    best = -1
    best_fit: tuple[FloatArray, FloatArray, float] | None = None
    for i, j in enumerate(candidates):
        fit = kabsch(fiber_up[j : j + n_t], table.points_mm)
        ssr[i] = fit[2]
        if best_fit is None or fit[2] < best_fit[2]:  # ties keep the lowest index
            best, best_fit = int(j), fit
    assert best_fit is not None  # relative_minima never returns an empty set
    r, t, best_ssr = best_fit
    return RegistrationResult(
        status="ok", message="", start_index=best, start_index_mm=best / m,
        rotation=r, translation_mm=t, ssr_mm2=best_ssr, rmse_mm=math.sqrt(best_ssr / n_t),
        fiber_hub_mm=p @ r.T + t, searched_range=(lo, hi), windowed=windowed,
        cost=cost, candidates=candidates, candidate_ssr_mm2=ssr,
    )
