"""The generated protobuf module for proto/fiberhand/v1/recording.proto, with a clear error
when `make setup` has not generated it yet."""

from __future__ import annotations

try:
    from fiberhand.recording._pb.fiberhand.v1 import recording_pb2 as pb
except ImportError as e:  # pragma: no cover - only before the first `make setup`
    raise ImportError(
        "fiberhand.recording: the generated protobuf code (host/fiberhand/recording/_pb) is "
        "missing or stale; run `make setup` or "
        "`build/venv/bin/python host/fiberhand/recording/codegen.py`"
    ) from e

__all__ = ["pb"]
