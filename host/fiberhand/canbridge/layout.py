"""The CAN-FD message layout of a pose frame, and the DBC file written from it.

One table (`MESSAGES`) says which signal sits where; `dbc_text` writes it
as ``proto/can/fiberhand.dbc`` (checked in; `test_layout.py` regenerates it
and fails on any difference), and the codec reads that file back through
cantools, so the bits are packed by cantools, never by hand here.

    python -m fiberhand.canbridge.layout --write   # after changing this file

Fixed-point honesty: every signal covers its firmware format's whole range
(a Q3.28 angle is [-8, 8) rad, a Q15.16 position [-32768, 32768) mm) and
drops only low bits, so no value the device can send saturates; the
resolution is stated per signal below and in the DBC.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

from fiberhand.firmware.encode import ANGLE_BITS, POS_BITS
from fiberhand.firmware.replay import DIGIT_STATUS
from fiberhand.glove import DIGITS
from fiberhand.handmodel import LANDMARK_NAMES, PARAMETER_NAMES

REPO = Path(__file__).resolve().parents[3]
DBC_PATH = REPO / "proto" / "can" / "fiberhand.dbc"
#: Default base id (11-bit): the messages take BASE .. BASE + 4.
DEFAULT_BASE_ID = 0x280
MESSAGE_BYTES = 64  # CAN-FD's largest payload (DLC 15)
CYCLE_MS = 17  # 60 Hz, as DBC's integer GenMsgCycleTime
#: AUTOSAR E2E profile 5 Data ID of message k: DATA_ID_BASE + k (in the CRC, never sent).
DATA_ID_BASE = 0x4600
CRC_SIGNAL = "E2E_CRC"
COUNTER_SIGNAL = "E2E_Counter"
LANDMARKS_PER_MESSAGE = 7
TRANSMITTER, RECEIVER = "FH_Glove", "FH_Robot"


@dataclass(frozen=True)
class Format:
    """A signed fixed-point signal: ``bits`` wide, value = raw * 2^-fraction."""

    bits: int
    fraction: int
    unit: str

    @property
    def factor(self) -> float:
        return 2.0**-self.fraction


#: Angles: the firmware's Q3.28 rad without its 12 lowest bits.
ANGLE = Format(20, ANGLE_BITS - 12, "rad")
#: Positions and residuals: the firmware's Q15.16 mm without its 10 lowest bits.
POSITION = Format(22, POS_BITS - 10, "mm")
# The integer bits must be the firmware's, so the whole range is covered.
assert ANGLE.bits - 1 - ANGLE.fraction == 31 - ANGLE_BITS
assert POSITION.bits - 1 - POSITION.fraction == 31 - POS_BITS


@dataclass(frozen=True)
class Signal:
    name: str
    start: int  # little-endian (Intel) start bit
    bits: int
    signed: bool
    factor: float = 1.0
    unit: str = ""
    comment: str = ""
    choices: tuple[str, ...] = ()

    # Integers stay integers (a 64-bit limit does not survive a float).
    @property
    def minimum(self) -> float | int:
        lo = -(2 ** (self.bits - 1)) if self.signed else 0
        return lo if self.factor == 1.0 else lo * self.factor

    @property
    def maximum(self) -> float | int:
        hi = 2 ** (self.bits - 1) - 1 if self.signed else 2**self.bits - 1
        return hi if self.factor == 1.0 else hi * self.factor


@dataclass(frozen=True)
class MessageLayout:
    index: int  # id = base id + index; Data ID = DATA_ID_BASE + index
    name: str
    comment: str
    signals: tuple[Signal, ...]

    @property
    def data_id(self) -> int:
        return DATA_ID_BASE + self.index

    @property
    def used_bits(self) -> int:
        return sum(s.bits for s in self.signals)


class _Packer:
    """Lays signals out one after another from bit 24 (after the E2E header)."""

    def __init__(self) -> None:
        self.signals: list[Signal] = [
            Signal(CRC_SIGNAL, 0, 16, False,
                   comment="AUTOSAR E2E profile 5 CRC-16 (CCITT-FALSE, init 0xFFFF) over "
                           "bytes 2..63 and then this message's Data ID, low byte first"),
            Signal(COUNTER_SIGNAL, 16, 8, False,
                   comment="pose frame counter, the same in every message of one frame; "
                           "+1 (mod 256) per frame"),
        ]
        self.at = 24

    def add(self, name: str, bits: int, signed: bool, factor: float = 1.0, unit: str = "",
            comment: str = "", choices: tuple[str, ...] = ()) -> None:
        self.signals.append(Signal(name, self.at, bits, signed, factor, unit, comment, choices))
        self.at += bits

    def fixed(self, name: str, fmt: Format, comment: str) -> None:
        self.add(name, fmt.bits, True, fmt.factor, fmt.unit, comment)

    def skip(self, bits: int) -> None:
        self.at += bits


def _status_message() -> MessageLayout:
    p = _Packer()
    p.add("t_ns", 64, True, unit="ns", comment="the frame's timestamp (device clock)")
    p.add("solved", 1, False, comment="1: the IK ran (at least one digit registered)")
    p.add("converged", 1, False, comment="1: the IK converged within its iteration bound")
    p.skip(6)
    p.add("iterations", 8, False, comment="IK iterations this frame")
    status = "DigitStatus: " + ", ".join(f"{k} {s}" for k, s in enumerate(DIGIT_STATUS))
    for d in DIGITS:
        p.add(f"status_{d}", 3, False, comment=status, choices=DIGIT_STATUS)
    p.skip(1)
    for d in DIGITS:
        p.add(f"detail_{d}", 8, False, comment="the shape or registration status behind a "
                                               "failure (firmware ShapeStatus/RegisterStatus)")
    for d in DIGITS:
        p.add(f"start_index_{d}", 16, True,
              comment="upsampled registration start index, -1 if none")
    p.add("pipeline_us", 32, False, unit="us", comment="the device's time for the frame")
    for d in DIGITS:
        p.fixed(f"rms_{d}", POSITION, "the digit's residual RMS, Q15.16 mm on the device")
    for name in PARAMETER_NAMES[0:3]:
        p.fixed(name, ANGLE, "root rotation, intrinsic X-Y'-Z'' Euler angle (hand model "
                             "README), hand in the hub frame; Q3.28 rad on the device")
    for name in PARAMETER_NAMES[3:6]:
        p.fixed(name, POSITION, "root translation = wrist joint centre, hub frame; "
                                "Q15.16 mm on the device")
    return MessageLayout(0, "FH_PoseStatus",
                         "Pose frame header: time, IK outcome, per-digit status, root pose",
                         tuple(p.signals))


def _joints_message() -> MessageLayout:
    p = _Packer()
    for name in PARAMETER_NAMES[6:]:
        p.fixed(name, ANGLE, "joint angle (hand model README); Q3.28 rad on the device")
    return MessageLayout(1, "FH_Joints", "The 22 joint angles, PARAMETERS order 6..27",
                         tuple(p.signals))


def _landmark_messages() -> list[MessageLayout]:
    out = []
    for k in range(0, len(LANDMARK_NAMES), LANDMARKS_PER_MESSAGE):
        p = _Packer()
        names = LANDMARK_NAMES[k : k + LANDMARKS_PER_MESSAGE]
        for name in names:
            for axis in "xyz":
                p.fixed(f"{name}_{axis}", POSITION,
                        "landmark, hub frame; Q15.16 mm on the device")
        n = k // LANDMARKS_PER_MESSAGE
        out.append(MessageLayout(2 + n, f"FH_Landmarks{n}",
                                 f"Landmarks {k}..{k + len(names) - 1} (LANDMARKS order)",
                                 tuple(p.signals)))
    return out


MESSAGES: tuple[MessageLayout, ...] = (_status_message(), _joints_message(),
                                       *_landmark_messages())
for _m in MESSAGES:
    assert _m.used_bits <= 8 * MESSAGE_BYTES, _m.name


def _num(x: float | int) -> str:
    """Exact decimal of a float (factors are powers of two: finite decimals)."""
    text = f"{Decimal(x):f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def _quote(text: str) -> str:
    return '"' + text.replace('"', "'") + '"'


_N, _BASE = len(MESSAGES), f"0x{DEFAULT_BASE_ID:03X}"
_ANGLE = (f"{ANGLE.bits} bits at 2^-{ANGLE.fraction} rad ({ANGLE.factor:.3g} rad, "
          f"{math.degrees(ANGLE.factor):.2g} deg)")
_POSITION = f"{POSITION.bits} bits at 2^-{POSITION.fraction} mm ({POSITION.factor * 1000:.1f} um)"
HEADER = f"""\
// fiberhand pose frames on CAN-FD (issue 6, "Device link", section 4 "CAN").
// Generated by host/fiberhand/canbridge/layout.py -- do not edit; regenerate with
// `python -m fiberhand.canbridge.layout --write` (test_layout.py fails on a stale file).
//
// One pose frame = {_N} CAN-FD messages of {MESSAGE_BYTES} bytes (bit rate switch on),
// ids BASE + 0 .. BASE + {_N - 1}. The ids below use the default BASE {_BASE}
// (11-bit); a bridge started with --base-id B sends id - {_BASE} + B (11- or
// 29-bit), e.g. one base per glove on a shared bus.
//
// Protection (AUTOSAR E2E profile 5 style): bytes 0-1 E2E_CRC, CRC-16/CCITT-FALSE
// (poly 0x1021, init 0xFFFF, no reflection, no final xor) over bytes 2..63 and
// then the message's Data ID (attribute FH_E2EDataID, low byte first; it is not
// sent, so a message under the wrong id fails its CRC); byte 2 E2E_Counter, the
// same in all messages of one frame and +1 mod 256 per frame. A consumer groups
// messages by counter, takes a frame when all {_N} arrived, and detects:
// a corrupted message (CRC), a lost frame (counter gap), a repeated or stale one
// (counter not ahead), an incomplete frame (not all messages), and, by its own
// clock, a sender that stopped (no frame for a few cycles).
//
// Values are physical through factor/offset and cover the firmware's formats'
// whole ranges, dropping low bits only:
// - angles (Q3.28 rad on the device): {_ANGLE}, [-8, 8) rad;
// - positions, residuals (Q15.16 mm): {_POSITION}, [-32768, 32768) mm.
// Rounded to nearest: the error is at most half a step (a whole step within half
// a step of the top of a range, which is clamped to the maximum).
// t_ns, counts and statuses are exact. Frame: the hub frame (DESIGN.md).
"""


def dbc_text() -> str:
    """The DBC file for `MESSAGES` at the default base id."""
    lines = [HEADER, 'VERSION "fiberhand-can-1"', "", "NS_ :", "", "BS_:", "",
             f"BU_: {TRANSMITTER} {RECEIVER}", ""]
    for m in MESSAGES:
        lines.append(f"BO_ {DEFAULT_BASE_ID + m.index} {m.name}: {MESSAGE_BYTES} {TRANSMITTER}")
        for s in m.signals:
            sign = "-" if s.signed else "+"
            lines.append(f" SG_ {s.name} : {s.start}|{s.bits}@1{sign} ({_num(s.factor)},0) "
                         f"[{_num(s.minimum)}|{_num(s.maximum)}] {_quote(s.unit)} {RECEIVER}")
        lines.append("")
    lines.append(f'CM_ "fiberhand pose frames: {len(MESSAGES)} CAN-FD messages per frame, '
                 'AUTOSAR E2E profile 5 style protection (see the file header).";')
    for m in MESSAGES:
        frame_id = DEFAULT_BASE_ID + m.index
        lines.append(f"CM_ BO_ {frame_id} {_quote(m.comment)};")
        for s in m.signals:
            if s.comment:
                lines.append(f"CM_ SG_ {frame_id} {s.name} {_quote(s.comment)};")
    formats = ",".join(_quote(c) for c in (
        "StandardCAN", "ExtendedCAN", *["reserved"] * 12, "StandardCAN_FD", "ExtendedCAN_FD"))
    lines += [
        'BA_DEF_ "BusType" STRING ;',
        f"BA_DEF_ BO_ \"VFrameFormat\" ENUM {formats};",
        'BA_DEF_ BO_ "CANFD_BRS" ENUM "0","1";',
        'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;',
        'BA_DEF_ BO_ "FH_E2EDataID" INT 0 65535;',
        'BA_DEF_DEF_ "BusType" "CAN FD";',
        'BA_DEF_DEF_ "VFrameFormat" "StandardCAN_FD";',
        'BA_DEF_DEF_ "CANFD_BRS" "1";',
        'BA_DEF_DEF_ "GenMsgCycleTime" 0;',
        'BA_DEF_DEF_ "FH_E2EDataID" 0;',
        'BA_ "BusType" "CAN FD";',
    ]
    for m in MESSAGES:
        frame_id = DEFAULT_BASE_ID + m.index
        lines += [f'BA_ "VFrameFormat" BO_ {frame_id} 14;',
                  f'BA_ "GenMsgCycleTime" BO_ {frame_id} {CYCLE_MS};',
                  f'BA_ "FH_E2EDataID" BO_ {frame_id} {m.data_id};']
    for m in MESSAGES:
        for s in m.signals:
            if s.choices:
                values = " ".join(f"{k} {_quote(c)}" for k, c in enumerate(s.choices))
                lines.append(f"VAL_ {DEFAULT_BASE_ID + m.index} {s.name} {values} ;")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write proto/can/fiberhand.dbc")
    parser.add_argument("--write", action="store_true", help=f"write {DBC_PATH}")
    args = parser.parse_args(argv)
    if args.write:
        DBC_PATH.parent.mkdir(parents=True, exist_ok=True)
        DBC_PATH.write_text(dbc_text())
        print(f"wrote {DBC_PATH}")
    else:
        sys.stdout.write(dbc_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
