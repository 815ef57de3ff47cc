"""MCAP recordings: round trip, independent reader, damage, gaps, absent fibers, atomic writes."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Footer
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from fiberhand.glove import load_glove
from fiberhand.recording import (
    TOPICS,
    ErrorSource,
    RecordingFormatError,
    Session,
    SessionMetadata,
    SessionWriter,
    read_session,
)
from fiberhand.recording import frames as fr
from fiberhand.recording.codegen import descriptor_set
from fiberhand.recording.test_codegen import _without_json_names
from fiberhand.recording.writer import default_file_mode

PERIOD_NS = 16_666_667  # 60 Hz


def _metadata(**overrides: object) -> SessionMetadata:
    glove = load_glove()
    kwargs: dict[str, object] = dict(
        subject_id="ansur-0042",
        hand_length_mm=204.0,
        hand_breadth_mm=92.0,
        session_index=3,
        phase="range_of_motion",
        seed=2**63 + 5,
        rate_hz=60.0,
        mocap_rate_hz=60.0,
        error_sources=(
            ErrorSource("wavelength_noise", True, {"sigma_pm": 0.5}),
            ErrorSource("temperature_drift", False, {"rate_k_per_s": 0.01, "offset_k": -0.2}),
        ),
    )
    kwargs.update(overrides)
    return SessionMetadata.for_glove(glove, **kwargs)  # type: ignore[arg-type]


class Frames:
    """Random frames with the awkward values a recording must keep: NaN, inf, -0.0, tiny."""

    def __init__(self, meta: SessionMetadata, t_ns: list[int], seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        n, g, c = len(t_ns), meta.n_gratings, meta.n_cores
        s, m = meta.n_shape_points, meta.n_markers
        self.t_ns = np.array(t_ns, dtype=np.int64)
        self.wl = 1.55e6 + rng.normal(0, 300, (n, 5, g, c))
        self.valid = rng.random((n, 5, g, c)) > 0.05
        self.wl[0, 0, 0, 0] = np.nan
        self.wl[0, 0, 0, 1] = -0.0
        self.wl[0, 0, 0, 2] = 5e-324
        self.fib = rng.normal(0, 50, (n, 5, s, 3))
        self.start = rng.uniform(0, 200, (n, 5))
        self.theta = rng.normal(0, 1, (n, 28))
        self.lm = rng.normal(0, 100, (n, 21, 3))
        self.w = np.tile(np.eye(4), (n, 1, 1))
        self.w[:, :3, :3] = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
        self.w[:, :3, 3] = rng.normal(0, 500, (n, 3))
        self.markers = rng.normal(0, 300, (n, m, 3))
        self.occluded = rng.random((n, m)) < 0.2
        self.markers[self.occluded] = np.nan
        self.wl_present = np.ones((n, 5), dtype=bool)
        self.fib_present = np.ones((n, 5), dtype=bool)

    def write(self, path: Path, meta: SessionMetadata) -> None:
        with SessionWriter(path, meta) as w:
            for i, t in enumerate(self.t_ns):
                w.write_frame(
                    int(t),
                    wavelengths_pm=self.wl[i], valid=self.valid[i],
                    wavelengths_present=self.wl_present[i],
                    fibers_mm=self.fib[i], tunnel_start_index=self.start[i],
                    fibers_present=self.fib_present[i],
                    theta=self.theta[i], landmarks_mm=self.lm[i], world_from_hub=self.w[i],
                    markers_mm=self.markers[i],
                )


def _bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal bit for bit (NaN payloads, -0.0), not just numerically."""
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _check_equal(s: Session, f: Frames) -> None:
    present4 = f.wl_present[:, :, None, None]
    assert np.array_equal(s.t_ns, f.t_ns)
    assert _bits_equal(s.wavelengths_pm, np.where(present4, f.wl, np.nan))
    assert np.array_equal(s.valid, f.valid & present4)
    assert np.array_equal(s.wavelengths_present, f.wl_present)
    assert _bits_equal(s.fibers_mm, np.where(f.fib_present[:, :, None, None], f.fib, np.nan))
    assert _bits_equal(s.tunnel_start_index, np.where(f.fib_present, f.start, np.nan))
    assert np.array_equal(s.fibers_present, f.fib_present)
    assert _bits_equal(s.theta, f.theta)
    assert _bits_equal(s.landmarks_mm, f.lm)
    assert _bits_equal(s.world_from_hub, f.w)
    assert _bits_equal(s.markers_mm, f.markers)
    for mask in (s.has_wavelengths, s.has_fibers, s.has_pose, s.has_markers):
        assert mask.all()


def test_round_trip_is_bit_exact(tmp_path: Path) -> None:
    meta = _metadata()
    f = Frames(meta, [i * PERIOD_NS for i in range(4)])
    path = tmp_path / "session.mcap"
    f.write(path, meta)
    s = read_session(path)
    assert path.stat().st_mode & 0o777 == default_file_mode()
    assert s.metadata == meta
    assert s.marker_names == load_glove().hub.marker_names
    assert s.wavelengths_pm.shape == (4, 5, 26, 3)
    assert s.fibers_mm.shape == (4, 5, 251, 3)
    assert s.markers_mm.shape == (4, 7, 3)
    assert s.metadata.error_sources[1].parameters == {"rate_k_per_s": 0.01, "offset_k": -0.2}
    _check_equal(s, f)


def test_gaps_and_absent_fibers(tmp_path: Path) -> None:
    meta = _metadata()
    t = [0, PERIOD_NS, 5 * PERIOD_NS, 5 * PERIOD_NS + 3, 10**12]  # gaps, a non-uniform step
    f = Frames(meta, t, seed=1)
    f.wl_present[1, 2] = False  # the middle fiber lost in frame 1
    f.wl_present[3] = False  # a frame with no fiber at all
    f.fib_present[2, [0, 4]] = False
    path = tmp_path / "gaps.mcap"
    f.write(path, meta)
    s = read_session(path)
    _check_equal(s, f)
    assert not s.valid[1, 2].any() and np.isnan(s.wavelengths_pm[1, 2]).all()
    assert s.has_wavelengths[3] and not s.wavelengths_present[3].any()
    assert s.t_s[-1] == 1000.0


def test_kinds_on_their_own_times(tmp_path: Path) -> None:
    """Mocap at 120 Hz, glove at 60 Hz: one union time axis with presence masks."""
    meta = _metadata(mocap_rate_hz=120.0)
    f = Frames(meta, [0, 2 * PERIOD_NS], seed=2)
    path = tmp_path / "rates.mcap"
    with SessionWriter(path, meta) as w:
        w.write_wavelengths(0, f.wl[0], f.valid[0])
        w.write_wavelengths(2 * PERIOD_NS, f.wl[1], f.valid[1])
        for k in range(4):
            w.write_markers(k * PERIOD_NS, f.markers[k % 2])
    s = read_session(path)
    assert np.array_equal(s.t_ns, np.arange(4) * PERIOD_NS)
    assert np.array_equal(s.has_wavelengths, [True, False, True, False])
    assert s.has_markers.all() and not s.has_pose.any() and not s.has_fibers.any()
    assert np.isnan(s.wavelengths_pm[1]).all() and not s.valid[1].any()
    assert np.isnan(s.theta).all()


def test_independent_reader(tmp_path: Path) -> None:
    """Plain mcap reader + the schemas stored in the file (not our generated classes)."""
    meta = _metadata()
    f = Frames(meta, [0, PERIOD_NS], seed=3)
    path = tmp_path / "independent.mcap"
    f.write(path, meta)

    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(TOPICS)
        for topic, channel in topics.items():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "protobuf"
            assert schema.encoding == "protobuf"
            assert schema.name == TOPICS[topic].DESCRIPTOR.full_name
        assert summary.statistics is not None
        assert summary.statistics.message_count == 1 + 4 * 2
        decoded = list(reader.iter_decoded_messages())

    by_topic: dict[str, list[Any]] = {}
    for item in decoded:
        by_topic.setdefault(item.channel.topic, []).append(item)
    (meta_msg,) = by_topic[fr.TOPIC_METADATA]
    m = meta_msg.decoded_message
    assert type(m).__module__ != "fiberhand.recording._pb.fiberhand.v1.recording_pb2"
    assert (m.subject_id, m.phase, m.seed, m.n_gratings) == ("ansur-0042", "range_of_motion",
                                                             2**63 + 5, 26)
    assert list(m.marker_names) == list(meta.marker_names)
    assert m.error_sources[0].parameters[0].name == "sigma_pm"
    for i, item in enumerate(by_topic[fr.TOPIC_WAVELENGTHS]):
        msg = item.decoded_message
        assert item.message.log_time == msg.timestamp_ns == f.t_ns[i]
        assert [p.digit for p in msg.fibers] == [1, 2, 3, 4, 5]
        flat = np.array(msg.fibers[2].wavelength_pm)
        assert _bits_equal(flat, f.wl[i, 2].ravel())  # grating-major, then core
        assert list(msg.fibers[2].valid) == f.valid[i, 2].ravel().tolist()
    pose = by_topic[fr.TOPIC_POSE][1].decoded_message
    assert np.array_equal(np.array(pose.world_from_hub.rotation).reshape(3, 3), f.w[1, :3, :3])
    mocap = by_topic[fr.TOPIC_MARKERS][0].decoded_message
    assert list(mocap.occluded) == f.occluded[0].tolist()


def test_stored_schema_is_protoc_output(tmp_path: Path) -> None:
    """The FileDescriptorSet in the file is what protoc compiles from proto/ today."""
    from google.protobuf.descriptor_pb2 import FileDescriptorSet

    meta = _metadata()
    path = tmp_path / "schema.mcap"
    with SessionWriter(path, meta):
        pass
    descriptor_set(tmp_path / "fds.binpb")
    expected = {f.name: f for f in FileDescriptorSet.FromString(
        (tmp_path / "fds.binpb").read_bytes()).file}
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    (schema,) = summary.schemas.values()
    stored = {f.name: f for f in FileDescriptorSet.FromString(schema.data).file}
    # A recording stores only its own schema, whatever else proto/ holds (device.proto).
    assert stored.keys() == {"fiberhand/v1/recording.proto"} and stored.keys() <= expected.keys()
    for name, fd in stored.items():
        assert _without_json_names(fd) == _without_json_names(expected[name])


def _small_file(path: Path) -> bytes:
    meta = _metadata(marker_names=("a", "b"))
    with SessionWriter(path, meta, chunk_size=256) as w:
        for k in range(3):
            w.write_markers(k * PERIOD_NS, np.full((2, 3), float(k)))
    return path.read_bytes()


def test_truncated_at_every_byte_fails_naming_the_file(tmp_path: Path) -> None:
    raw = _small_file(tmp_path / "whole.mcap")
    cut = tmp_path / "cut.mcap"
    for n in range(len(raw)):
        cut.write_bytes(raw[:n])
        with pytest.raises(RecordingFormatError, match=str(cut)):
            read_session(cut)


def _summary_start(raw: bytes) -> int:
    footer = [r for r in StreamReader(io.BytesIO(raw)).records if isinstance(r, Footer)]
    return footer[0].summary_start


def test_flipped_bytes_fail_or_change_nothing(tmp_path: Path) -> None:
    """A flip anywhere before DataEnd fails (data-section and chunk CRCs); a flip in
    DataEnd or the summary (which the reader does not use) changes nothing."""
    whole = tmp_path / "whole.mcap"
    raw = _small_file(whole)
    good = read_session(whole)
    data_end = _summary_start(raw) - 13  # DataEnd: opcode, length, crc32
    bad = tmp_path / "bad.mcap"
    for i in [*range(data_end), *range(data_end, len(raw), 3)]:
        b = bytearray(raw)
        b[i] ^= 0x5A
        bad.write_bytes(bytes(b))
        try:
            s = read_session(bad)
        except RecordingFormatError as e:
            assert str(bad) in str(e)
            continue
        assert i >= data_end, f"flip at byte {i} of the data section went unnoticed"
        assert np.array_equal(s.t_ns, good.t_ns)
        assert np.array_equal(s.markers_mm, good.markers_mm, equal_nan=True)
        assert s.metadata == good.metadata


def test_not_mcap_and_missing(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingFormatError, match="junk.mcap"):
        read_session(junk)
    with pytest.raises(FileNotFoundError):
        read_session(tmp_path / "absent.mcap")


def test_exception_inside_writer_leaves_no_file(tmp_path: Path) -> None:
    meta = _metadata()
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError, match="simulated crash"):
        with SessionWriter(path, meta) as w:
            w.write_markers(0, np.zeros((meta.n_markers, 3)))
            assert not path.exists()  # nothing under the final name while writing
            raise RuntimeError("simulated crash")
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []  # the temporary file is gone too


def test_failed_write_keeps_previous_file(tmp_path: Path) -> None:
    meta = _metadata()
    path = tmp_path / "s.mcap"
    f = Frames(meta, [0], seed=4)
    f.write(path, meta)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="does not increase"):
        with SessionWriter(path, meta) as w:
            w.write_markers(PERIOD_NS, f.markers[0])
            w.write_markers(PERIOD_NS, f.markers[0])
    assert path.read_bytes() == before


def test_writer_checks_shapes_and_types(tmp_path: Path) -> None:
    meta = _metadata()
    with SessionWriter(tmp_path / "x.mcap", meta) as w:
        with pytest.raises(ValueError, match="wavelengths_pm has shape"):
            w.write_wavelengths(0, np.zeros((5, 26, 2)), np.ones((5, 26, 2), bool))
        with pytest.raises(TypeError, match="integer nanoseconds"):
            w.write_true_pose(0.5, np.zeros(28), np.zeros((21, 3)), np.eye(4))  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="last row"):
            w.write_true_pose(0, np.zeros(28), np.zeros((21, 3)), np.ones((4, 4)))
        with pytest.raises(ValueError, match="all of the true pose"):
            w.write_frame(0, theta=np.zeros(28))
    with pytest.raises(ValueError, match="handedness"):
        _metadata().__class__(**{**_metadata().__dict__, "handedness": "both"})


def test_newer_format_is_refused(tmp_path: Path) -> None:
    meta = _metadata(marker_names=())
    path = tmp_path / "new.mcap"
    newer = SessionMetadata(**{**meta.__dict__, "format_version": 99})
    with SessionWriter(path, newer):
        pass
    with pytest.raises(RecordingFormatError, match="format 99 is newer"):
        read_session(path)
