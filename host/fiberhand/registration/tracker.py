"""Per-frame orchestration of the registration: search window and resets.

The paper narrows the search "to a window around the previous frame's best
index when available" and resets that temporal state after a timestamp gap
of more than 0.5 s. This file holds only those decisions; the maths is in
``register.py`` and ``kernels.py``.

Default window half-width: ``MAX_SLIDE_MM_PER_FRAME = 8`` mm of fiber slide
per frame (24 upsampled samples at x3). The fiber slides through its tunnel
by the change of its dorsal path length over the MCP, PIP and DIP joints,
about ``10 th_MCP + 7 th_PIP + 5 th_DIP`` mm (th in rad; ~36 mm over full
flexion). Applied to the Leap recordings in ``shared/data/motion/leap`` (37
to 116 fps, grabs, taps, claps) that estimate moves at <= 96 mm/s in 99 %
of frames and <= 400 mm/s (6.7 mm per 60 Hz frame) in 99.9 %; 8 mm per
frame (480 mm/s) covers that with margin. Wider costs little (the window is
a slice of the cost curve) but admits more spurious relative minima.

Relock (off by default; the paper has none): a window can follow a wrong
relative minimum for many frames, since each frame only searches around the
last answer. With ``relock=True`` the registrar also runs the full search
every `RELOCK_PERIOD_FRAMES` windowed frames (0.25 s at 60 Hz, so a wrong
lock is found within half a second) and at once when the windowed misfit
jumps above `RELOCK_JUMP` times its running level; the full search's answer
replaces the window's when it lies outside the window and its Kabsch SSR is
below `RELOCK_SSR_RATIO` of the window's (near-ties keep the lock, so the
answer does not flip between equal minima). `GratingRegistrar` relocks the
same way by default (its full search costs about what a windowed one does),
on the squared residual RMS, and also when the window's winner lies on the
window's edge (the true start may be past it): a recorded motion whose
fiber slides 8 mm in one frame left the ring's window 4-31 mm off for 70
frames without it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Generic, TypeVar

from numpy.typing import ArrayLike

from fiberhand.glove import FiberSpec, TunnelSpec
from fiberhand.registration.gratings import (
    GratingRegistration,
    register_gratings,
    tunnel_points_and_range,
)
from fiberhand.registration.hub_shape import HubShape, failed_hub_shape, fiber_in_hub
from fiberhand.registration.register import RegistrationResult, failed_result, register_fiber
from fiberhand.registration.tables import TunnelTable
from fiberhand.shape.curvature import curvature_from_wavelengths

MAX_SLIDE_MM_PER_FRAME = 8.0
RESET_GAP_S = 0.5  # paper: reset the temporal state after a timestamp gap > 0.5 s
RELOCK_PERIOD_FRAMES = 15
RELOCK_JUMP = 4.0
RELOCK_SSR_RATIO = 0.7
#: Weight of the newest frame in the running misfit level of the jump test.
_MISFIT_SMOOTHING = 0.1


def default_window_half_width(multiplier: int) -> int:
    """Window half-width in upsampled samples: ceil(MAX_SLIDE_MM_PER_FRAME * multiplier)."""
    return math.ceil(MAX_SLIDE_MM_PER_FRAME * multiplier)


@dataclass
class RegistrarCounters:
    """Monotonic event counters of one :class:`FiberRegistrar` (never decremented).

    ``frames``: calls to register; ``full_searches`` / ``windowed_searches``:
    which range was searched; ``failures``: frames whose status was
    "failed" (each also clears the temporal state); ``resets_gap``: resets
    because more than ``reset_gap_s`` passed since the previous result;
    ``resets_time_backwards``: resets because the timestamp went backwards;
    ``relock_checks``: full searches run beside a windowed one (relock on);
    ``relocks``: those whose answer replaced the window's.
    """

    frames: int = 0
    full_searches: int = 0
    windowed_searches: int = 0
    failures: int = 0
    resets_gap: int = 0
    resets_time_backwards: int = 0
    relock_checks: int = 0
    relocks: int = 0


Index = TypeVar("Index", int, float)


class _WindowedTracker(Generic[Index]):
    """The temporal state both registrars share: the previous start, its time, the resets.

    Subclasses call :meth:`_begin_frame` before registering a frame (it
    counts the frame and drops stale state) and :meth:`_end_frame` after.
    ``Index`` is the start's unit: upsampled samples (int) or mm (float).
    """

    def __init__(self, search_range: tuple[Index, Index], window_half_width: Index,
                 reset_gap_s: float) -> None:
        if not window_half_width > 0:
            raise ValueError(f"window_half_width must be positive, got {window_half_width}")
        if not reset_gap_s > 0.0:
            raise ValueError(f"reset_gap_s must be positive, got {reset_gap_s}")
        self.search_range: tuple[Index, Index] = search_range
        self.window_half_width: Index = window_half_width
        self.reset_gap_s = float(reset_gap_s)
        self.counters = RegistrarCounters()
        self._prev_index: Index | None = None
        self._prev_time_s = math.nan
        self._since_check = 0
        self._misfit_level = math.nan

    @property
    def previous_index(self) -> Index | None:
        """The previous frame's best start, or None after a reset."""
        return self._prev_index

    def reset(self) -> None:
        """Drop the temporal state; the next frame does a full search."""
        self._prev_index = None
        self._prev_time_s = math.nan
        self._since_check = 0
        self._misfit_level = math.nan

    def _relock_due(self, misfit: float, on_edge: bool = False) -> bool:
        """Whether a windowed frame with this ``misfit`` gets the full search beside it
        (every `RELOCK_PERIOD_FRAMES`, on a jump above `RELOCK_JUMP` times the running
        level, or ``on_edge``); updates the level, and counts the check when due."""
        self._since_check += 1
        level = self._misfit_level
        jumped = math.isfinite(level) and misfit > RELOCK_JUMP * level
        self._misfit_level = (misfit if not math.isfinite(level) else
                              level + _MISFIT_SMOOTHING * (misfit - level))
        if not (jumped or on_edge or self._since_check >= RELOCK_PERIOD_FRAMES):
            return False
        self._since_check = 0
        self.counters.relock_checks += 1
        return True

    def _relocked(self, misfit: float) -> None:
        """Count a relock whose answer has ``misfit``: the level restarts from it."""
        self.counters.relocks += 1
        self._misfit_level = misfit

    def next_window(self, timestamp_s: float) -> tuple[Index, Index] | None:
        """The window the next frame at ``timestamp_s`` would search (None = full range).

        Pure: does not change the state or the counters.
        """
        if self._prev_index is None:
            return None
        dt = timestamp_s - self._prev_time_s
        if dt < 0.0 or dt > self.reset_gap_s:
            return None
        lo, hi = self.search_range
        w = self.window_half_width
        return max(lo, self._prev_index - w), min(hi, self._prev_index + w)

    def _begin_frame(self, timestamp_s: float) -> tuple[bool, tuple[Index, Index] | None]:
        """Count a frame, drop stale state; (False, None) for a non-finite time (a failure)."""
        c = self.counters
        c.frames += 1
        t = float(timestamp_s)
        if not math.isfinite(t):
            self.reset()
            c.failures += 1
            return False, None
        if self._prev_index is not None:
            dt = t - self._prev_time_s
            if dt < 0.0:
                c.resets_time_backwards += 1
                self.reset()
            elif dt > self.reset_gap_s:
                c.resets_gap += 1
                self.reset()
        window = self.next_window(t)
        if window is None:
            c.full_searches += 1
        else:
            c.windowed_searches += 1
        return True, window

    def _end_frame(self, ok: bool, start: Index, timestamp_s: float) -> None:
        if ok:
            self._prev_index = start
            self._prev_time_s = float(timestamp_s)
        else:
            self.counters.failures += 1
            self.reset()


class FiberRegistrar(_WindowedTracker[int]):
    """Registers successive frames of one fiber, narrowing the search in time.

    With a previous successful result no more than ``reset_gap_s`` old, the
    search is the window ``[j_prev - w, j_prev + w]`` (``w`` =
    ``window_half_width`` upsampled samples; default
    :func:`default_window_half_width`) clipped to the digit's search range;
    otherwise it is the full range. The temporal state (previous index and
    timestamp) is dropped after a gap > ``reset_gap_s``, after the time
    goes backwards, and after a failed frame.

    Note: the window is fixed, not scaled with the gap: a frame arriving
    after several dropped frames (but within ``reset_gap_s``) searches the
    same +-w samples.

    ``relock``: check the window against a full search (module docstring).
    """

    def __init__(
        self,
        table: TunnelTable,
        window_half_width: int | None = None,
        reset_gap_s: float = RESET_GAP_S,
        *,
        relock: bool = False,
    ) -> None:
        if window_half_width is None:
            window_half_width = default_window_half_width(table.multiplier)
        if window_half_width < 1:
            raise ValueError(f"window_half_width must be >= 1, got {window_half_width}")
        super().__init__(table.search_range, int(window_half_width), reset_gap_s)
        self.table = table
        self.relock = bool(relock)

    def register(self, points: ArrayLike, timestamp_s: float) -> RegistrationResult:
        """Register one frame taken at ``timestamp_s`` (seconds, any epoch).

        Cost: one :func:`register_fiber` over the window or the full range.
        """
        timed, window = self._begin_frame(timestamp_s)
        if not timed:
            return failed_result(f"timestamp {timestamp_s!r} is not finite")
        result = register_fiber(points, self.table, window)
        if window is not None and result.ok and self.relock:
            result = self._checked(points, result)
        self._end_frame(result.ok, result.start_index, timestamp_s)
        return result

    def _checked(self, points: ArrayLike, windowed: RegistrationResult) -> RegistrationResult:
        """The window's answer, or the full search's when it shows the window on a wrong minimum.

        Cost: one full-range `register_fiber` every `RELOCK_PERIOD_FRAMES`
        windowed frames, or on a misfit jump.
        """
        if not self._relock_due(windowed.ssr_mm2):
            return windowed
        full = register_fiber(points, self.table, None)
        lo, hi = windowed.searched_range
        outside = full.ok and not lo <= full.start_index <= hi
        if outside and full.ssr_mm2 < RELOCK_SSR_RATIO * windowed.ssr_mm2:
            self._relocked(full.ssr_mm2)
            return full
        return windowed


class GratingRegistrar(_WindowedTracker[float]):
    """Places successive frames of one fiber in the hub frame from its gratings, in time.

    Per frame :func:`register_gratings` over the window ``[s_prev - w,
    s_prev + w]`` mm (default ``w`` = :data:`MAX_SLIDE_MM_PER_FRAME`)
    clipped to the digit's range, or the full range, then
    :func:`fiber_in_hub`. The window and its resets are
    :class:`FiberRegistrar`'s (gap > ``reset_gap_s``, time going backwards,
    a failed frame, which includes a frame whose registration succeeded but
    whose free part failed the lost-grating policy). ``relock`` (on by
    default): the full search beside the window (module docstring), counted
    in ``counters.relock_*``.
    """

    def __init__(
        self,
        tunnel: TunnelSpec | TunnelTable,
        fiber: FiberSpec,
        window_half_width_mm: float = MAX_SLIDE_MM_PER_FRAME,
        reset_gap_s: float = RESET_GAP_S,
        *,
        relock: bool = True,
    ) -> None:
        _, lo, hi = tunnel_points_and_range(tunnel)
        super().__init__((lo, hi), float(window_half_width_mm), reset_gap_s)
        self.tunnel = tunnel
        self.fiber = fiber
        self.relock = bool(relock)

    def register(self, wavelengths_pm: ArrayLike, timestamp_s: float) -> HubShape:
        """One frame of wavelengths (3, n_gratings) pm, NaN for a lost peak.

        Bad wavelengths (wrong shape, +-inf, not pm) give a failed frame.
        Cost: :func:`curvature_from_wavelengths`, then :meth:`register_curvature`.
        """
        try:
            solved = curvature_from_wavelengths(wavelengths_pm, self.fiber)
        except ValueError as exc:
            timed, _ = self._begin_frame(timestamp_s)  # a bad time already counted the failure
            if timed:
                self._end_frame(False, math.nan, timestamp_s)
            return failed_hub_shape(str(exc), self.fiber)
        return self.register_curvature(solved.k1k2_per_mm, ~solved.missing, timestamp_s)

    def register_curvature(self, k1k2: ArrayLike, valid: ArrayLike,
                           timestamp_s: float) -> HubShape:
        """One frame of per-grating curvature (n_gratings, 2) and its ``valid`` mask.

        Cost: one :func:`register_gratings` (window or full range) and one
        :func:`fiber_in_hub`.
        """
        timed, window = self._begin_frame(timestamp_s)
        if not timed:
            return failed_hub_shape(f"timestamp {timestamp_s!r} is not finite", self.fiber)
        reg = register_gratings(k1k2, valid, self.fiber, self.tunnel, window=window)
        if window is not None and reg.ok and self.relock:
            reg = self._checked(k1k2, valid, reg)
        result = fiber_in_hub(k1k2, valid, self.fiber, self.tunnel, reg)
        self._end_frame(result.ok, result.start_index_mm, timestamp_s)
        return result

    def _checked(self, k1k2: ArrayLike, valid: ArrayLike,
                 windowed: GratingRegistration) -> GratingRegistration:
        """The window's answer, or the full search's when it shows the window on a wrong minimum.

        Cost: one full-range `register_gratings` every `RELOCK_PERIOD_FRAMES`
        windowed frames, on a misfit jump, or when the winner is on the window's edge.
        """
        misfit = windowed.cost_per_mm ** 2
        lo, hi = windowed.searched_range
        edge = windowed.starts_mm[[0, -1]]
        on_edge = bool((windowed.start_index_mm == edge[0] and lo > self.search_range[0])
                       or (windowed.start_index_mm == edge[-1] and hi < self.search_range[1]))
        if not self._relock_due(misfit, on_edge):
            return windowed
        full = register_gratings(k1k2, valid, self.fiber, self.tunnel)
        outside = full.ok and not lo <= full.start_index_mm <= hi
        if outside and full.cost_per_mm ** 2 < RELOCK_SSR_RATIO * misfit:
            self._relocked(full.cost_per_mm ** 2)
            return full
        return windowed
