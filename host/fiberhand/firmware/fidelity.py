"""How closely the firmware follows the float reference, frame by frame.

The reference is `register_session` + `solve_session` on the same session,
tables, hand and placement the firmware was given. Two figures (issue
"Fixed-point firmware pipeline", section 4):

- fingertip landmark difference (mm) over frames both solved, all five tips;
- registration index agreement: the fraction of fiber-frames, registered by
  either side, where both registered at the same upsampled start index.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fiberhand.firmware.replay import FirmwarePoses
from fiberhand.reference import PosedSession, RegisteredSession

#: Landmark index of each fingertip (thumb .. pinky), handmodel LANDMARKS order.
FINGERTIPS = (4, 8, 12, 16, 20)


@dataclass(frozen=True)
class Fidelity:
    frames_compared: int
    fingertip_diff_mm_p50: float
    fingertip_diff_mm_p99: float
    fingertip_diff_mm_max: float
    fiber_frames_compared: int
    registration_index_agreement: float
    solved_disagreements: int  # frames one side solved and the other did not

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def fingertip_differences(reference: PosedSession, firmware: FirmwarePoses) -> np.ndarray:
    """(n, 5) fingertip distances (mm) on the frames both solved."""
    if reference.t_ns.shape != firmware.t_ns.shape or np.any(reference.t_ns != firmware.t_ns):
        raise ValueError("reference and firmware poses are not of the same frames")
    ref_solved = np.all(np.isfinite(reference.theta), axis=1)
    both = ref_solved & firmware.solved
    tips = list(FINGERTIPS)
    d = reference.landmarks_mm[both][:, tips] - firmware.landmarks_mm[both][:, tips]
    return np.asarray(np.linalg.norm(d, axis=2))


def compare(registered: RegisteredSession, reference: PosedSession, firmware: FirmwarePoses,
            multiplier: int) -> Fidelity:
    diffs = fingertip_differences(reference, firmware)
    ref_index = np.where(registered.ok, np.round(registered.start_index_mm * multiplier), -1)
    fw_ok = firmware.start_index >= 0
    either = registered.ok | fw_ok
    agree = registered.ok & fw_ok & (ref_index == firmware.start_index)
    ref_solved = np.all(np.isfinite(reference.theta), axis=1)
    flat = diffs.reshape(-1)
    return Fidelity(
        frames_compared=int(diffs.shape[0]),
        fingertip_diff_mm_p50=float(np.percentile(flat, 50)) if flat.size else float("nan"),
        fingertip_diff_mm_p99=float(np.percentile(flat, 99)) if flat.size else float("nan"),
        fingertip_diff_mm_max=float(flat.max()) if flat.size else float("nan"),
        fiber_frames_compared=int(either.sum()),
        registration_index_agreement=float(agree.sum() / max(int(either.sum()), 1)),
        solved_disagreements=int(np.count_nonzero(ref_solved != firmware.solved)),
    )
