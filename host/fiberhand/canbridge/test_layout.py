"""The checked-in DBC is the generator's output, and cantools reads it as the
layout says: CAN-FD, 64 bytes, ids, Data IDs, and signal ranges that cover
the firmware's fixed-point formats whole."""

from __future__ import annotations

import cantools

from fiberhand.canbridge.layout import (
    DATA_ID_BASE,
    DBC_PATH,
    DEFAULT_BASE_ID,
    MESSAGES,
    dbc_text,
)
from fiberhand.firmware.encode import ANGLE_BITS, POS_BITS
from fiberhand.handmodel import LANDMARK_NAMES, PARAMETER_NAMES


def test_the_checked_in_dbc_is_the_generated_one() -> None:
    assert DBC_PATH.read_text() == dbc_text(), (
        f"{DBC_PATH} is stale: run `python -m fiberhand.canbridge.layout --write`")


def test_cantools_reads_the_layout() -> None:
    db = cantools.database.load_file(str(DBC_PATH), strict=True)  # overlaps, sizes
    assert isinstance(db, cantools.database.can.Database) and db.dbc is not None
    assert db.dbc.attributes["BusType"].value == "CAN FD"
    assert [m.frame_id for m in db.messages] == [DEFAULT_BASE_ID + k for k in range(5)]
    for layout, m in zip(MESSAGES, db.messages, strict=True):
        assert (m.name, m.length, m.is_fd, m.is_extended_frame) == (layout.name, 64, True, False)
        assert m.dbc is not None
        assert m.dbc.attributes["FH_E2EDataID"].value == DATA_ID_BASE + layout.index
        assert (m.get_signal_by_name("E2E_CRC").start, m.get_signal_by_name("E2E_Counter").start) \
            == (0, 16)  # where AUTOSAR profile 5 (cantools.autosar) puts them
    names = {s.name for m in db.messages for s in m.signals}
    assert set(PARAMETER_NAMES) <= names
    assert {f"{n}_{a}" for n in LANDMARK_NAMES for a in "xyz"} <= names
    # Each fixed-point signal spans its firmware format's int32 range exactly.
    angle = 2.0**31 / 2**ANGLE_BITS
    position = 2.0**31 / 2**POS_BITS
    for m in db.messages:
        for s in m.signals:
            if s.unit in ("rad", "mm"):
                top = angle if s.unit == "rad" else position
                assert s.is_signed and s.offset == 0
                assert (s.minimum, s.maximum) == (-top, top - s.scale), s.name
                assert s.scale * 2 ** (s.length - 1) == top, s.name
