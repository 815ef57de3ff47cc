"""Talking to a device over the link: `DeviceClient` (info, calibration, unlock,
replay, streaming, counters, event log).

The port is anything pyserial's ``serial_for_url`` opens: a serial device
path (``/dev/ttyACM0``) or ``socket://host:port`` (the x86 device process,
``fiberhand-fw-sim``). Each call sends one Command in a link frame (type 1)
and waits for the Reply (type 2) with the same id. A lost command or reply
is sent again with the same id and bytes (after ``retry_after_s``, or at once
when the device NAKs a damaged frame or a damaged frame arrives); the device
answers a repeat from its reply cache, so nothing runs twice. No reply
within the timeout, a reply that does not decode or an error code from the
device raises `DeviceError` with the device's words. Damaged frames are never
decoded (framing.FrameReader) and are counted in ``link_counters``.
"""

from __future__ import annotations

import secrets
import time
import zlib
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import serial

from fiberhand.device.calibration import check_record
from fiberhand.device.framing import FrameReader, LinkCounters, encode_frame
from fiberhand.device.unlock import device_secret, unlock_response

TYPE_COMMAND = 1
TYPE_REPLY = 2
TYPE_POSE = 3
TYPE_WAVELENGTHS = 4
TYPE_NAK = 5
CHUNK_BYTES = 1024
ProgressFn = Callable[[int, int], None]
_POLL_S = 0.02


def _pb() -> Any:
    from fiberhand.recording._pb.fiberhand.v1 import device_pb2

    return device_pb2


class DeviceError(RuntimeError):
    """The device refused a command or did not answer; ``code`` is its ErrorCode name."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{message} ({code})" if code else message)
        self.code = code


@dataclass
class ClientCounters:
    """What the host saw of the link, beside the frame counters."""

    commands: int = 0
    retries: int = 0
    naks: int = 0
    stale_replies: int = 0  # a reply to an earlier command, dropped
    stream_sent: int = 0
    stream_received: int = 0


class DeviceClient:
    def __init__(self, port: str, timeout_s: float = 5.0, *, retry_after_s: float = 0.25,
                 link: Any = None) -> None:
        """``link``: an open byte stream with read/write/close (e.g. USB) instead of ``port``."""
        if link is None:
            try:
                link = serial.serial_for_url(port, timeout=_POLL_S)
            except (serial.SerialException, ValueError) as exc:
                raise DeviceError("", f"cannot open {port}: {exc}") from exc
        self._port = link
        self._port.timeout = _POLL_S
        self._timeout_s = timeout_s
        self._retry_after_s = retry_after_s
        self._reader = FrameReader()
        self._sequence = 0
        self._id = secrets.randbits(32)  # never the last session's ids (the reply cache)
        self._poses: deque[Any] = deque()
        self.counters_seen = ClientCounters()

    @property
    def link_counters(self) -> LinkCounters:
        return self._reader.counters

    def close(self) -> None:
        self._port.close()

    def __enter__(self) -> DeviceClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def call(self, **kind: Any) -> Any:
        """Send one Command (``kind`` its oneof field) and return the Reply."""
        try:
            return self._call(**kind)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError("", f"link lost: {exc}") from exc

    def _send(self, type_: int, payload: bytes) -> None:
        self._port.write(encode_frame(self._sequence, type_, payload))
        self._sequence = (self._sequence + 1) & 0xFFFF

    def _frames(self) -> Iterator[Any]:
        """Frames from what the port has now (waits up to one poll interval)."""
        data = self._port.read(max(1, getattr(self._port, "in_waiting", 0) or 0))
        if data:
            yield from self._reader.feed(data)

    def _call(self, **kind: Any) -> Any:
        pb = _pb()
        self._id = (self._id + 1) & 0xFFFFFFFF or 1
        payload = pb.Command(id=self._id, **kind).SerializeToString()
        self.counters_seen.commands += 1
        deadline = time.monotonic() + self._timeout_s
        attempts = 0
        while time.monotonic() < deadline:
            if attempts:
                self.counters_seen.retries += 1
            attempts += 1
            self._send(TYPE_COMMAND, payload)
            reply = self._await(self._id, min(deadline, time.monotonic() + self._retry_after_s))
            if reply is not None:
                if reply.error != pb.ERROR_NONE:
                    raise DeviceError(pb.ErrorCode.Name(reply.error), reply.message)
                return reply
        raise DeviceError("", f"no reply from the device within {self._timeout_s:g} s "
                              f"({attempts} attempts)")

    def _await(self, command_id: int, until: float) -> Any:
        """The Reply to ``command_id``, or None when it is time to send again."""
        pb = _pb()
        damage = self._reader.counters.damaged
        while time.monotonic() < until:
            for frame in self._frames():
                if frame.type == TYPE_POSE:
                    self._poses.append(pb.PoseFrame.FromString(frame.payload))
                elif frame.type == TYPE_NAK:
                    self.counters_seen.naks += 1
                    return None
                elif frame.type == TYPE_REPLY:
                    reply = pb.Reply.FromString(frame.payload)
                    if reply.id == command_id:
                        return reply
                    self.counters_seen.stale_replies += 1
            if self._reader.counters.damaged != damage:
                return None  # our reply may have been the damaged frame
        return None

    def info(self) -> Any:
        return self.call(get_info=_pb().GetInfo()).info

    def counters(self) -> Any:
        return self.call(get_counters=_pb().GetCounters()).counters

    def log(self, from_sequence: int = 0) -> tuple[list[Any], Any]:
        """The device's event log from ``from_sequence`` on, oldest first, read page by
        page (8 events a reply); returns the events and the last reply's EventLog
        (next_sequence, first_sequence, capacity, persistent). A firmware without
        the log refuses with ERROR_UNKNOWN_COMMAND (DeviceError)."""
        pb = _pb()
        events: list[Any] = []
        start = from_sequence
        # Bounded: each page moves on by at least one event; the device's ring
        # holds at most 4096 records (firmware/store/event_log.hpp kLogMaxSlots).
        for _ in range(4096 // 8 + 1):
            page = self.call(get_log=pb.GetLog(from_sequence=start)).log
            events.extend(page.events)
            if not page.events or page.events[-1].sequence + 1 >= page.next_sequence:
                break
            start = page.events[-1].sequence + 1
        return events, page

    def reset(self) -> None:
        self.call(reset=_pb().Reset())

    def unlock(self, station_key: bytes) -> None:
        """Unlock the factory calibration for the next commit (the station's key)."""
        pb = _pb()
        glove_id = bytes(self.info().glove_id)
        nonce = bytes(self.call(get_challenge=pb.GetChallenge()).challenge.nonce)
        response = unlock_response(device_secret(station_key, glove_id), glove_id, nonce)
        self.call(unlock=pb.Unlock(response=response))

    def read_calibration(self, progress: ProgressFn | None = None) -> bytes:
        pb = _pb()
        out = bytearray()
        total = None
        while total is None or len(out) < total:
            chunk = self.call(read_calibration=pb.ReadCalibration(offset=len(out),
                                                                   length=CHUNK_BYTES)).calibration
            total = chunk.total
            if not chunk.data:
                break
            out += chunk.data
            if progress is not None:
                progress(len(out), total)
        return bytes(out)

    def write_calibration(self, record: bytes, progress: ProgressFn | None = None,
                          station_key: bytes | None = None, *, check: bool = True) -> int:
        """Write a calibration record; returns the store's new sequence number.

        A record that changes the factory part (tables, handedness, alignment)
        needs ``station_key``; one that changes only the user part does not.
        The record is checked before anything is sent (`calibration.check_record`:
        its digest, then its fields; RecordError, a ValueError, says why);
        ``check=False`` sends it unchecked, for tests of the device's own checks.
        """
        pb = _pb()
        if check:
            check_record(record)
        if station_key is not None:
            self.unlock(station_key)
        self.call(write_calibration=pb.WriteCalibration(
            begin=pb.WriteBegin(length=len(record), crc32=zlib.crc32(record))))
        for at in range(0, len(record), CHUNK_BYTES):
            self.call(write_calibration=pb.WriteCalibration(
                chunk=pb.WriteChunk(offset=at, data=record[at : at + CHUNK_BYTES])))
            if progress is not None:
                progress(min(at + CHUNK_BYTES, len(record)), len(record))
        reply = self.call(write_calibration=pb.WriteCalibration(commit=pb.WriteCommit()))
        return int(reply.write.sequence)

    def inject(self, frame: Any) -> Any:
        """One DeviceWavelengthFrame through the device's pipeline; returns its PoseFrame."""
        return self.call(inject=frame).pose

    def stream(self, frames: Iterable[Any] | None = None, window: int = 4,
               idle_s: float | None = None) -> Iterator[Any]:
        """Stream poses: turn the device's stream on, yield PoseFrames as they
        come, turn it off when the caller stops or the frames run out.

        ``frames``: DeviceWavelengthFrames to send as link frames of type 4
        (replay as the interrogator would feed the device), at most ``window``
        ahead of the poses; a frame or pose lost on the link is not resent
        (counters_seen: stream_sent, stream_received). Without frames, the
        device's own source; ``idle_s`` ends the stream after that long without
        a pose.
        """
        pb = _pb()
        self.call(stream=pb.StreamControl(on=True))
        try:
            yield from self._stream(iter(frames) if frames is not None else None, window, idle_s)
        finally:
            self.call(stream=pb.StreamControl(on=False))

    def _stream(self, frames: Iterator[Any] | None, window: int,
                idle_s: float | None) -> Iterator[Any]:
        pb = _pb()
        pending: deque[int] = deque()  # t_ns of frames sent, not answered yet
        done = frames is None
        last = time.monotonic()
        wait_s = idle_s if idle_s is not None else self._retry_after_s
        while True:
            while not done and len(pending) < window:
                f = next(frames, None) if frames is not None else None
                if f is None:
                    done = True
                    break
                self._send(TYPE_WAVELENGTHS, f.SerializeToString())
                self.counters_seen.stream_sent += 1
                pending.append(int(f.t_ns))
            for frame in self._frames():
                if frame.type == TYPE_POSE:
                    self._poses.append(pb.PoseFrame.FromString(frame.payload))
                elif frame.type == TYPE_NAK and pending:
                    pending.popleft()  # the oldest frame in flight arrived damaged
                    last = time.monotonic()
            while self._poses:
                pose = self._poses.popleft()
                if pose.t_ns in pending:
                    while pending.popleft() != pose.t_ns:
                        pass  # the device answers in order: those before it were lost
                self.counters_seen.stream_received += 1
                last = time.monotonic()
                yield pose
            if time.monotonic() - last > wait_s:
                if done and (frames is not None or idle_s is not None):
                    return
                pending.clear()  # lost on the way; let the window move on
                last = time.monotonic()


def session_frames(session: Any) -> list[Any]:
    """A recording's wavelength frames as DeviceWavelengthFrame messages: shifts
    from the firmware's unstrained wavelengths (FHRP's pm x 2^8) and valid bits.
    ValueError when a valid peak lies beyond the wire's 1 um of its grating."""
    import numpy as np

    from fiberhand.firmware.encode import nominal_wavelengths_q8
    from fiberhand.firmware.replay import FRAME_DTYPE, encode_frames

    pb = _pb()
    rec = np.frombuffer(encode_frames(session), dtype=FRAME_DTYPE)
    valid = rec["valid"] != 0
    # A lost peak's value means nothing (the pipeline reads only valid ones): sent as 0.
    shifts = np.where(valid, rec["wavelengths"].astype(np.int64)
                      - nominal_wavelengths_q8()[None, None, None, :], 0)
    bits = np.packbits(valid.reshape(len(rec), -1), axis=1, bitorder="little")
    if np.any(np.abs(shifts) > 1 << 28):
        raise ValueError("a valid peak is more than 1 um from its grating's wavelength")
    return [pb.DeviceWavelengthFrame(t_ns=int(r["t_ns"]), present=int(r["present"]),
                                     shift_q8=s.reshape(-1).tolist(), valid_bits=b.tobytes())
            for r, s, b in zip(rec, shifts, bits, strict=True)]
