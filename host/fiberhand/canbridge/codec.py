"""PoseFrame <-> CAN-FD messages through the DBC (proto/can/fiberhand.dbc).

`PoseEncoder` turns a device `PoseFrame` into one `can.Message` per layout
message: physical values from the firmware's formats (`theta_value`,
Q15.16 positions), packed by cantools, CRC applied by cantools' AUTOSAR
E2E profile 5 helper. `PoseDecoder` is the consumer's side: it checks
each message's length and CRC, groups messages by their frame counter and
returns a `CanPose` when a frame is complete, counting everything it
refuses in `DecoderCounters` (monotonic, never reset).

Cost: about 0.1 ms of cantools work per message in CPython; nothing
grows with the stream (the decoder holds at most `MAX_PENDING` partial
frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
from cantools.autosar import apply_profile5_crc, check_profile5_crc
from numpy.typing import NDArray

from fiberhand.canbridge.layout import (
    COUNTER_SIGNAL,
    CRC_SIGNAL,
    DBC_PATH,
    DEFAULT_BASE_ID,
    MESSAGE_BYTES,
    MESSAGES,
    MessageLayout,
)
from fiberhand.firmware.encode import POS_BITS, theta_value
from fiberhand.firmware.replay import DIGIT_STATUS
from fiberhand.glove import DIGITS
from fiberhand.handmodel import LANDMARK_NAMES, N_LANDMARKS, N_PARAMETERS, PARAMETER_NAMES

FloatArray = NDArray[np.float64]
MAX_STANDARD_ID = 0x7FF
MAX_EXTENDED_ID = 0x1FFFFFFF
#: Partial frames the decoder waits for at once (reordering across frames).
MAX_PENDING = 4
_COUNTER_MODULO = 256
_HALF = _COUNTER_MODULO // 2


@lru_cache(maxsize=4)
def load_database(path: Path = DBC_PATH) -> cantools.database.can.Database:
    """The DBC, checked to hold the layout's messages (a stale file fails here)."""
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise ValueError(f"cannot load the CAN database {path}: {exc}") from exc
    assert isinstance(db, cantools.database.can.Database)
    for m in MESSAGES:
        try:
            signals = {s.name for s in db.get_message_by_name(m.name).signals}
        except KeyError:
            raise ValueError(f"{path} has no message {m.name}; regenerate it "
                             "(python -m fiberhand.canbridge.layout --write)") from None
        if signals != {s.name for s in m.signals}:
            raise ValueError(f"{path}: {m.name}'s signals differ from the layout; regenerate it")
    return db


def check_base_id(base_id: int, extended: bool) -> None:
    top = MAX_EXTENDED_ID if extended else MAX_STANDARD_ID
    if not 0 <= base_id <= top - (len(MESSAGES) - 1):
        kind = "29-bit" if extended else "11-bit"
        raise ValueError(f"base id 0x{base_id:X} does not leave room for {len(MESSAGES)} "
                         f"{kind} ids (0 .. 0x{top - len(MESSAGES) + 1:X}"
                         + ("" if extended else "; use an extended id for more") + ")")


class _Messages:
    """The layout's messages as cantools message definitions, keyed by CAN id."""

    def __init__(self, base_id: int, extended: bool, db: cantools.database.can.Database | None):
        check_base_id(base_id, extended)
        db = db or load_database()
        self.base_id, self.extended = base_id, extended
        self.defs: list[tuple[MessageLayout, Any]] = [
            (m, db.get_message_by_name(m.name)) for m in MESSAGES]

    def by_id(self, msg: can.Message) -> tuple[MessageLayout, Any] | None:
        k = msg.arbitration_id - self.base_id
        if msg.is_extended_id != self.extended or not 0 <= k < len(self.defs):
            return None
        return self.defs[k]


def _require(pose: Any, name: str, count: int) -> list[int]:
    values = list(getattr(pose, name))
    if len(values) != count:
        raise ValueError(f"PoseFrame.{name} has {len(values)} values, expected {count}")
    return values


class PoseEncoder:
    """PoseFrame -> CAN-FD messages; the counter goes up by one per frame (from 0)."""

    def __init__(self, base_id: int = DEFAULT_BASE_ID, extended: bool = False,
                 db: cantools.database.can.Database | None = None) -> None:
        self._messages = _Messages(base_id, extended, db)
        self.counter = 0

    def values(self, pose: Any) -> dict[str, dict[str, float | int]]:
        """The physical signal values of each message (counter and CRC 0), by message name."""
        n = len(DIGITS)
        status = _require(pose, "status", n)
        if any(not 0 <= s < len(DIGIT_STATUS) for s in status):
            raise ValueError(f"PoseFrame.status {status} holds an unknown DigitStatus")
        theta = theta_value(np.array(_require(pose, "theta", N_PARAMETERS), dtype=np.int64))
        pos_scale = 2.0**-POS_BITS
        landmarks = np.array(_require(pose, "landmarks_q16", 3 * N_LANDMARKS)) * pos_scale
        rms = np.array(_require(pose, "digit_rms_q16", n)) * pos_scale
        detail = _require(pose, "detail", n)
        start_index = _require(pose, "start_index", n)
        flat: dict[str, float | int] = {
            "t_ns": int(pose.t_ns), "solved": int(pose.solved),
            "converged": int(pose.converged), "iterations": int(pose.iterations),
            "pipeline_us": int(pose.pipeline_us)}
        for d, name in enumerate(DIGITS):
            flat[f"status_{name}"] = status[d]
            flat[f"detail_{name}"] = detail[d]
            flat[f"start_index_{name}"] = start_index[d]
            flat[f"rms_{name}"] = float(rms[d])
        flat.update({p: float(v) for p, v in zip(PARAMETER_NAMES, theta, strict=True)})
        for k, name in enumerate(LANDMARK_NAMES):
            for a, axis in enumerate("xyz"):
                flat[f"{name}_{axis}"] = float(landmarks[3 * k + a])
        out: dict[str, dict[str, float | int]] = {}
        for layout, definition in self._messages.defs:
            values: dict[str, float | int] = {CRC_SIGNAL: 0, COUNTER_SIGNAL: 0}
            for s in definition.signals:
                if s.name in values:
                    continue
                v = flat[s.name]
                # Only the top half step of a format rounds past the signal's maximum.
                values[s.name] = min(v, s.maximum) if isinstance(v, float) else v
            out[layout.name] = values
        return out

    def encode(self, pose: Any) -> list[can.Message]:
        """One frame's messages, in id order; raises ValueError on a malformed PoseFrame."""
        values = self.values(pose)
        out = []
        for layout, definition in self._messages.defs:
            signals = values[layout.name]
            signals[COUNTER_SIGNAL] = self.counter
            try:
                data = definition.encode(signals, strict=True)
            except cantools.database.EncodeError as exc:
                raise ValueError(f"PoseFrame does not fit {layout.name}: {exc}") from exc
            protected = apply_profile5_crc(data, layout.data_id)
            assert protected is not None and len(protected) == MESSAGE_BYTES
            out.append(can.Message(
                arbitration_id=self._messages.base_id + layout.index,
                is_extended_id=self._messages.extended, is_fd=True, bitrate_switch=True,
                data=bytes(protected)))
        self.counter = (self.counter + 1) % _COUNTER_MODULO
        return out


@dataclass(frozen=True)
class CanPose:
    """One pose frame as a consumer receives it: physical values, hub frame.

    ``status`` names (DIGIT_STATUS) per digit; ``theta`` (28,) rad / mm in
    PARAMETERS order (root rotation, root translation, 22 joints);
    ``landmarks_mm`` (21, 3) in LANDMARKS order; ``lost_before``: frames the
    counter skipped since the previous accepted frame; ``received_s``: bus
    timestamp of the frame's last message.
    """

    counter: int
    t_ns: int
    solved: bool
    converged: bool
    iterations: int
    status: tuple[str, ...]
    detail: tuple[int, ...]
    start_index: tuple[int, ...]
    digit_rms_mm: FloatArray
    pipeline_us: int
    theta: FloatArray
    landmarks_mm: FloatArray
    lost_before: int
    received_s: float

    def to_json(self) -> dict[str, Any]:
        return {"counter": self.counter, "t_ns": self.t_ns, "solved": self.solved,
                "converged": self.converged, "iterations": self.iterations,
                "status": list(self.status), "detail": list(self.detail),
                "start_index": list(self.start_index),
                "digit_rms_mm": self.digit_rms_mm.tolist(), "pipeline_us": self.pipeline_us,
                "theta": self.theta.tolist(), "landmarks_mm": self.landmarks_mm.tolist(),
                "lost_before": self.lost_before}


@dataclass
class DecoderCounters:
    """What the decoder saw; monotonic. Messages: messages, foreign (other ids,
    ignored), length_errors, crc_errors, repeated (counter of the frame just
    taken), stale (counter behind it), duplicates (one message twice in a
    frame). Frames: frames (taken), lost_frames (counter gaps, including the
    incomplete ones), incomplete (given up with messages missing), resyncs
    (the sender restarted its counter), time_backwards (t_ns not after the
    previous frame's: taken, but a restart or replay)."""

    messages: int = 0
    foreign: int = 0
    length_errors: int = 0
    crc_errors: int = 0
    repeated: int = 0
    stale: int = 0
    duplicates: int = 0
    frames: int = 0
    lost_frames: int = 0
    incomplete: int = 0
    resyncs: int = 0
    time_backwards: int = 0

    def problems(self) -> dict[str, int]:
        """The non-zero counters that mean something went wrong on the way."""
        ok = {"messages", "foreign", "frames"}
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name not in ok and getattr(self, f.name)}


@dataclass
class _Group:
    behind: bool  # its counter was behind the last frame taken when it began
    counted: bool  # given up, it counts as incomplete (not behind, not before the first frame)
    parts: dict[int, dict[str, Any]] = field(default_factory=dict)
    received_s: float = 0.0


class PoseDecoder:
    """CAN messages -> CanPose, one per complete frame (see the DBC header).

    A frame is taken when all its messages (any order) arrived with good
    length and CRC and its counter is ahead of the last frame taken (by
    1..127, mod 256). Two complete frames in a row whose counters are behind
    mean the sender restarted: the decoder follows it (``resyncs``).
    """

    def __init__(self, base_id: int = DEFAULT_BASE_ID, extended: bool = False,
                 db: cantools.database.can.Database | None = None) -> None:
        self._messages = _Messages(base_id, extended, db)
        self.counters = DecoderCounters()
        self._last: int | None = None
        self._last_t_ns: int | None = None
        self._stale_complete: int | None = None
        self._pending: dict[int, _Group] = {}

    def feed(self, msg: can.Message) -> CanPose | None:
        c = self.counters
        c.messages += 1
        found = self._messages.by_id(msg)
        if found is None:
            c.foreign += 1
            return None
        layout, definition = found
        data = bytes(msg.data)
        if len(data) != MESSAGE_BYTES:
            c.length_errors += 1
            return None
        if not check_profile5_crc(data, layout.data_id):
            c.crc_errors += 1
            return None
        values = definition.decode(data, decode_choices=False)
        counter = int(values[COUNTER_SIGNAL])
        behind = False
        if self._last is not None:
            delta = (counter - self._last) % _COUNTER_MODULO
            if delta == 0:
                c.repeated += 1
                return None
            behind = delta >= _HALF
            if behind:
                c.stale += 1
        group = self._pending.get(counter)
        if group is None:
            group = self._pending[counter] = _Group(behind, not behind and self._last is not None)
            while len(self._pending) > MAX_PENDING:
                self._drop(next(iter(self._pending)))
        if layout.index in group.parts:
            c.duplicates += 1
            return None
        group.parts[layout.index] = values
        group.received_s = max(group.received_s, float(msg.timestamp))
        if len(group.parts) < len(MESSAGES):
            return None
        del self._pending[counter]
        if group.behind:
            follows = self._stale_complete == (counter - 1) % _COUNTER_MODULO
            self._stale_complete = counter
            if not follows:
                return None
            c.resyncs += 1
            lost = 0
        else:
            lost = 0 if self._last is None else (counter - self._last) % _COUNTER_MODULO - 1
        self._stale_complete = None
        self._last = counter
        c.lost_frames += lost
        for older in [k for k in self._pending if (counter - k) % _COUNTER_MODULO < _HALF]:
            self._drop(older)
        pose = self._pose(counter, group, lost)
        if self._last_t_ns is not None and pose.t_ns <= self._last_t_ns:
            c.time_backwards += 1
        self._last_t_ns = pose.t_ns
        c.frames += 1
        return pose

    def _drop(self, counter: int) -> None:
        if self._pending.pop(counter).counted:
            self.counters.incomplete += 1

    def _pose(self, counter: int, group: _Group, lost: int) -> CanPose:
        v: dict[str, Any] = {}
        for part in group.parts.values():
            v.update(part)
        n = len(DIGIT_STATUS)
        status = tuple(DIGIT_STATUS[s] if s < n else f"unknown_{s}"
                       for s in (int(v[f"status_{d}"]) for d in DIGITS))
        return CanPose(
            counter=counter, t_ns=int(v["t_ns"]), solved=bool(v["solved"]),
            converged=bool(v["converged"]), iterations=int(v["iterations"]), status=status,
            detail=tuple(int(v[f"detail_{d}"]) for d in DIGITS),
            start_index=tuple(int(v[f"start_index_{d}"]) for d in DIGITS),
            digit_rms_mm=np.array([v[f"rms_{d}"] for d in DIGITS], dtype=np.float64),
            pipeline_us=int(v["pipeline_us"]),
            theta=np.array([v[p] for p in PARAMETER_NAMES], dtype=np.float64),
            landmarks_mm=np.array([[v[f"{name}_{a}"] for a in "xyz"] for name in LANDMARK_NAMES],
                                  dtype=np.float64),
            lost_before=lost, received_s=group.received_s)
