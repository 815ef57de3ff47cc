"""Session recordings (issue 4 §3-4): MCAP files with the protobuf schemas of proto/, and
C3D export of the mocap markers. See README.md."""

from fiberhand.recording.c3d import C3dFormatError, C3dMarkers, read_c3d, write_c3d
from fiberhand.recording.frames import (
    TOPIC_FIBERS,
    TOPIC_MARKERS,
    TOPIC_METADATA,
    TOPIC_POSE,
    TOPIC_WAVELENGTHS,
    TOPICS,
)
from fiberhand.recording.metadata import FORMAT_VERSION, ErrorSource, SessionMetadata
from fiberhand.recording.reader import RecordingFormatError, Session, read_session
from fiberhand.recording.writer import SessionWriter

__all__ = [
    "FORMAT_VERSION",
    "TOPICS",
    "TOPIC_FIBERS",
    "TOPIC_MARKERS",
    "TOPIC_METADATA",
    "TOPIC_POSE",
    "TOPIC_WAVELENGTHS",
    "C3dFormatError",
    "C3dMarkers",
    "ErrorSource",
    "RecordingFormatError",
    "Session",
    "SessionMetadata",
    "SessionWriter",
    "read_c3d",
    "read_session",
    "write_c3d",
]
