"""The calibration record on the host: contents, and refusals in words."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fiberhand.device import Provenance, calibration_record, glove_id_bytes, with_user_part
from fiberhand.firmware.encode import rounded_shape, shape_bytes
from fiberhand.glove import DIGITS, HubPlacement, load_glove
from fiberhand.handmodel import scale_hand
from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb
from fiberhand.registration import build_tunnel_tables

GLOVE = load_glove()
TABLES = build_tunnel_tables(GLOVE, 3)
SHAPE = scale_hand(190.0, 85.0)


def test_record_holds_the_tables_hand_and_placement() -> None:
    blob = calibration_record("FH-L1-0001", TABLES, SHAPE, GLOVE.hub.placement, 190.0, 85.0,
                              provenance=Provenance(source="capture.c3d", rotation_deg=1.5,
                                                    translation_mm=0.8, station_id="S1"))
    rec = pb.CalibrationRecord.FromString(blob)
    assert rec.glove_id == b"FH-L1-0001" + bytes(6)
    assert [t.digit for t in rec.tables] == list(range(5))
    assert all(t.fhtt == TABLES[d].to_bytes() for t, d in zip(rec.tables, DIGITS, strict=True))
    assert list(rec.hand_shape) == np.frombuffer(shape_bytes(rounded_shape(SHAPE)), "<i4").tolist()
    r = np.array(rec.placement[:9]).reshape(3, 3) / 2**30
    assert np.allclose(r, GLOVE.hub.placement.rotation, atol=1e-9)
    assert rec.hand_length_q16 == 190 * 65536
    assert rec.alignment.rotation_udeg == 1_500_000 and rec.alignment.translation_um == 800
    assert len(blob) < 24 * 1024  # fits the store's slot


def test_bad_inputs_are_refused_in_words() -> None:
    with pytest.raises(ValueError, match="missing"):
        calibration_record("g", {d: TABLES[d] for d in DIGITS[:4]}, SHAPE, GLOVE.hub.placement,
                           190.0, 85.0)
    with pytest.raises(ValueError, match="1..16 bytes"):
        glove_id_bytes("x" * 17)
    with pytest.raises(ValueError, match="handedness"):
        calibration_record("g", TABLES, SHAPE, GLOVE.hub.placement, 190.0, 85.0, handedness="up")


def test_a_new_wearer_keeps_the_factory_part_byte_for_byte() -> None:
    prov = Provenance(source="capture.c3d", rotation_deg=1.2, translation_mm=0.4,
                      unix_time_s=1_700_000_000, station_id="S1")
    factory = calibration_record("FH-L1-0001", TABLES, SHAPE, GLOVE.hub.placement, 190.0, 85.0,
                                 handedness="left", provenance=prov)
    nominal = GLOVE.hub.placement
    seat = HubPlacement(nominal.rotation[[1, 0, 2]] * [[1], [1], [-1]],
                        nominal.translation_mm + [1.5, -2.0, 0.25],
                        nominal.reference_hand_length_mm, nominal.reference_hand_breadth_mm)
    other = scale_hand(201.0, 88.0)
    # The oracle: the record built from scratch for the new wearer.
    assert with_user_part(factory, other, seat, 201.0, 88.0) == calibration_record(
        "FH-L1-0001", TABLES, other, seat, 201.0, 88.0, handedness="left", provenance=prov)
    with pytest.raises(ValueError, match="not a calibration record"):
        with_user_part(b"\xff\xff", other, seat, 201.0, 88.0)
    with pytest.raises(ValueError, match="schema 7"):
        with_user_part(pb.CalibrationRecord(schema=7).SerializeToString(), other, seat,
                       201.0, 88.0)


# ---------------------------------------------------------------- integrity (issue 20)

def _station_record() -> bytes:
    """A record as the station makes it (`calibration_record`, with provenance)."""
    return calibration_record("FH-L1-0007", TABLES, SHAPE, GLOVE.hub.placement, 190.0, 85.0,
                              provenance=Provenance(source="capture.c3d", rotation_deg=1.5,
                                                    translation_mm=0.8,
                                                    unix_time_s=1_700_000_000,
                                                    station_id="S1"))


def bone_flip(record: bytes) -> tuple[int, int]:
    """The issue's reproduction: (byte, bit) of a single-bit flip in the hand shape that
    makes a bone 64 mm longer (34.68 -> 98.68 mm there) and still parses."""
    rec = pb.CalibrationRecord.FromString(record)
    for value in rec.hand_shape[15:30]:
        zz = value << 1  # zigzag of a positive sint32
        if zz >= 1 << 21 and not zz >> 23 & 1:
            varint = bytes([zz & 0x7F | 0x80, zz >> 7 & 0x7F | 0x80, zz >> 14 & 0x7F | 0x80,
                            zz >> 21])
            at = record.find(varint)
            if at >= 0:
                return at + 3, 2
    raise AssertionError("no bone to flip")


def test_records_end_with_their_own_digest() -> None:
    import hashlib

    from fiberhand.device.calibration import (
        MISMATCH,
        NO_DIGEST,
        VERIFIED,
        check_record,
        record_integrity,
        seal,
        unsealed,
    )

    record = _station_record()
    body = unsealed(record)
    assert record == body + b"\x7a\x20" + hashlib.sha256(body).digest()
    assert seal(body) == seal(record) == record
    assert record_integrity(record) == VERIFIED and record_integrity(body) == NO_DIGEST
    rec = check_record(record)
    assert bytes(rec.record_sha256) == hashlib.sha256(body).digest()
    # The protobuf serializer puts field 15 last too: the same bytes.
    assert rec.SerializeToString() == record
    bad = bytearray(record)
    bad[-1] ^= 1
    assert record_integrity(bytes(bad)) == MISMATCH
    # An old record (before digests) passes only when the caller says so.
    assert check_record(body, require_digest=False).schema == 1


def test_every_bit_flip_and_every_truncation_is_refused_by_the_host() -> None:
    from fiberhand.device.calibration import RecordError, check_record, unsealed

    record = _station_record()
    check_record(record)
    # Without the digest the flip goes through every field check.
    at, bit = bone_flip(record)
    old = bytearray(unsealed(record))
    old[at] ^= 1 << bit
    rec = check_record(bytes(old), require_digest=False)
    assert rec.hand_shape[15:30] != pb.CalibrationRecord.FromString(record).hand_shape[15:30]
    buf = bytearray(record)
    refused = 0
    for i in range(len(buf)):
        for b in range(8):
            buf[i] ^= 1 << b
            with pytest.raises(RecordError, match="digest"):
                check_record(bytes(buf))
            buf[i] ^= 1 << b
            refused += 1
    for n in range(len(record)):
        with pytest.raises(RecordError, match="no digest|does not match"):
            check_record(record[:n])
        refused += 1
    assert refused == 9 * len(record)


def test_calib_inspect_validate_and_seal(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    import hashlib

    from fiberhand.cli import main
    from fiberhand.device.calibration import factory_sha256, unsealed

    record = _station_record()
    good = tmp_path / "calib.pb"
    good.write_bytes(record)
    assert main(["calib", "validate", str(good)]) == 0
    assert capsys.readouterr().out.startswith(f"{good}: ok: glove FH-L1-0007")
    assert main(["calib", "validate", str(good), "--glove-id", "FH-L1-0008"]) == 2
    assert "not FH-L1-0008's" in capsys.readouterr().err
    assert main(["calib", "inspect", str(good)]) == 0
    out = capsys.readouterr().out
    assert f"sha256 {hashlib.sha256(record).hexdigest()}" in out
    assert "record digest: verified" in out
    assert f"factory part sha256 {factory_sha256(pb.CalibrationRecord.FromString(record)).hex()}"\
        in out
    assert "source capture.c3d, station S1, made 2023-11-14T22:13:20+00:00" in out
    assert "1.500000 deg, 0.800 mm" in out
    assert out.count("FHTT v1") == 5 and "hand: length 190.000 mm, breadth 85.000 mm" in out
    # Corrupted, cut and old files: one line naming the file and the reason, exit 2.
    at, bit = bone_flip(record)
    flipped = bytearray(record)
    flipped[at] ^= 1 << bit
    cases = {"flipped.pb": (bytes(flipped), "its digest does not match its bytes"),
             "cut.pb": (record[:5000], "the record has no digest"),
             "old.pb": (unsealed(record), "the record has no digest"),
             "noise.pb": (bytes(range(256)) * 4, "")}
    for name, (blob, why) in cases.items():
        path = tmp_path / name
        path.write_bytes(blob)
        assert main(["calib", "validate", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"fiberhand: error: {path}: {why}") and err.count("\n") == 1
    assert main(["calib", "inspect", str(tmp_path / "flipped.pb")]) == 0
    assert "record digest: MISMATCH" in capsys.readouterr().out
    assert main(["calib", "inspect", str(tmp_path / "noise.pb")]) == 2
    assert main(["calib", "validate", str(tmp_path)]) == 2  # a folder
    assert main(["calib", "validate", str(tmp_path / "absent.pb")]) == 2
    capsys.readouterr()
    # seal: an old record gets its digest back, byte for byte the station's; never over
    # a file without --force, never a corrupted one.
    resealed = tmp_path / "resealed.pb"
    assert main(["calib", "seal", str(tmp_path / "old.pb"), "--out", str(resealed)]) == 0
    assert resealed.read_bytes() == record
    assert main(["calib", "seal", str(tmp_path / "old.pb"), "--out", str(resealed)]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert main(["calib", "seal", str(tmp_path / "flipped.pb"), "--out",
                 str(tmp_path / "x.pb")]) == 2
    assert "does not match" in capsys.readouterr().err
    assert not (tmp_path / "x.pb").exists()
