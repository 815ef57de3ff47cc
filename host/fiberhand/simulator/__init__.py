"""Glove + motion-capture simulator, part 1: the subject and the motion (issue 4 §1).

- `subjects`: ANSUR II hand sizes in the glove's range, a "model" shape
  (scaled from the measurement) and a "true" shape (bones perturbed by the
  between-person spread) per subject.
- `motion`: the `Motion` type and validated loading of the Leap recordings.
- `retarget`: Leap recordings retargeted onto a subject (per-frame fit to
  scaled bone directions, 60 Hz), phase "manipulation".
- `rom`: the scripted range-of-motion protocol, phase "range_of_motion".
- `sensor`: the glove and interrogator error sources (per glove, per don,
  per frame), each with a default, a reason and a switch.
- `data`: where the input data lives (``<repo>/data``).

See README.md.
"""

from fiberhand.simulator.data import DEFAULT_DATA_DIR, DataNotFoundError, data_dir, data_file
from fiberhand.simulator.motion import (
    PHASES,
    RATE_HZ,
    LeapRecording,
    Motion,
    MotionFlag,
    MotionFormatError,
    MotionStep,
    leap_files,
    load_leap,
    parse_leap,
)
from fiberhand.simulator.retarget import (
    LEAP_TO_WORLD,
    ResidualWeights,
    RetargetConfig,
    RetargetResult,
    retarget_recording,
)
from fiberhand.simulator.rom import ContactSolve, pinch_pose, rom_motion, side_rub_pose
from fiberhand.simulator.sensor import (
    DEFAULT_ERROR_SOURCES,
    ErrorModel,
    ErrorSource,
    GloveInstance,
    Interrogator,
    SessionState,
    glove_instance,
    session_state,
    shifted_loops,
)
from fiberhand.simulator.subjects import (
    BONE_SD_FRACTION,
    GLOVE_HAND_LENGTH_RANGE_MM,
    AnsurHands,
    Subject,
    load_ansur,
    perturb_bones,
    sample_subjects,
)

__all__ = [
    "DEFAULT_ERROR_SOURCES", "ErrorModel", "ErrorSource", "GloveInstance", "Interrogator",
    "SessionState", "glove_instance", "session_state", "shifted_loops",
    "BONE_SD_FRACTION", "DEFAULT_DATA_DIR", "GLOVE_HAND_LENGTH_RANGE_MM", "LEAP_TO_WORLD",
    "PHASES", "RATE_HZ", "AnsurHands", "ContactSolve", "DataNotFoundError", "LeapRecording",
    "Motion", "MotionFlag", "MotionFormatError", "MotionStep", "ResidualWeights",
    "RetargetConfig", "RetargetResult", "Subject", "data_dir", "data_file", "leap_files",
    "load_ansur", "load_leap", "parse_leap", "perturb_bones", "pinch_pose", "retarget_recording",
    "rom_motion", "sample_subjects", "side_rub_pose",
]
