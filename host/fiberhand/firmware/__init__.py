"""The host's side of the firmware: its fixed-point encodings, the x86 replay, fidelity.

`encode` (Q formats of the firmware's inputs), `replay` (`replay_session`:
a recorded session through ``fh_replay``), `fidelity` (`compare`,
`compare_frames`, `summarize`: the firmware against the float reference
frame by frame).
"""

from fiberhand.firmware.fidelity import (
    FINGERTIPS,
    Fidelity,
    FrameComparison,
    compare,
    compare_frames,
    summarize,
)
from fiberhand.firmware.replay import (
    DIGIT_STATUS,
    FirmwarePoses,
    ReplayError,
    replay_binary,
    replay_session,
)

__all__ = [
    "DIGIT_STATUS", "FINGERTIPS", "Fidelity", "FirmwarePoses", "FrameComparison", "ReplayError",
    "compare", "compare_frames", "replay_binary", "replay_session", "summarize",
]
