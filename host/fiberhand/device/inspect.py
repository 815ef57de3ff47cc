"""A calibration record in words (``fiberhand calib inspect``): every field, its
provenance and its digests, so a station or an engineer can read a calib.pb
without the device.

The digests are the ones the device reports for the same bytes: the whole
file's SHA-256 is DeviceInfo.calibration_sha256 once written, the factory
part's is DeviceInfo.factory_sha256 (`calibration.factory_sha256`), and the
record's own digest (field 15) says whether the bytes are the ones it was
sealed with.
"""

from __future__ import annotations

import datetime
import hashlib
import struct
import zlib
from typing import Any

import numpy as np

from fiberhand.device.calibration import (
    BONES,
    MISMATCH,
    NO_DIGEST,
    TRAILER_BYTES,
    VERIFIED,
    factory_sha256,
    parse_calibration_record,
    record_integrity,
)
from fiberhand.firmware.encode import POS_BITS, UNIT_BITS
from fiberhand.glove import DIGITS

_POS = 2.0**-POS_BITS
_UNIT = 2.0**-UNIT_BITS
#: HandShapeQ field order after the bones (firmware/handmodel/forward.hpp).
_THUMB_REST = slice(30, 39)
_PALM_CENTRE = slice(39, 42)
_DORSUM = slice(42, 45)
_LOCATOR_FRACTION = slice(45, 59)
_LOCATOR_HEIGHT = slice(59, 73)


def _vec(values: Any, scale: float, digits: int = 3) -> str:
    return "[" + ", ".join(f"{v * scale:.{digits}f}" for v in values) + "]"


def digest_words(record: bytes) -> str:
    """The record's own digest in one phrase."""
    state = record_integrity(record)
    if state == VERIFIED:
        return (f"verified (field 15: sha256 of the first {len(record) - TRAILER_BYTES} bytes "
                f"{record[-32:].hex()})")
    if state == MISMATCH:
        return (f"MISMATCH: the record says {record[-32:].hex()}, its bytes hash to "
                f"{hashlib.sha256(record[:-TRAILER_BYTES]).hexdigest()}: corrupted")
    assert state == NO_DIGEST
    return "no digest (a record from before digests, or cut short): the device refuses to take it"


def _table_line(t: Any) -> str:
    blob = bytes(t.fhtt)
    name = DIGITS[t.digit] if 0 <= t.digit < len(DIGITS) else f"digit {t.digit}"
    if len(blob) < 96:
        return f"  {name:<7} {len(blob)} bytes: too short for a tunnel table"
    magic, version, digit, mult, n, lo, hi, flags, source = struct.unpack_from("<4sHBBHHHH32s",
                                                                               blob)
    (crc,) = struct.unpack_from("<I", blob, len(blob) - 4)
    crc_ok = zlib.crc32(blob[:-4]) == crc
    aligned = "aligned" if flags & 1 else "nominal (no alignment applied)"
    side = "left" if flags & 2 else "right"
    return (f"  {name:<7} {len(blob)} bytes, {magic.decode(errors='replace')} v{version}, "
            f"digit {digit}, x{mult}, L={n}, search {lo}..{hi}, {aligned}, {side}, "
            f"crc32 {crc:08x} ({'ok' if crc_ok else 'WRONG'}), glove sha256 {source.hex()[:16]}..."
            f", sha256 {hashlib.sha256(blob).hexdigest()[:16]}...")


def record_lines(record: bytes, name: str = "record") -> list[str]:
    """Every field of a calibration record, readable. ValueError when the bytes do not
    decode as one (a record whose digest fails is still shown: that is what to look at)."""
    rec = parse_calibration_record(record)
    glove = bytes(rec.glove_id).rstrip(b"\x00").decode(errors="replace")
    hand = {1: "right", 2: "left"}.get(rec.handedness, f"handedness {rec.handedness}")
    lines = [
        f"{name}: {len(record)} bytes, sha256 {hashlib.sha256(record).hexdigest()}",
        "  (the device reports this sha256 for it once written: `fiberhand device info`)",
        f"record digest: {digest_words(record)}",
        f"schema {rec.schema}, glove {glove or '(none)'} "
        f"({bytes(rec.glove_id).hex()}), {hand}",
        f"factory part sha256 {factory_sha256(rec).hex()}",
        "  (tables, handedness and provenance: a write that changes it needs the station's "
        "unlock)",
    ]
    a = rec.alignment
    when = (datetime.datetime.fromtimestamp(a.unix_time_s, datetime.UTC).isoformat()
            if a.unix_time_s else "not recorded")
    lines.append(f"provenance: source {a.source or '(none)'}, station {a.station_id or '(none)'}"
                 f", made {when}; largest tunnel correction {a.rotation_udeg / 1e6:.6f} deg, "
                 f"{a.translation_um / 1e3:.3f} mm")
    lines.append(f"tunnel tables ({len(rec.tables)}):")
    lines.extend(_table_line(t) for t in rec.tables)
    p = list(rec.placement)
    if len(p) == 12:
        r = np.array(p[:9]).reshape(3, 3)
        lines.append("hub placement (p_palm = R p_hub + t): R = "
                     + "[" + ", ".join(_vec(row, _UNIT, 6) for row in r) + "], t = "
                     + _vec(p[9:], _POS) + " mm")
    else:
        lines.append(f"hub placement: {len(p)} values (the device needs 12)")
    lines.append(f"hand: length {rec.hand_length_q16 * _POS:.3f} mm, breadth "
                 f"{rec.hand_breadth_q16 * _POS:.3f} mm")
    s = list(rec.hand_shape)
    if len(s) == 73:
        lines.append("hand shape (73 values, HandShapeQ order):")
        base = np.array(s[:15]).reshape(5, 3)
        bones = np.array(s[BONES]).reshape(5, 3)
        for d, digit in enumerate(DIGITS):
            lines.append(f"  {digit:<7} base {_vec(base[d], _POS)} mm, bones "
                         f"{_vec(bones[d], _POS)} mm")
        lines.append("  thumb rest R = [" + ", ".join(
            _vec(row, _UNIT, 6) for row in np.array(s[_THUMB_REST]).reshape(3, 3)) + "]")
        lines.append(f"  palm centre {_vec(s[_PALM_CENTRE], _POS)} mm, dorsum "
                     f"{_vec(s[_DORSUM], _POS)} mm")
        lines.append(f"  locator fractions {_vec(s[_LOCATOR_FRACTION], _UNIT, 4)}")
        lines.append(f"  locator heights {_vec(s[_LOCATOR_HEIGHT], _POS)} mm")
    else:
        lines.append(f"hand shape: {len(s)} values (the device needs 73)")
    return lines
