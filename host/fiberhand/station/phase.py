"""Which frames of a session are its range-of-motion phase.

The tunnel alignment needs the paper's range-of-motion protocol: the hand
held still (dorsum up) while every finger flexes, pinches and splays, so
the loop markers sweep the fibers' working range. `select_range_of_motion`
decides from two things:

1. **metadata**: a recording whose ``phase`` names another phase
   (``manipulation``) has none; ``range_of_motion`` means the whole
   recording; an empty or other phase (a combined session) is left to
2. **motion content**: the longest run of frames in which the hub is
   still in the lab (hub-marker speed below `HUB_STILL_MM_S`, smoothed
   over `SMOOTH_S`), at least `MIN_DURATION_S` long.

Either way the selected frames must exercise the fingers: every digit's
distal loop marker must travel at least `MIN_SWEEP_MM` in the hub frame
(its 5-95 % range), else there is no range of motion to align from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fiberhand.glove import DIGITS

FloatArray = NDArray[np.float64]

RANGE_OF_MOTION = "range_of_motion"
#: Phases that are known not to hold the protocol.
OTHER_PHASES = ("manipulation",)
HUB_STILL_MM_S = 40.0
SMOOTH_S = 0.5
MIN_DURATION_S = 1.0
MIN_SWEEP_MM = 8.0


class NoRangeOfMotionError(ValueError):
    """The session has no range-of-motion phase; the message says what was found."""


@dataclass(frozen=True)
class PhaseSelection:
    frames: NDArray[np.int64]  # indices into the glove frames
    source: str  # "metadata" or "motion content"
    sweep_mm: dict[str, float]  # per digit, the distal loop marker's 5-95 % range

    def as_dict(self) -> dict[str, object]:
        return {"source": self.source, "frames": int(self.frames.size),
                "first_frame": int(self.frames[0]), "last_frame": int(self.frames[-1]),
                "distal_sweep_mm": self.sweep_mm}


def _still_runs(t_s: FloatArray, hub_centre: FloatArray) -> list[tuple[int, int]]:
    """[start, stop) runs of frames with the smoothed hub speed below the threshold."""
    speed = np.full(t_s.size, np.inf)
    dt = np.diff(t_s)
    step = np.linalg.norm(np.diff(hub_centre, axis=0), axis=1) / np.where(dt > 0, dt, np.nan)
    speed[1:] = np.where(np.isfinite(step), step, np.inf)
    speed[0] = speed[1] if t_s.size > 1 else np.inf
    period = float(np.median(dt)) if dt.size else 1.0
    w = max(1, int(round(SMOOTH_S / period)))
    finite = np.where(np.isfinite(speed), speed, 1e9)
    smooth = np.convolve(finite, np.ones(w) / w, mode="same")
    still = smooth < HUB_STILL_MM_S
    runs, start = [], None
    for k, s in enumerate([*still, False]):
        if s and start is None:
            start = k
        elif not s and start is not None:
            runs.append((start, k))
            start = None
    return runs


def _sweep(distal_hub: FloatArray, frames: NDArray[np.int64]) -> dict[str, float]:
    out = {}
    for d, name in enumerate(DIGITS):
        pts = distal_hub[frames, d]
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if pts.shape[0] < 2:
            out[name] = 0.0
            continue
        lo, hi = np.percentile(pts, [5, 95], axis=0)
        out[name] = float(np.linalg.norm(hi - lo))
    return out


def check_phase_metadata(phase: str, source: str = "the session") -> None:
    """`NoRangeOfMotionError` when the metadata names a phase that is not a range of motion."""
    if phase in OTHER_PHASES:
        raise NoRangeOfMotionError(f"{source} is a {phase!r} recording (its metadata): the "
                                   "tunnel alignment needs the range-of-motion protocol")


def select_range_of_motion(phase: str, t_s: FloatArray, hub_centre_lab: FloatArray,
                           distal_hub: FloatArray, source: str = "the session"
                           ) -> PhaseSelection:
    """The range-of-motion frames (module docstring).

    ``t_s`` (G,) glove frame times; ``hub_centre_lab`` (G, 3) the visible hub
    markers' centroid in the lab (NaN if none); ``distal_hub`` (G, 5, 3)
    each digit's distal loop marker in the hub frame (NaN if unseen).
    Raises `NoRangeOfMotionError`.
    """
    check_phase_metadata(phase, source)
    if phase == RANGE_OF_MOTION:
        frames = np.arange(t_s.size, dtype=np.int64)
        how = "metadata"
    else:
        runs = [(a, b) for a, b in _still_runs(t_s, hub_centre_lab)
                if t_s[b - 1] - t_s[a] >= MIN_DURATION_S]
        if not runs:
            raise NoRangeOfMotionError(
                f"{source} (phase {phase!r}) has no stretch of at least {MIN_DURATION_S:g} s "
                f"with the hand held still (hub below {HUB_STILL_MM_S:g} mm/s): no "
                "range-of-motion phase")
        a, b = max(runs, key=lambda r: r[1] - r[0])
        frames = np.arange(a, b, dtype=np.int64)
        how = "motion content"
    sweep = _sweep(distal_hub, frames)
    idle = [f"{d} {v:.1f} mm" for d, v in sweep.items() if v < MIN_SWEEP_MM]
    if idle:
        raise NoRangeOfMotionError(
            f"{source}: the fingers do not move through a range of motion (distal loop marker "
            f"travel {', '.join(idle)}; need {MIN_SWEEP_MM:g} mm each)")
    return PhaseSelection(frames, how, sweep)
