"""The calibration record on the host: contents, and refusals in words."""

from __future__ import annotations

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
