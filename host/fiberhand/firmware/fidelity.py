"""How closely the firmware follows the float reference, frame by frame.

The reference is `register_session` + `solve_session` on the same session,
tables, hand and placement the firmware was given. The figures (issue
"Fixed-point firmware pipeline", section 4):

- fingertip landmark difference (mm) over frames both solved, all five tips;
- registration index agreement: the fraction of fiber-frames, registered by
  either side, where both registered at the same upsampled start index;
- the flips (fiber-frames registered at different indices) and the largest
  fingertip difference away from them: a flip between two placements whose
  curvature misfits tie to a few parts per million moves the pose by up to
  a couple of millimetres, and the previous-frame term carries it for a few
  frames (FLIP_AFTERMATH_FRAMES are left out of that maximum).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from fiberhand.firmware.replay import FirmwarePoses
from fiberhand.reference import PosedSession, RegisteredSession

#: Landmark index of each fingertip (thumb .. pinky), handmodel LANDMARKS order.
FINGERTIPS = (4, 8, 12, 16, 20)
#: Frames after a registration flip left out of ``fingertip_diff_mm_max_away_from_flips``.
FLIP_AFTERMATH_FRAMES = 30


@dataclass(frozen=True)
class Fidelity:
    frames_compared: int
    fingertip_diff_mm_p50: float
    fingertip_diff_mm_p99: float
    fingertip_diff_mm_max: float
    fingertip_diff_mm_max_away_from_flips: float
    fiber_frames_compared: int
    registration_index_agreement: float
    registration_flips: int
    solved_disagreements: int  # frames one side solved and the other did not

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


@dataclass(frozen=True)
class FrameComparison:
    """Per frame: fingertip distances (G, 5; NaN unless both solved) and the flip mask (G, 5)."""

    tips_mm: NDArray[np.float64]
    both_solved: NDArray[np.bool_]
    registered_either: NDArray[np.bool_]
    flipped: NDArray[np.bool_]

    def away_from_flips(self) -> NDArray[np.bool_]:
        """Frames at least FLIP_AFTERMATH_FRAMES after every flip (and not at one)."""
        calm = np.ones(self.flipped.shape[0], dtype=bool)
        for g in np.flatnonzero(self.flipped.any(axis=1)):
            calm[g : g + FLIP_AFTERMATH_FRAMES] = False
        return calm


def compare_frames(registered: RegisteredSession, reference: PosedSession,
                   firmware: FirmwarePoses, multiplier: int) -> FrameComparison:
    if reference.t_ns.shape != firmware.t_ns.shape or np.any(reference.t_ns != firmware.t_ns):
        raise ValueError("reference and firmware poses are not of the same frames")
    both = np.all(np.isfinite(reference.theta), axis=1) & firmware.solved
    tips = list(FINGERTIPS)
    d = np.linalg.norm(reference.landmarks_mm[:, tips] - firmware.landmarks_mm[:, tips], axis=2)
    d = np.where(both[:, None], d, np.nan)
    ref_index = np.where(registered.ok, np.round(registered.start_index_mm * multiplier), -1)
    either = registered.ok | firmware.fibers_ok
    flipped = either & (ref_index != firmware.start_index)
    return FrameComparison(d, both, either, flipped)


def summarize(comparisons: list[FrameComparison], solved_disagreements: int) -> Fidelity:
    """One Fidelity over the frames of several recordings."""
    tips = np.concatenate([c.tips_mm[c.both_solved].reshape(-1) for c in comparisons])
    calm = np.concatenate([c.tips_mm[c.both_solved & c.away_from_flips()].reshape(-1)
                           for c in comparisons])
    either = sum(int(c.registered_either.sum()) for c in comparisons)
    flips = sum(int(c.flipped.sum()) for c in comparisons)

    def stat(values: np.ndarray, fn: str) -> float:
        if not values.size:
            return float("nan")
        return float(np.max(values) if fn == "max" else np.percentile(values, float(fn)))

    return Fidelity(
        frames_compared=sum(int(c.both_solved.sum()) for c in comparisons),
        fingertip_diff_mm_p50=stat(tips, "50"),
        fingertip_diff_mm_p99=stat(tips, "99"),
        fingertip_diff_mm_max=stat(tips, "max"),
        fingertip_diff_mm_max_away_from_flips=stat(calm, "max"),
        fiber_frames_compared=either,
        registration_index_agreement=1.0 - flips / max(either, 1),
        registration_flips=flips,
        solved_disagreements=solved_disagreements,
    )


def compare(registered: RegisteredSession, reference: PosedSession, firmware: FirmwarePoses,
            multiplier: int) -> Fidelity:
    ref_solved = np.all(np.isfinite(reference.theta), axis=1)
    return summarize([compare_frames(registered, reference, firmware, multiplier)],
                     int(np.count_nonzero(ref_solved != firmware.solved)))
