"""The factory calibration station: mocap in lab formats, clocks, tunnel alignment, records.

Ingest (`read_capture`: C3D or Motive CSV into the Z-up lab frame, axes
checked from the hub markers; `load_marker_set`: which label is which
marker), time alignment (`estimate_offset`, `resample_markers`), the
range-of-motion phase (`select_range_of_motion`), and the two jobs:
`factory_calibration` (+ `write_factory_outputs`) and `transfer_calibration`.
The commands are in ``commands.py`` (``fiberhand calibrate``). See README.md.
"""

from fiberhand.station.capture import (
    Capture,
    CaptureError,
    check_axes,
    check_hub_geometry,
    check_up_axis,
    read_capture,
)
from fiberhand.station.markerset import (
    DEFAULT_MARKER_SET,
    MarkerSet,
    MarkerSetError,
    load_marker_set,
)
from fiberhand.station.motive import (
    SUPPORTED_VERSIONS,
    MotiveFormatError,
    MotiveMarkers,
    read_motive_csv,
    write_motive_csv,
)
from fiberhand.station.phase import NoRangeOfMotionError, PhaseSelection, select_range_of_motion
from fiberhand.station.timesync import SyncError, TimeSync, estimate_offset, resample_markers
from fiberhand.station.workflow import (
    FactoryResult,
    StationError,
    StationLimits,
    TransferResult,
    append_log,
    factory_calibration,
    prepare_session,
    read_calibration_tables,
    transfer_calibration,
    write_factory_outputs,
)

__all__ = [
    "DEFAULT_MARKER_SET", "SUPPORTED_VERSIONS", "Capture", "CaptureError", "FactoryResult",
    "MarkerSet", "MarkerSetError", "MotiveFormatError", "MotiveMarkers", "NoRangeOfMotionError",
    "PhaseSelection", "StationError", "StationLimits", "SyncError", "TimeSync",
    "TransferResult", "append_log", "check_axes", "check_hub_geometry", "check_up_axis",
    "estimate_offset", "factory_calibration", "load_marker_set", "prepare_session",
    "read_calibration_tables", "read_capture", "read_motive_csv", "resample_markers",
    "select_range_of_motion", "transfer_calibration", "write_factory_outputs",
    "write_motive_csv",
]
