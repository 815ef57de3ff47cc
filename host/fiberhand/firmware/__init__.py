"""The host's side of the firmware: its fixed-point encodings, the x86 replay, fidelity.

`encode` (Q formats of the firmware's inputs), `replay` (`replay_session`:
a recorded session through ``fh_replay``), `fidelity` (`compare`: the
firmware against the float reference frame by frame).
"""

from fiberhand.firmware.fidelity import FINGERTIPS, Fidelity, compare, fingertip_differences
from fiberhand.firmware.replay import (
    DIGIT_STATUS,
    FirmwarePoses,
    ReplayError,
    replay_binary,
    replay_session,
)

__all__ = [
    "DIGIT_STATUS", "FINGERTIPS", "Fidelity", "FirmwarePoses", "ReplayError", "compare",
    "fingertip_differences", "replay_binary", "replay_session",
]
