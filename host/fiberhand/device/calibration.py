"""The calibration record the device stores (proto CalibrationRecord): built on the host.

`calibration_record` packs what the pipeline needs that is particular to a
glove and its wearer — the five tunnel tables (the FHTT layout), the hub
placement and the scaled hand in the firmware's fixed-point formats
(`fiberhand.firmware.encode`), the hand size and the factory alignment's
provenance — into the bytes the device's calibration store holds and
firmware/device/calibration.cpp parses in place.
"""

from __future__ import annotations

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
    return bytes(rec.SerializeToString())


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
    device takes it without an unlock. Raises ValueError on bytes that are not a record."""
    rec = parse_calibration_record(record)
    if rec.schema != SCHEMA:
        raise ValueError(f"calibration record schema {rec.schema}, expected {SCHEMA}")
    _set_user_part(rec, shape, placement, hand_length_mm, hand_breadth_mm)
    return bytes(rec.SerializeToString())
