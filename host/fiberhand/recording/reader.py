"""`read_session`: an MCAP recording back into numpy arrays on one time axis.

The file is read front to back by mcap's stream reader with CRC checks on
(chunks and the data section), so a truncated or corrupted file fails with
`RecordingFormatError` naming it, instead of giving fewer frames. Messages
are decoded with the generated classes after checking that each known
topic's schema is the expected protobuf type; unknown topics are skipped
(newer writers may add some). Cost: the whole file is read and decompressed
once, from memory; O(file size + total array size) memory.
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from numpy.typing import NDArray

from fiberhand.handmodel.tables import N_LANDMARKS, N_PARAMETERS
from fiberhand.recording import frames
from fiberhand.recording.frames import N_DIGITS, BoolArray, FloatArray
from fiberhand.recording.metadata import FORMAT_VERSION, SessionMetadata, metadata_from_proto

IntArray = NDArray[np.int64]


class RecordingFormatError(ValueError):
    """The file is not a complete, valid fiberhand recording; the message names it."""


@dataclass(frozen=True)
class Session:
    """A recorded session on the union of all frame timestamps ``t_ns`` (T,).

    Each kind has a presence mask; where a kind has no message at a time its
    arrays are NaN (and ``valid`` False). ``wavelengths_pm`` is meaningful
    only where ``valid``; ``markers_mm`` is NaN where occluded.
    """

    path: Path
    metadata: SessionMetadata
    t_ns: IntArray  # (T,) strictly increasing
    wavelengths_pm: FloatArray  # (T, 5, n_gratings, n_cores)
    valid: BoolArray  # (T, 5, n_gratings, n_cores)
    wavelengths_present: BoolArray  # (T, 5): digit in the wavelength frame at t
    has_wavelengths: BoolArray  # (T,): a wavelength frame at t (maybe with no digit)
    fibers_mm: FloatArray  # (T, 5, n_shape_points, 3) hub frame
    tunnel_start_index: FloatArray  # (T, 5)
    fibers_present: BoolArray  # (T, 5)
    has_fibers: BoolArray  # (T,)
    theta: FloatArray  # (T, 28)
    landmarks_mm: FloatArray  # (T, 21, 3) world frame
    world_from_hub: FloatArray  # (T, 4, 4)
    has_pose: BoolArray  # (T,)
    markers_mm: FloatArray  # (T, n_markers, 3) world frame
    has_markers: BoolArray  # (T,): a mocap frame at t

    @property
    def t_s(self) -> FloatArray:
        return self.t_ns / 1e9  # correctly rounded, unlike * 1e-9

    @property
    def marker_names(self) -> tuple[str, ...]:
        return self.metadata.marker_names

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.shape[0])


# Errors the mcap / protobuf / decompression layers raise on damaged input.
_DAMAGE: tuple[type[BaseException], ...] = (
    McapError, DecodeError, struct.error, EOFError, UnicodeDecodeError,
)
try:  # the decompressors' own error types
    import zstandard

    _DAMAGE += (zstandard.ZstdError,)
except ImportError:  # pragma: no cover
    pass


def read_session(path: str | os.PathLike[str]) -> Session:
    """Read a recording written by `SessionWriter` (or any writer of the same schema).

    Raises `FileNotFoundError` if absent, `RecordingFormatError` (naming the
    file) if it is truncated, corrupt, of a newer format, or inconsistent.
    """
    p = Path(path)
    data = p.read_bytes()
    try:
        return _read(p, data)
    except RecordingFormatError:
        raise
    except _DAMAGE as e:
        raise RecordingFormatError(
            f"{p}: not a complete MCAP recording ({type(e).__name__}: {e}); it may be "
            "truncated or corrupted - write it again"
        ) from e
    except ValueError as e:
        raise RecordingFormatError(f"{p}: {e}") from e


def _read(path: Path, data: bytes) -> Session:
    # From memory: a corrupted length then reads short (EndOfFile) instead of allocating
    # its claimed size; and no record can be longer than the file.
    reader = NonSeekingReader(io.BytesIO(data), validate_crcs=True, record_size_limit=len(data))
    messages: dict[str, list[Any]] = {topic: [] for topic in frames.TOPICS}
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        cls = frames.TOPICS.get(channel.topic)
        if cls is None:
            continue
        want = cls.DESCRIPTOR.full_name
        if (
            schema is None
            or schema.encoding != SchemaEncoding.Protobuf
            or channel.message_encoding != MessageEncoding.Protobuf
            or schema.name != want
        ):
            got = "no schema" if schema is None else f"{schema.encoding} schema {schema.name!r}"
            raise RecordingFormatError(
                f"{path}: topic {channel.topic} should carry protobuf {want}, has {got}"
            )
        msg = cls.FromString(message.data)
        if channel.topic != frames.TOPIC_METADATA and msg.timestamp_ns != message.log_time:
            raise RecordingFormatError(
                f"{path}: {channel.topic} message log time {message.log_time} ns differs from "
                f"its timestamp {msg.timestamp_ns} ns"
            )
        messages[channel.topic].append(msg)

    meta_msgs = messages[frames.TOPIC_METADATA]
    if len(meta_msgs) != 1:
        raise RecordingFormatError(
            f"{path}: expected one {frames.TOPIC_METADATA} message, found {len(meta_msgs)}"
        )
    if meta_msgs[0].format_version > FORMAT_VERSION:
        raise RecordingFormatError(
            f"{path}: recording format {meta_msgs[0].format_version} is newer than this reader "
            f"({FORMAT_VERSION}); update fiberhand"
        )
    meta = metadata_from_proto(meta_msgs[0])

    times: dict[str, IntArray] = {}
    for topic, msgs in messages.items():
        if topic == frames.TOPIC_METADATA:
            continue
        stamps = [m.timestamp_ns for m in msgs]
        if stamps and max(stamps) >= 2**63:
            raise RecordingFormatError(f"{path}: {topic} has a timestamp beyond 2^63 ns")
        t = np.array(stamps, dtype=np.int64)
        if np.any(np.diff(t) <= 0):
            raise RecordingFormatError(f"{path}: {topic} timestamps do not strictly increase")
        times[topic] = t
    t_all = np.unique(np.concatenate([np.zeros(0, np.int64), *times.values()]))
    n = t_all.shape[0]
    g, c, s, m = meta.n_gratings, meta.n_cores, meta.n_shape_points, meta.n_markers

    def fill(topic: str, parse: Callable[[Any], tuple[Any, ...]], outs: tuple[Any, ...]) -> None:
        rows = np.searchsorted(t_all, times[topic])
        for row, msg in zip(rows, messages[topic], strict=True):
            for out, value in zip(outs, parse(msg), strict=True):
                out[row] = value

    wl = np.full((n, N_DIGITS, g, c), np.nan)
    valid = np.zeros((n, N_DIGITS, g, c), dtype=bool)
    wl_present = np.zeros((n, N_DIGITS), dtype=bool)
    fill(frames.TOPIC_WAVELENGTHS, lambda x: frames.parse_wavelength_frame(meta, x),
         (wl, valid, wl_present))
    fib = np.full((n, N_DIGITS, s, 3), np.nan)
    start = np.full((n, N_DIGITS), np.nan)
    fib_present = np.zeros((n, N_DIGITS), dtype=bool)
    fill(frames.TOPIC_FIBERS, lambda x: frames.parse_true_fiber_shapes(meta, x),
         (fib, start, fib_present))
    theta = np.full((n, N_PARAMETERS), np.nan)
    lm = np.full((n, N_LANDMARKS, 3), np.nan)
    w = np.full((n, 4, 4), np.nan)
    fill(frames.TOPIC_POSE, frames.parse_true_pose, (theta, lm, w))
    markers = np.full((n, m, 3), np.nan)
    fill(frames.TOPIC_MARKERS, lambda x: (frames.parse_mocap_markers(meta, x),), (markers,))

    return Session(
        path=path,
        metadata=meta,
        t_ns=t_all,
        wavelengths_pm=wl,
        valid=valid,
        wavelengths_present=wl_present,
        has_wavelengths=np.isin(t_all, times[frames.TOPIC_WAVELENGTHS]),
        fibers_mm=fib,
        tunnel_start_index=start,
        fibers_present=fib_present,
        has_fibers=np.isin(t_all, times[frames.TOPIC_FIBERS]),
        theta=theta,
        landmarks_mm=lm,
        world_from_hub=w,
        has_pose=np.isin(t_all, times[frames.TOPIC_POSE]),
        markers_mm=markers,
        has_markers=np.isin(t_all, times[frames.TOPIC_MARKERS]),
    )
