"""The calibration record the device stores (proto CalibrationRecord): built on the host.

`calibration_record` packs what the pipeline needs that is particular to a
glove and its wearer — the five tunnel tables (the FHTT layout), the hub
placement and the scaled hand in the firmware's fixed-point formats
(`fiberhand.firmware.encode`), the hand size and the factory alignment's
provenance — into the bytes the device's calibration store holds and
firmware/device/calibration.cpp parses in place.

Integrity (issue 20): every record ends with its own digest, proto field 15
``record_sha256``: the 34 bytes ``0x7A 0x20`` + SHA-256 of every byte before
them (`seal`). `check_record` is what the host runs before it sends a record
anywhere, in the device's order: the digest first (a record without one, or
whose digest does not match, is refused: `RecordError`), then the fields the
device checks. A record from before the digest (`record_integrity` says
"no digest") is refused for writing; `fiberhand calib seal` gives it one.
The digest catches corruption (a flipped bit, a cut file), not an attacker:
anyone can compute it; the station's signature is the part for that.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fiberhand.firmware.encode import POS_BITS, placement_bytes, quantize, shape_bytes
from fiberhand.glove import DIGITS, HubPlacement
from fiberhand.handmodel import HandShape
from fiberhand.registration import TunnelTable

#: The record layout version the firmware reads (firmware/store/store.hpp kStoreSchema).
SCHEMA = 1
GLOVE_ID_BYTES = 16
#: The record's own digest as it ends the record: field 15's tag (length-delimited)
#: and length, then the SHA-256 of every byte before (device.proto record_sha256).
DIGEST_FIELD = 15
TRAILER_HEAD = bytes([DIGEST_FIELD << 3 | 2, 32])
TRAILER_BYTES = len(TRAILER_HEAD) + 32
#: What the record's digest says (the device's DeviceInfo.calibration_integrity words).
VERIFIED = "verified"
NO_DIGEST = "no digest"
MISMATCH = "mismatch"
#: Field counts the device takes (firmware/device/calibration.cpp).
PLACEMENT_VALUES = 12
HAND_SHAPE_VALUES = 73
#: HandShapeQ field order (firmware/handmodel/forward.hpp): where the 15 bone lengths are.
BONES = slice(15, 30)


class RecordError(ValueError):
    """A calibration record the host refuses to send; the message says why, in words."""


@dataclass(frozen=True)
class Provenance:
    """Where the factory alignment came from."""

    source: str = ""
    rotation_deg: float = 0.0
    translation_mm: float = 0.0
    unix_time_s: int = 0
    station_id: str = ""


def glove_id_bytes(glove_id: str) -> bytes:
    """A glove id as the device holds it: UTF-8, zero-padded to 16 bytes."""
    raw = glove_id.encode("utf-8")
    if not raw or len(raw) > GLOVE_ID_BYTES:
        raise ValueError(f"glove id {glove_id!r} must be 1..{GLOVE_ID_BYTES} bytes")
    return raw.ljust(GLOVE_ID_BYTES, b"\x00")


def calibration_record(glove_id: str, tables: Mapping[str, TunnelTable], shape: HandShape,
                       placement: HubPlacement, hand_length_mm: float, hand_breadth_mm: float,
                       handedness: str = "right", provenance: Provenance | None = None) -> bytes:
    """The serialized CalibrationRecord. Raises ValueError on a missing digit or bad values."""
    from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb

    missing = [d for d in DIGITS if d not in tables]
    if missing:
        raise ValueError(f"calibration needs a tunnel table for every digit; missing {missing}")
    if handedness not in ("right", "left"):
        raise ValueError(f"handedness must be 'right' or 'left', got {handedness!r}")
    p = provenance or Provenance()
    rec = pb.CalibrationRecord(
        schema=SCHEMA, glove_id=glove_id_bytes(glove_id),
        handedness=pb.HANDEDNESS_RIGHT if handedness == "right" else pb.HANDEDNESS_LEFT,
        tables=[pb.TunnelTable(digit=i, fhtt=tables[d].to_bytes()) for i, d in enumerate(DIGITS)],
        alignment=pb.AlignmentProvenance(
            source=p.source, rotation_udeg=int(round(p.rotation_deg * 1e6)),
            translation_um=int(round(p.translation_mm * 1e3)), unix_time_s=p.unix_time_s,
            station_id=p.station_id))
    _set_user_part(rec, shape, placement, hand_length_mm, hand_breadth_mm)
    return seal(bytes(rec.SerializeToString()))


def seal(body: bytes) -> bytes:
    """``body`` (a record's other fields, serialized) with its digest appended: the record
    as the device takes it. A record that already ends with a digest is sealed anew."""
    body = unsealed(body)
    return body + TRAILER_HEAD + hashlib.sha256(body).digest()


def record_integrity(record: bytes) -> str:
    """What the record's last 34 bytes say (the device's ``record_trailer``): `VERIFIED`
    when they are the digest of every byte before, `MISMATCH` when they look like a
    digest that does not match, `NO_DIGEST` when the record does not end so."""
    if len(record) < TRAILER_BYTES or record[-TRAILER_BYTES:-32] != TRAILER_HEAD:
        return NO_DIGEST
    ok = hashlib.sha256(record[:-TRAILER_BYTES]).digest() == record[-32:]
    return VERIFIED if ok else MISMATCH


def unsealed(record: bytes) -> bytes:
    """The record without its digest (as it was before issue 20), or as is without one."""
    return record[:-TRAILER_BYTES] if record_integrity(record) == VERIFIED else record


def factory_sha256(rec: Any) -> bytes:
    """SHA-256 of a record's factory part as the device computes it (DeviceInfo
    factory_sha256, firmware/device/calibration.cpp): per table in digit order u32 size +
    its FHTT bytes, u32 handedness, u32 size + the alignment provenance's bytes."""
    h = hashlib.sha256()
    for t in sorted(rec.tables, key=lambda t: t.digit):
        h.update(struct.pack("<I", len(t.fhtt)) + bytes(t.fhtt))
    alignment = rec.alignment.SerializeToString() if rec.HasField("alignment") else b""
    h.update(struct.pack("<I", rec.handedness & 0xFFFFFFFF))
    h.update(struct.pack("<I", len(alignment)) + alignment)
    return h.digest()


def check_record(record: bytes, *, require_digest: bool = True) -> Any:
    """The host's check of a record before it sends it (the device checks the same
    again): its digest, then every field the device checks — schema, glove id, one
    valid tunnel table per digit, a rotation in the placement, 73 shape values with
    positive bones. Returns the CalibrationRecord; RecordError with the reason.
    ``require_digest=False``: a record from before the digest passes the digest check."""
    integrity = record_integrity(record)
    if integrity == MISMATCH:
        raise RecordError("its digest does not match its bytes: the record is corrupted "
                          f"(the bytes before the digest hash to "
                          f"{hashlib.sha256(record[:-TRAILER_BYTES]).hexdigest()}, "
                          f"the record says {record[-32:].hex()})")
    if integrity == NO_DIGEST and require_digest:
        raise RecordError("the record has no digest (cut short, or written before records "
                          "carried one); the device refuses it. `fiberhand calib seal` gives "
                          "a trusted old record one")
    try:
        rec = parse_calibration_record(record)
    except ValueError as exc:
        raise RecordError(str(exc)) from None
    if integrity == VERIFIED and bytes(rec.record_sha256) != record[-32:]:
        raise RecordError("its digest field is not the record's last")
    if integrity == NO_DIGEST and rec.record_sha256:
        raise RecordError("its digest field is not the record's last")
    if rec.schema > SCHEMA:
        raise RecordError(f"schema {rec.schema} is newer than this host's {SCHEMA}")
    if rec.handedness not in (0, 1, 2):
        raise RecordError(f"handedness {rec.handedness} is not one the device knows")
    if len(rec.glove_id) != GLOVE_ID_BYTES:
        raise RecordError(f"glove id is {len(rec.glove_id)} bytes, the device needs "
                          f"{GLOVE_ID_BYTES}")
    digits = sorted(t.digit for t in rec.tables)
    if digits != list(range(len(DIGITS))):
        raise RecordError(f"needs one tunnel table per digit 0..4, has digits {digits}")
    for t in rec.tables:
        try:
            table = TunnelTable.from_bytes(bytes(t.fhtt))
        except ValueError as exc:
            raise RecordError(f"tunnel table {t.digit} ({DIGITS[t.digit]}): {exc}") from None
        if table.digit != DIGITS[t.digit]:
            raise RecordError(f"tunnel table {t.digit} holds the {table.digit}'s table")
    if len(rec.placement) != PLACEMENT_VALUES:
        raise RecordError(f"hub placement has {len(rec.placement)} values, needs "
                          f"{PLACEMENT_VALUES}")
    r = np.array(rec.placement[:9], dtype=np.int64).reshape(3, 3)
    if np.any(np.abs(r @ r.T - (1 << 60) * np.eye(3, dtype=np.int64)) > 1 << 44):
        raise RecordError("hub placement's R is not a rotation (R R^T = I within 2^-16)")
    if len(rec.hand_shape) != HAND_SHAPE_VALUES:
        raise RecordError(f"hand shape has {len(rec.hand_shape)} values, needs "
                          f"{HAND_SHAPE_VALUES}")
    bones = np.array(rec.hand_shape[BONES])
    if np.any(bones <= 0):
        raise RecordError("hand shape has a bone length that is not positive")
    return rec


def _set_user_part(rec: Any, shape: HandShape, placement: HubPlacement, hand_length_mm: float,
                   hand_breadth_mm: float) -> None:
    """The wearer's fields of a CalibrationRecord message, in the firmware's formats."""
    rec.placement[:] = np.frombuffer(placement_bytes(placement), "<i4").tolist()
    rec.hand_shape[:] = np.frombuffer(shape_bytes(shape), "<i4").tolist()
    rec.hand_length_q16 = int(quantize(hand_length_mm, POS_BITS))
    rec.hand_breadth_q16 = int(quantize(hand_breadth_mm, POS_BITS))


def parse_calibration_record(record: bytes) -> Any:
    """The CalibrationRecord message of ``record``; ValueError when the bytes are not one."""
    from google.protobuf.message import DecodeError

    from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb

    try:
        return pb.CalibrationRecord.FromString(record)
    except DecodeError as exc:
        raise ValueError(f"not a calibration record ({exc})") from None


def with_user_part(record: bytes, shape: HandShape, placement: HubPlacement,
                   hand_length_mm: float, hand_breadth_mm: float) -> bytes:
    """``record`` with a new wearer: hand shape, size and hub placement replaced, the
    factory part (glove id, tables, handedness, provenance) kept byte for byte, so the
    device takes it without an unlock; sealed anew. Raises ValueError on bytes that are
    not a record, and RecordError on one whose digest does not match."""
    if record_integrity(record) == MISMATCH:
        raise RecordError("its digest does not match its bytes: the record is corrupted")
    rec = parse_calibration_record(record)
    if rec.schema != SCHEMA:
        raise ValueError(f"calibration record schema {rec.schema}, expected {SCHEMA}")
    _set_user_part(rec, shape, placement, hand_length_mm, hand_breadth_mm)
    rec.ClearField("record_sha256")
    return seal(bytes(rec.SerializeToString()))
