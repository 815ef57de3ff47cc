"""Tunnel tables: construction, quantised layout, round trip, corruption."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.glove.description import (
    DIGITS,
    FiberSpec,
    Glove,
    HubPlacement,
    HubSpec,
    TunnelSpec,
    load_glove,
)
from fiberhand.registration import (
    HEADER_SIZE,
    TunnelTable,
    build_tunnel_table,
    build_tunnel_tables,
    discrete_curvature,
    table_size_bytes,
)
from fiberhand.registration._synthetic import SyntheticTunnel

LENGTHS = {"thumb": 30, "index": 55, "middle": 70, "ring": 90, "pinky": 110}


def _glove() -> Glove:
    tunnels = {
        d: TunnelSpec(d, SyntheticTunnel(n, i).points_hub(), (5, 251 - n - 5))
        for i, (d, n) in enumerate(LENGTHS.items())
    }
    fiber = FiberSpec(251, 1.0, np.zeros(3), 0.035, 26, 10.0, 10.0, np.full(26, 1.55e6),
                      0.78, 6.7e-6, 800.0)
    placement = HubPlacement(np.eye(3), np.zeros(3), 200.0, 90.0)
    hub = HubSpec(tunnels, tuple(f"m{i}" for i in range(7)), np.zeros((7, 3)), placement)
    return Glove("1.0.0", "synthetic", "right", fiber, hub, "ab" * 32, {})


def _alignment(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    r = Rotation.from_rotvec(rng.normal(scale=0.05, size=3)).as_matrix()
    return r, rng.uniform(-2.0, 2.0, 3)


@pytest.mark.parametrize("m", [1, 3])
def test_build_tables_layout(m: int) -> None:
    glove = _glove()
    tables = build_tunnel_tables(glove, m)
    assert list(tables) == list(DIGITS)
    for d, tab in tables.items():
        spec = glove.tunnel(d)
        assert tab.digit == d and tab.multiplier == m
        assert tab.n_points == (spec.n_points - 1) * m + 1
        assert tab.search_range == (spec.search_range[0] * m, spec.search_range[1] * m)
        assert np.array_equal(tab.points_mm[::m], spec.points_mm)
        np.testing.assert_array_equal(tab.curvature_per_mm, discrete_curvature(tab.points_mm))
        assert tab.alignment is None and tab.source_sha256 == glove.checksum


def test_alignment_is_applied_before_upsampling() -> None:
    glove = _glove()
    r, t = _alignment()
    plain = build_tunnel_tables(glove, 3)
    aligned = build_tunnel_tables(glove, 3, (r, t))
    only_index = build_tunnel_tables(glove, 3, {"index": (r, t)})
    for d in DIGITS:
        a = aligned[d]
        assert a.alignment is not None
        np.testing.assert_allclose(a.points_mm[::3], glove.tunnel(d).points_mm @ r.T + t,
                                   atol=1e-12)
        # the spline is affine-equivariant, curvature is rigid-invariant
        np.testing.assert_allclose(a.points_mm, plain[d].points_mm @ r.T + t, atol=1e-9)
        np.testing.assert_allclose(a.curvature_per_mm, plain[d].curvature_per_mm, atol=1e-9)
        assert (only_index[d].alignment is not None) == (d == "index")
    with pytest.raises(ValueError, match="proper rotation"):
        build_tunnel_tables(glove, 3, (np.diag([1.0, 1.0, -1.0]), np.zeros(3)))


@pytest.mark.parametrize("aligned", [False, True])
def test_round_trip_within_quantisation(aligned: bool) -> None:
    spec = _glove().tunnel("ring")
    tab = build_tunnel_table(spec, 3, _alignment(1) if aligned else None, "cd" * 32, "left")
    blob = tab.to_bytes()
    assert len(blob) == table_size_bytes(tab.n_points) == 92 + 16 * tab.n_points
    back = TunnelTable.from_bytes(blob)
    assert (back.digit, back.multiplier, back.search_range) == ("ring", 3, tab.search_range)
    assert back.source_sha256 == "cd" * 32 and back.handedness == "left"
    assert np.max(np.abs(back.points_mm - tab.points_mm)) <= 2.0**-17  # half an LSB, Q15.16
    assert np.max(np.abs(back.curvature_per_mm - tab.curvature_per_mm)) <= 2.0**-31
    if aligned:
        assert tab.alignment is not None and back.alignment is not None
        assert np.max(np.abs(back.alignment[0] - tab.alignment[0])) <= 2.0**-31
        assert np.max(np.abs(back.alignment[1] - tab.alignment[1])) <= 2.0**-17
    else:
        assert back.alignment is None
    assert back.to_bytes() == blob  # dequantised values re-quantise to the same bytes
    assert tab.quantized().to_bytes() == blob


def test_layout_offsets_match_the_readme() -> None:
    tab = build_tunnel_table(_glove().tunnel("thumb"), 3, _alignment(2), "ef" * 32)
    b = tab.to_bytes()
    n = tab.n_points
    assert HEADER_SIZE == 96
    assert b[0:4] == b"FHTT"
    assert struct.unpack_from("<HBBHHHH", b, 4) == (1, 0, 3, n, *tab.search_range, 0b01)
    assert b[16:48] == bytes.fromhex("ef" * 32)
    r = np.array(struct.unpack_from("<9i", b, 48)) / 2.0**30
    assert tab.alignment is not None
    np.testing.assert_allclose(r.reshape(3, 3), tab.alignment[0], atol=2.0**-31)
    t = np.array(struct.unpack_from("<3i", b, 84)) / 2.0**16
    np.testing.assert_allclose(t, tab.alignment[1], atol=2.0**-17)
    p = np.array(struct.unpack_from(f"<{3 * n}i", b, 96)).reshape(n, 3) / 2.0**16
    np.testing.assert_allclose(p, tab.points_mm, atol=2.0**-17)
    k = np.array(struct.unpack_from(f"<{n - 2}i", b, 96 + 12 * n)) / 2.0**30
    np.testing.assert_allclose(k, tab.curvature_per_mm, atol=2.0**-31)
    (crc,) = struct.unpack_from("<I", b, len(b) - 4)
    assert crc == zlib.crc32(b[:-4])


def test_every_corrupted_byte_is_rejected() -> None:
    blob = build_tunnel_table(_glove().tunnel("thumb"), 1).to_bytes()
    for i in range(len(blob)):
        for flip in (0x01, 0x80, 0xFF):
            bad = bytearray(blob)
            bad[i] ^= flip
            with pytest.raises(ValueError):
                TunnelTable.from_bytes(bytes(bad))


def test_every_truncation_and_extension_is_rejected() -> None:
    blob = build_tunnel_table(_glove().tunnel("thumb"), 1).to_bytes()
    for cut in range(len(blob)):
        with pytest.raises(ValueError):
            TunnelTable.from_bytes(blob[:cut])
    with pytest.raises(ValueError, match="needs"):
        TunnelTable.from_bytes(blob + b"\0")


def test_error_messages_name_the_problem() -> None:
    blob = build_tunnel_table(_glove().tunnel("thumb"), 1).to_bytes()
    with pytest.raises(ValueError, match="magic"):
        TunnelTable.from_bytes(b"XXXX" + blob[4:])
    with pytest.raises(ValueError, match="CRC"):
        TunnelTable.from_bytes(blob[:200] + bytes([blob[200] ^ 1]) + blob[201:])
    with pytest.raises(ValueError, match="version"):
        TunnelTable.from_bytes(blob[:4] + b"\x02\x00" + blob[6:])
    with pytest.raises(ValueError, match="truncated"):
        TunnelTable.from_bytes(blob[:50])


def test_values_outside_the_formats_are_refused() -> None:
    spec = _glove().tunnel("thumb")
    far = TunnelSpec("thumb", spec.points_mm + 40000.0, spec.search_range)
    with pytest.raises(ValueError, match="points_mm"):
        build_tunnel_table(far, 1).to_bytes()
    tight = TunnelSpec("thumb", spec.points_mm * 0.01, spec.search_range)  # radius < 0.5 mm
    with pytest.raises(ValueError, match="curvature"):
        build_tunnel_table(tight, 1).to_bytes()


def test_tables_of_the_real_glove_round_trip() -> None:
    for handedness in ("right", "left"):
        glove = load_glove(handedness=handedness)
        for d, tab in build_tunnel_tables(glove, 3).items():
            back = TunnelTable.from_bytes(tab.to_bytes())
            assert back.digit == d and back.handedness == handedness
            assert np.max(np.abs(back.points_mm - tab.points_mm)) <= 2.0**-17
            assert np.max(np.abs(back.curvature_per_mm - tab.curvature_per_mm)) <= 2.0**-31
            np.testing.assert_array_equal(tab.points_mm[::3], glove.tunnel(d).points_mm)


def test_firmware_golden_tables_are_current(tmp_path) -> None:
    """firmware/tests/golden/tables is `fiberhand tables --out ...` of the built-in glove;
    a change to the glove or the layout must regenerate it (the firmware tests parse it)."""
    from pathlib import Path

    from fiberhand.cli import write_tables

    golden = Path(__file__).resolve().parents[3] / "firmware" / "tests" / "golden" / "tables"
    write_tables(load_glove(), tmp_path, 3)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(p.name for p in golden.iterdir())
    for name in names:
        assert (tmp_path / name).read_bytes() == (golden / name).read_bytes(), (
            f"{name} differs: regenerate with `build/venv/bin/fiberhand tables --out "
            f"firmware/tests/golden/tables`")
