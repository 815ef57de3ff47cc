"""Registration in the gratings' own domain: slide the tunnel's Bishop curvature past the gratings.

Algorithm 1 (``register.py``) compares the tunnel's curvature with the
curvature of the *reconstructed* fiber, which between gratings 10 mm apart
is a spline interpolant: it smears the curvature steps at the tunnel's ends
and the slide it finds moves with the pose. Here nothing is interpolated on
the fiber's side. For each candidate start s of the tunnel on the 1 mm fiber:

    G(s)    <- valid gratings k with  margin <= a_k - s <= length_T - bore - margin
               or in the straight outlet run, -run <= a_k - s <= -margin
    t_k     <- the tunnel centerline's Bishop curvature (k1, k2) at arc a_k - s
               (0 in the outlet run)
    theta*  <- argmin_theta sum_k |m_k - R(theta) t_k|^2     (2-D Procrustes, closed form)
    c(s)    <- sqrt(SSR(theta*) / |G(s)|)                     (residual RMS, 1/mm)
    s*      <- argmin_s c(s) over candidates with |G(s)| >= MIN_GRATINGS,
               MIN_TUNNEL_GRATINGS of them in the tunnel

a_k are the gratings' arc positions from fiber index 0
(:attr:`FiberSpec.grating_arclength_mm`) and m_k the measured (k1, k2). The
fiber's and the tunnel's Bishop frames along the same curve differ by one
constant roll about the tangent, which theta* absorbs. The tunnel's last
``bore`` mm before its entrance (:data:`glove.HUB_BORE_LENGTH_MM`) is left
out: there the tube tilts within the bore's play and its curvature is not the
centerline's (README, "The bore"). The outlet run's gratings, which read no
curvature, keep the short pinky tunnel at MIN_GRATINGS. No state, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from fiberhand.glove import HUB_BORE_LENGTH_MM, FiberSpec, TunnelSpec
from fiberhand.registration.kernels import FloatArray, IntArray
from fiberhand.registration.register import Status
from fiberhand.registration.tables import TunnelTable
from fiberhand.shape.forward import CurveCurvature, curvature_from_curve

#: Gratings closer than this to the outlet, or to the bore's clamp, are left out. The
#: fiber's curvature steps there (straight outlet run, the tube's own bend past the clamp),
#: and a
#: spline through 1 mm samples carries a step into its neighbours (decaying by
#: 2 - sqrt(3) = 0.27 per sample); a real grating also averages over a few mm. On the
#: simulator's routes the measured-minus-tunnel residual is ~1e-3 /mm at 1.5-2 mm from
#: an end and ~1e-4 beyond 3 mm (README, "Measured"). 2.4 mm was the largest margin
#: that left MIN_GRATINGS inside the 35 mm pinky tunnel before its bore was left out.
END_MARGIN_MM = 2.4

#: Fewest gratings a candidate must compare. Each candidate fits a roll, and the
#: slide is a second unknown: one grating is matched by the roll alone whenever the
#: magnitudes agree, and two leave 2 numbers against the slide, so a wrong start
#: fitting two is likely; three leave 4 redundant numbers. Candidates with fewer
#: are not scored (their RMS over fewer terms would also be biased low).
MIN_GRATINGS = 3
#: Fewest of them inside the tunnel itself: the roll matches one grating whatever the
#: start, and the outlet run's zeros match each other, so one tunnel grating and two in
#: the run score zero at a wrong start (the pinky's did, 8 mm off).
MIN_TUNNEL_GRATINGS = 2

#: Gratings closer than this to the tunnel's entrance are left out: the bore
#: (:data:`glove.HUB_BORE_LENGTH_MM`), where the tube's curvature is its own. No
#: margin on the held side of the bore's start: the tube's curvature steps past
#: it, not before it, and the pinky's 35 mm tunnel keeps 35 - 12 - 2.4 = 20.6 mm,
#: two gratings at least (measured on clean bore-world sessions: the slide no
#: worse than with the 2.4 mm, the pinky's 0.26 -> 0.09 mm).
ENTRANCE_MARGIN_MM = HUB_BORE_LENGTH_MM

#: Length of the straight run before the tunnel's outlet whose gratings are
#: compared with zero curvature (mm): the hub holds the tube straight there
#: (fiberpath's outlet run). 20 mm adds two gratings to the two or three the
#: pinky's 35 mm tunnel keeps once its bore is left out.
OUTLET_RUN_MM = 20.0

DEFAULT_STEP_MM = 0.1

_BISHOP_CACHE: dict[bytes, CurveCurvature] = {}
_GRID_CACHE: dict[tuple[bytes, bytes, float, float, float, float, float, float],
                   _CandidateGrid] = {}
_CACHE_LIMIT = 64


@dataclass(frozen=True, eq=False)
class GratingRegistration:
    """Outcome of :func:`register_gratings` for one fiber frame.

    On ``status == "ok"``: ``start_index_mm`` is the tunnel's start (its
    outlet end, tunnel point 0) on the 1 mm fiber, in the units of
    :attr:`RegistrationResult.start_index_mm` (index 0 proximal, 1 index =
    1 mm of arc); ``roll_rad`` the roll phi of the fiber's Bishop frame
    against the tunnel's (:func:`tunnel_bishop`): the fiber's N1 is
    ``cos phi N1_T + sin phi N2_T``, so a measured vector is the tunnel's
    rotated by -phi; ``cost_per_mm`` the residual RMS there and
    ``n_gratings`` how many gratings it compared.

    Diagnosis: ``starts_mm`` (W,) the candidate starts searched,
    ``cost`` (W,) their residual RMS (NaN where fewer than
    :data:`MIN_GRATINGS` valid gratings lie inside), ``gratings_used`` (W,)
    the counts, ``searched_range`` the inclusive (lo, hi) in mm and
    ``windowed`` whether a window narrowed it.

    On ``status == "failed"``: ``message`` says why, the floats are NaN and
    ``n_gratings`` is 0.
    """

    status: Status
    message: str
    start_index_mm: float
    roll_rad: float
    cost_per_mm: float
    n_gratings: int
    searched_range: tuple[float, float]
    windowed: bool
    starts_mm: FloatArray = field(default_factory=lambda: np.zeros(0))
    cost: FloatArray = field(default_factory=lambda: np.zeros(0))
    gratings_used: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def _failed(message: str, searched_range: tuple[float, float] = (math.nan, math.nan),
            windowed: bool = False) -> GratingRegistration:
    return GratingRegistration(
        status="failed", message=message, start_index_mm=math.nan, roll_rad=math.nan,
        cost_per_mm=math.nan, n_gratings=0, searched_range=searched_range, windowed=windowed,
    )


def tunnel_bishop(points_mm: ArrayLike) -> CurveCurvature:
    """The Bishop frame and curvature (k1, k2) of a tunnel centerline (cached by its points).

    Curve: the not-a-knot cubic through the points in chord length (the
    interpolant the simulator routes the fiber along), arc length from
    point 0. Roll convention: N1 at point 0 is the hub's +z made
    perpendicular to the tangent (+x when the tangent is within 25 deg of
    z). Cost on a miss: :func:`curvature_from_curve` at 0.1 mm (~1000
    samples for a 100 mm tunnel); a hit is a dictionary lookup.
    """
    p = np.ascontiguousarray(points_mm, dtype=np.float64)
    key = p.tobytes()
    hit = _BISHOP_CACHE.get(key)
    if hit is not None:
        return hit
    t0 = p[1] - p[0]
    t0 = t0 / np.linalg.norm(t0)
    n1 = np.array([0.0, 0.0, 1.0]) if abs(t0[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    curve = curvature_from_curve(p, n1 - (n1 @ t0) * t0, max_step_mm=0.1)
    if len(_BISHOP_CACHE) >= _CACHE_LIMIT:
        _BISHOP_CACHE.clear()
    _BISHOP_CACHE[key] = curve
    return curve


@dataclass(frozen=True, eq=False)
class _CandidateGrid:
    """What depends on the tunnel, the gratings and the grid but not on the measurement."""

    starts_mm: FloatArray  # (W,)
    inside: FloatArray  # (W, n_g) 1.0 where grating k is compared at s_w (tunnel or outlet run)
    tunnel: FloatArray  # (W, n_g) 1.0 where it is compared inside the tunnel
    template: FloatArray  # (W, n_g, 2) tunnel (k1, k2) at a_k - s_w, 0 outside


def _candidate_grid(points_mm: FloatArray, arclength_mm: FloatArray, lo_mm: float,
                    hi_mm: float, step_mm: float, margin_mm: float,
                    entrance_margin_mm: float, outlet_run_mm: float) -> _CandidateGrid:
    key = (points_mm.tobytes(), arclength_mm.tobytes(), lo_mm, hi_mm, step_mm, margin_mm,
           entrance_margin_mm, outlet_run_mm)
    hit = _GRID_CACHE.get(key)
    if hit is not None:
        return hit
    curve = tunnel_bishop(points_mm)
    # A tiny slack so that hi is a candidate when hi - lo is a multiple of the step.
    starts = lo_mm + step_mm * np.arange(math.floor((hi_mm - lo_mm) / step_mm + 1e-9) + 1)
    u = arclength_mm[None, :] - starts[:, None]
    tunnel = (u >= margin_mm) & (u <= curve.length_mm - entrance_margin_mm)
    template = np.zeros(u.shape + (2,))
    template[tunnel] = curve.k1k2_at(u[tunnel])
    inside = tunnel | ((u <= -margin_mm) & (u >= -outlet_run_mm))  # the run's template is 0
    grid = _CandidateGrid(starts, inside.astype(np.float64), tunnel.astype(np.float64), template)
    if len(_GRID_CACHE) >= _CACHE_LIMIT:
        _GRID_CACHE.clear()
    _GRID_CACHE[key] = grid
    return grid


def tunnel_points_and_range(tunnel: TunnelSpec | TunnelTable) -> tuple[FloatArray, float, float]:
    """The 1 mm centerline and the start range in mm, from a spec or a (possibly aligned) table."""
    if isinstance(tunnel, TunnelTable):
        m = tunnel.multiplier
        lo, hi = tunnel.search_range
        # Every m-th upsampled point is a 1 mm knot, bit-exact (kernels.upsample).
        return np.ascontiguousarray(tunnel.points_mm[::m]), lo / m, hi / m
    lo, hi = tunnel.search_range
    return np.ascontiguousarray(tunnel.points_mm, dtype=np.float64), float(lo), float(hi)


def register_gratings(
    k1k2: ArrayLike,
    valid: ArrayLike,
    fiber: FiberSpec,
    tunnel: TunnelSpec | TunnelTable,
    step_mm: float = DEFAULT_STEP_MM,
    window: tuple[float, float] | None = None,
    margin_mm: float = END_MARGIN_MM,
    entrance_margin_mm: float = ENTRANCE_MARGIN_MM,
    outlet_run_mm: float = OUTLET_RUN_MM,
) -> GratingRegistration:
    """Find where ``tunnel`` lies along the fiber from its per-grating curvature (module docstring).

    ``k1k2`` (n_gratings, 2) 1/mm, grating 0 distal, as from
    :func:`fiberhand.shape.curvature_from_wavelengths`; ``valid``
    (n_gratings,) bool: gratings with ``False`` are left out whatever their
    values (lost peaks are NaN there). Candidates run over the tunnel's
    search range in mm (a table's upsampled range divided by its
    multiplier) from its low end in steps of ``step_mm``, intersected with
    ``window`` (inclusive (lo, hi) in mm) when given. Gratings within
    ``margin_mm`` of the outlet (:data:`END_MARGIN_MM`) or
    ``entrance_margin_mm`` of the entrance (:data:`ENTRANCE_MARGIN_MM`) are
    left out; those in the ``outlet_run_mm`` (:data:`OUTLET_RUN_MM`) before
    the outlet count, against zero curvature. ``entrance_margin_mm=margin_mm,
    outlet_run_mm=0`` is the match over the whole tunnel alone, for a fiber
    that follows the tunnel to both ends and is curved outside it. Ties in
    cost go to the lowest start, as in Algorithm 1.

    Failures are returned as ``status="failed"``, never raised: wrong
    shapes, a valid grating with a non-finite value, fewer than
    :data:`MIN_GRATINGS` valid gratings, a non-positive step, an empty
    range, or no candidate with MIN_GRATINGS valid gratings to compare
    (:data:`MIN_TUNNEL_GRATINGS` of them in the tunnel).

    Cost per frame: with W candidates (~350-900 at 0.1 mm for glove v1, full
    range) and n_g = 26 gratings, four (W, n_g) masked dot products and W
    square roots; no allocation beyond O(W n_g). The tunnel's Bishop
    curvature and the (W, n_g) template are computed once per tunnel, grid
    and fiber and cached.
    """
    try:
        m = np.asarray(k1k2, dtype=np.float64)
        ok = np.asarray(valid)
    except (TypeError, ValueError) as exc:
        return _failed(f"curvature is not a numeric array ({exc})")
    n_g = fiber.n_gratings
    if m.shape != (n_g, 2) or ok.shape != (n_g,) or ok.dtype != np.bool_:
        return _failed(f"need k1k2 ({n_g}, 2) and a bool valid ({n_g},), got {m.shape} and "
                       f"{ok.shape} {ok.dtype}")
    if not np.all(np.isfinite(m[ok])):
        bad = int(np.count_nonzero(~np.all(np.isfinite(m[ok]), axis=1)))
        return _failed(f"{bad} grating(s) marked valid have non-finite curvature")
    if int(ok.sum()) < MIN_GRATINGS:
        return _failed(f"{int(ok.sum())} valid grating(s); need at least {MIN_GRATINGS}")
    if not (math.isfinite(step_mm) and step_mm > 0.0):
        return _failed(f"step_mm must be positive, got {step_mm!r}")
    if not (math.isfinite(margin_mm) and margin_mm >= 0.0):
        return _failed(f"margin_mm must be >= 0, got {margin_mm!r}")
    if not (math.isfinite(entrance_margin_mm) and entrance_margin_mm >= 0.0):
        return _failed(f"entrance_margin_mm must be >= 0, got {entrance_margin_mm!r}")
    if not (math.isfinite(outlet_run_mm) and outlet_run_mm >= 0.0):
        return _failed(f"outlet_run_mm must be >= 0, got {outlet_run_mm!r}")

    points, lo, hi = tunnel_points_and_range(tunnel)
    if lo > hi:
        return _failed(f"empty search range ({lo:g}, {hi:g}) mm", (lo, hi))
    grid = _candidate_grid(points, fiber.grating_arclength_mm, lo, hi, float(step_mm),
                           float(margin_mm), float(entrance_margin_mm), float(outlet_run_mm))
    sel = slice(None)
    searched = (lo, hi)
    if window is not None:
        searched = (max(lo, float(window[0])), min(hi, float(window[1])))
        in_window = (grid.starts_mm >= searched[0]) & (grid.starts_mm <= searched[1])
        if not in_window.any():
            return _failed(f"empty search range: window {window} does not overlap the digit's "
                           f"range ({lo:g}, {hi:g}) mm", searched, True)
        idx = np.flatnonzero(in_window)
        sel = slice(int(idx[0]), int(idx[-1]) + 1)
    windowed = window is not None
    starts, inside, tmpl = grid.starts_mm[sel], grid.inside[sel], grid.template[sel]
    n_tunnel = np.rint(grid.tunnel[sel] @ ok.astype(np.float64)).astype(np.int64)

    use = inside * ok  # (W, n_g): inside the margins and valid
    meas = np.where(ok[:, None], m, 0.0)  # lost gratings contribute nothing
    n_used = np.rint(use.sum(axis=1)).astype(np.int64)
    # 2-D Procrustes per candidate: with A = sum m.t and B = sum t x m the best
    # rotation R(theta) t -> m has theta = atan2(B, A) and
    # SSR = sum|m|^2 + sum|t|^2 - 2 sqrt(A^2 + B^2). tmpl is 0 outside, so
    # the sums over the used gratings are plain products with the valid ones.
    t1 = tmpl[..., 0] * ok
    t2 = tmpl[..., 1] * ok
    a = t1 @ meas[:, 0] + t2 @ meas[:, 1]
    b = t1 @ meas[:, 1] - t2 @ meas[:, 0]
    sum_mm = use @ np.sum(meas * meas, axis=1)
    sum_tt = np.sum(t1 * t1 + t2 * t2, axis=1)
    ssr = sum_mm + sum_tt - 2.0 * np.hypot(a, b)
    enough = (n_used >= MIN_GRATINGS) & (n_tunnel >= MIN_TUNNEL_GRATINGS)
    cost = np.full(starts.shape, np.nan)
    cost[enough] = np.sqrt(np.maximum(ssr[enough], 0.0) / n_used[enough])  # rounding: >= 0
    if not enough.any():
        return _failed(f"no candidate start has {MIN_GRATINGS} valid gratings to compare, "
                       f"{MIN_TUNNEL_GRATINGS} of them inside the tunnel "
                       f"({int(n_used.max(initial=0))} and {int(n_tunnel.max(initial=0))} at "
                       "most)", searched, windowed)
    best = int(np.nanargmin(cost))  # first of equal minima: the lowest start
    return GratingRegistration(
        status="ok", message="", start_index_mm=float(starts[best]),
        roll_rad=float(-math.atan2(b[best], a[best])), cost_per_mm=float(cost[best]),
        n_gratings=int(n_used[best]), searched_range=searched, windowed=windowed,
        starts_mm=starts, cost=cost, gratings_used=n_used,
    )
