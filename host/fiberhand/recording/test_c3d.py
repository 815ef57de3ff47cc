"""C3D export/import of mocap markers: round trip, occlusion per the spec, gaps on the grid."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from fiberhand.recording import C3dFormatError, read_c3d, write_c3d
from fiberhand.recording.c3d import grid_markers

NAMES = ("hub_a", "hub_b", "hub_c", "index_nail")


def _markers(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pos = rng.normal(0, 400, (n, len(NAMES), 3))
    occ = rng.random((n, len(NAMES))) < 0.25
    pos[occ] = np.nan
    return pos, occ


def _t_ns(k: np.ndarray, rate_hz: float) -> np.ndarray:
    return np.round(k * (1e9 / rate_hz)).astype(np.int64)


def _raw_points(path: Path, n_points: int) -> np.ndarray:
    """(T, M, 4) words of an Intel float-format C3D with no analogs, read by hand: an
    oracle for the residual word, independent of ezc3d's reader (C3D spec, header words
    1 (parameter block), 2 (points), 9 (data start block) and the float format)."""
    raw = path.read_bytes()
    assert raw[1] == 0x50, "C3D key byte"
    (n_pts,) = struct.unpack("<H", raw[2:4])
    first, last = struct.unpack("<HH", raw[6:10])
    (scale,) = struct.unpack("<f", raw[12:16])
    (data_start,) = struct.unpack("<H", raw[16:18])
    assert n_pts == n_points and scale < 0  # float storage
    n = last - first + 1
    start = (data_start - 1) * 512
    return np.frombuffer(raw[start : start + n * n_pts * 16], "<f4").reshape(n, n_pts, 4)


def _data_start(raw: bytes) -> int:
    return int(struct.unpack("<H", raw[16:18])[0])


def test_round_trip_with_occlusion(tmp_path: Path) -> None:
    pos, occ = _markers(30)
    path = tmp_path / "markers.c3d"
    written = write_c3d(path, 120.0, NAMES, pos)
    back = read_c3d(path)
    assert (back.rate_hz, back.first_frame) == (written.rate_hz, written.first_frame) == (120, 0)
    assert back.names == NAMES
    assert np.array_equal(back.occluded, occ)
    expect = pos.astype(np.float32).astype(np.float64)  # C3D float storage
    assert np.array_equal(back.markers_mm, expect, equal_nan=True)
    assert np.array_equal(written.markers_mm, expect, equal_nan=True)
    assert np.array_equal(back.t_ns, _t_ns(np.arange(30), 120.0))


def test_occluded_points_follow_the_spec(tmp_path: Path) -> None:
    """Invalid point: residual word -1 and coordinates 0 in the file itself."""
    pos, occ = _markers(12, seed=1)
    path = tmp_path / "spec.c3d"
    write_c3d(path, 60.0, NAMES, pos)
    words = _raw_points(path, len(NAMES))
    assert np.array_equal(words[..., 3][occ], np.full(occ.sum(), -1.0, np.float32))
    assert np.all(words[..., :3][occ] == 0.0)
    assert np.all(words[..., 3][~occ] >= 0.0)
    assert np.array_equal(words[..., :3][~occ], pos[~occ].astype(np.float32))


def test_gaps_are_filled_with_invalid_frames(tmp_path: Path) -> None:
    rate = 60.0
    k = np.array([3, 4, 5, 9, 10, 20])  # starts at grid frame 3; two gaps
    t = _t_ns(k, rate)
    t[1] += 1_000  # 1 us of jitter is on the grid
    pos, _ = _markers(len(k), seed=2)
    path = tmp_path / "gaps.c3d"
    written = write_c3d(path, t, NAMES, pos, rate_hz=rate)
    back = read_c3d(path)
    assert back.first_frame == written.first_frame == 3
    assert back.markers_mm.shape == (18, len(NAMES), 3)
    assert np.array_equal(back.t_ns, _t_ns(np.arange(3, 21), rate))
    rows = k - 3
    assert np.array_equal(back.markers_mm[rows], pos.astype(np.float32).astype(np.float64),
                          equal_nan=True)
    filled = np.setdiff1d(np.arange(18), rows)
    assert np.isnan(back.markers_mm[filled]).all()
    words = _raw_points(path, len(NAMES))
    assert np.all(words[filled, :, 3] == -1.0)
    # header first frame is 1-based
    assert struct.unpack("<H", path.read_bytes()[6:8])[0] == 4


def test_rate_inferred_and_off_grid_refused(tmp_path: Path) -> None:
    t = _t_ns(np.array([2, 3, 4, 5, 7, 10]), 60.0)  # median step = one period
    rate, first, grid = grid_markers(t, np.zeros((6, 1, 3)))
    assert (rate, first, grid.shape[0]) == (pytest.approx(60.0, rel=1e-6), 2, 9)
    t = t[:4]
    bad = t.copy()
    bad[2] += 2_000_000  # 0.2 periods off
    with pytest.raises(ValueError, match="uniform rate"):
        write_c3d(tmp_path / "bad.c3d", bad, ["m"], np.zeros((4, 1, 3)))
    with pytest.raises(ValueError, match="strictly increase"):
        write_c3d(tmp_path / "bad.c3d", t[::-1].copy(), ["m"], np.zeros((4, 1, 3)))
    with pytest.raises(TypeError, match="integer nanoseconds"):
        write_c3d(tmp_path / "bad.c3d", t * 1e-9, ["m"], np.zeros((4, 1, 3)))
    with pytest.raises(ValueError, match="unique"):
        write_c3d(tmp_path / "bad.c3d", 60.0, ["m", "m"], np.zeros((4, 2, 3)))
    assert list(tmp_path.iterdir()) == []


def test_read_errors_name_the_file(tmp_path: Path) -> None:
    pos, _ = _markers(5)
    good = tmp_path / "good.c3d"
    write_c3d(good, 60.0, NAMES, pos)
    junk = tmp_path / "junk.c3d"
    junk.write_bytes(b"\x00" * 40)
    with pytest.raises(C3dFormatError, match="junk.c3d"):
        read_c3d(junk)
    raw = good.read_bytes()
    cut = tmp_path / "cut.c3d"
    end = (_data_start(raw) - 1) * 512 + 5 * len(NAMES) * 16  # the rest is block padding
    for n in range(0, end, 7):  # ezc3d alone hangs or reads short on some of these
        cut.write_bytes(raw[:n])
        with pytest.raises(C3dFormatError, match="cut.c3d"):
            read_c3d(cut)
    with pytest.raises(FileNotFoundError):
        read_c3d(tmp_path / "absent.c3d")


def test_session_markers_export(tmp_path: Path) -> None:
    """The factory path: markers of an MCAP session -> C3D -> same markers (float32)."""
    from fiberhand.recording.test_recording import PERIOD_NS, Frames, _metadata

    meta = _metadata()
    f = Frames(meta, [k * PERIOD_NS for k in (0, 1, 2, 5)], seed=5)
    mcap = tmp_path / "s.mcap"
    f.write(mcap, meta)
    from fiberhand.recording import read_session

    s = read_session(mcap)
    out = tmp_path / "s.c3d"
    write_c3d(out, s.t_ns, s.marker_names, s.markers_mm, rate_hz=meta.mocap_rate_hz)
    back = read_c3d(out)
    assert back.names == s.marker_names
    # C3D keeps grid times: frame k at k / rate (our 16666667 ns steps drift 0.3 ns a frame)
    rows = np.round(s.t_ns * meta.mocap_rate_hz / 1e9).astype(np.int64) - back.first_frame
    assert np.array_equal(rows, [0, 1, 2, 5]) and back.markers_mm.shape[0] == 6
    assert np.abs(back.t_ns[rows] - s.t_ns).max() < 10
    assert np.array_equal(back.markers_mm[rows], s.markers_mm.astype(np.float32), equal_nan=True)
