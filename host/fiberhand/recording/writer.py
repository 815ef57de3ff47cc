"""`SessionWriter`: a session's messages into an MCAP file, atomically.

The file is written under a temporary name in the target's folder
(``.<name>.<random>.partial``) and renamed onto the final path only by a
successful `SessionWriter.close` (after flush and fsync), so a crash or an
exception never leaves a half-written file under the final name. Leaving the
``with`` block by an exception deletes the temporary file. An existing file
at the final path is replaced (atomically) on success.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.well_known import MessageEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import register_schema
from numpy.typing import ArrayLike

from fiberhand.recording import frames
from fiberhand.recording.metadata import SessionMetadata, metadata_to_proto, software_version


class SessionWriter:
    """Write one session: ``with SessionWriter(path, metadata) as w: w.write_frame(...)``.

    Timestamps are integer nanoseconds; on each topic they must strictly
    increase (gaps are fine). Each ``write_*`` call writes one message whose
    MCAP log time (and publish time) is its timestamp; the metadata goes on
    its topic at log time 0 when the writer opens. Cost per call: O(array
    size) to build the message, plus zstd compression of each 1 MiB chunk.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: SessionMetadata,
        *,
        compression: CompressionType = CompressionType.ZSTD,
        chunk_size: int = 1024 * 1024,
    ) -> None:
        self.path = Path(path)
        self.metadata = metadata
        self._last_t: dict[str, int] = {}
        self.n_messages: dict[str, int] = dict.fromkeys(frames.TOPICS, 0)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{self.path.name}.", suffix=".partial", dir=self.path.parent
        )
        self._tmp_path = Path(tmp)
        os.chmod(tmp, default_file_mode())  # mkstemp's 0600 would survive the rename
        self._file: IO[bytes] | None = os.fdopen(fd, "wb")
        try:
            # mcap's writer with every CRC on (chunks, data section, summary): the
            # data-section CRC is what catches a damaged record header (an unknown
            # opcode would otherwise be skipped, as the MCAP spec says readers must).
            self._mcap = McapWriter(
                self._file, chunk_size=chunk_size, compression=compression,
                enable_crcs=True, enable_data_crcs=True,
            )
            self._mcap.start(
                profile="", library=f"fiberhand {software_version()}; {LIBRARY_IDENTIFIER}"
            )
            self._channels: dict[str, int] = {}
            self._write(frames.TOPIC_METADATA, 0, metadata_to_proto(metadata))
        except BaseException:
            self.abort()
            raise

    # ------------------------------------------------------------ frames

    def write_wavelengths(
        self, t_ns: int, wavelengths_pm: ArrayLike, valid: ArrayLike,
        present: ArrayLike | None = None,
    ) -> None:
        """Interrogator peaks (5, n_gratings, n_cores) pm and their valid flags (bool).

        ``present`` (5,) bool, default all: a False digit is left out (absent fiber).
        """
        msg = frames.wavelength_frame(self.metadata, t_ns, wavelengths_pm, valid, present)
        self._write(frames.TOPIC_WAVELENGTHS, msg.timestamp_ns, msg)

    def write_true_fibers(
        self, t_ns: int, fibers_mm: ArrayLike, tunnel_start_index: ArrayLike,
        present: ArrayLike | None = None,
    ) -> None:
        """True shapes (5, n_shape_points, 3) mm in the hub frame, tunnel start per digit (5,)."""
        msg = frames.true_fiber_shapes(self.metadata, t_ns, fibers_mm, tunnel_start_index, present)
        self._write(frames.TOPIC_FIBERS, msg.timestamp_ns, msg)

    def write_true_pose(
        self, t_ns: int, theta: ArrayLike, landmarks_mm: ArrayLike, world_from_hub: ArrayLike
    ) -> None:
        """True theta (28,), landmarks (21, 3) mm world frame, world_from_hub (4, 4)."""
        msg = frames.true_pose(t_ns, theta, landmarks_mm, world_from_hub)
        self._write(frames.TOPIC_POSE, msg.timestamp_ns, msg)

    def write_markers(
        self, t_ns: int, markers_mm: ArrayLike, occluded: ArrayLike | None = None
    ) -> None:
        """Mocap markers (n_markers, 3) mm world frame; occluded where flagged or NaN."""
        msg = frames.mocap_markers(self.metadata, t_ns, markers_mm, occluded)
        self._write(frames.TOPIC_MARKERS, msg.timestamp_ns, msg)

    def write_frame(
        self,
        t_ns: int,
        *,
        wavelengths_pm: ArrayLike | None = None,
        valid: ArrayLike | None = None,
        wavelengths_present: ArrayLike | None = None,
        fibers_mm: ArrayLike | None = None,
        tunnel_start_index: ArrayLike | None = None,
        fibers_present: ArrayLike | None = None,
        theta: ArrayLike | None = None,
        landmarks_mm: ArrayLike | None = None,
        world_from_hub: ArrayLike | None = None,
        markers_mm: ArrayLike | None = None,
        occluded: ArrayLike | None = None,
    ) -> None:
        """Whichever kinds are given, all at ``t_ns`` (each kind's arguments all or none)."""
        groups: dict[str, tuple[object, ...]] = {
            "wavelengths": (wavelengths_pm, valid),
            "true fibers": (fibers_mm, tunnel_start_index),
            "true pose": (theta, landmarks_mm, world_from_hub),
        }
        for kind, args in groups.items():
            if any(a is None for a in args) and not all(a is None for a in args):
                raise ValueError(f"write_frame: give all of the {kind} arrays or none")
        if wavelengths_pm is not None and valid is not None:
            self.write_wavelengths(t_ns, wavelengths_pm, valid, wavelengths_present)
        if fibers_mm is not None and tunnel_start_index is not None:
            self.write_true_fibers(t_ns, fibers_mm, tunnel_start_index, fibers_present)
        if theta is not None and landmarks_mm is not None and world_from_hub is not None:
            self.write_true_pose(t_ns, theta, landmarks_mm, world_from_hub)
        if markers_mm is not None:
            self.write_markers(t_ns, markers_mm, occluded)

    def _write(self, topic: str, t_ns: int, msg: Any) -> None:
        if self._file is None:
            raise ValueError(f"{self.path}: the writer is closed")
        last = self._last_t.get(topic)
        if last is not None and t_ns <= last:
            raise ValueError(
                f"{topic}: timestamp {t_ns} ns does not increase (previous {last} ns)"
            )
        channel = self._channels.get(topic)
        if channel is None:
            # Schema = the message's FileDescriptorSet (mcap-protobuf-support's helper).
            schema = register_schema(self._mcap, type(msg))
            channel = self._mcap.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=schema
            )
            self._channels[topic] = channel
        self._mcap.add_message(
            channel, log_time=t_ns, data=msg.SerializeToString(), publish_time=t_ns,
            sequence=self.n_messages[topic] % 2**32,  # per topic, from 0
        )
        self._last_t[topic] = t_ns
        self.n_messages[topic] += 1

    # ------------------------------------------------------------ life cycle

    def close(self) -> None:
        """Finish the MCAP (index, summary, footer), fsync, rename onto the final path."""
        if self._file is None:
            return
        try:
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            self._file = None
            os.replace(self._tmp_path, self.path)
        except BaseException:
            self.abort()
            raise
        _fsync_dir(self.path.parent)

    def abort(self) -> None:
        """Discard everything written: close and delete the temporary file."""
        if self._file is not None:
            self._file.close()
            self._file = None
        self._tmp_path.unlink(missing_ok=True)

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def default_file_mode() -> int:
    """0666 less the process umask: the mode ``open()`` would have given the file."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def _fsync_dir(folder: Path) -> None:
    """Make the rename durable (POSIX); a no-op where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
