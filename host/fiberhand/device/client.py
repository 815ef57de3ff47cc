"""Talking to a device over the link: `DeviceClient` (info, calibration, replay, counters).

The port is anything pyserial's ``serial_for_url`` opens: a serial device
path (``/dev/ttyACM0``) or ``socket://host:port`` (the x86 device process,
``fiberhand-fw-sim``). Each call sends one Command in a link frame (type 1)
and waits for the Reply (type 2) with the same id; a missing reply within
the timeout, a reply that does not decode or an error code from the device
raises `DeviceError` with the device's words.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from typing import Any

import serial

from fiberhand.device.framing import FrameReader, encode_frame

TYPE_COMMAND = 1
TYPE_REPLY = 2
CHUNK_BYTES = 1024
ProgressFn = Callable[[int, int], None]


def _pb() -> Any:
    from fiberhand.recording._pb.fiberhand.v1 import device_pb2

    return device_pb2


class DeviceError(RuntimeError):
    """The device refused a command or did not answer; ``code`` is its ErrorCode name."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{message} ({code})" if code else message)
        self.code = code


class DeviceClient:
    def __init__(self, port: str, timeout_s: float = 5.0) -> None:
        try:
            self._port = serial.serial_for_url(port, timeout=timeout_s)
        except (serial.SerialException, ValueError) as exc:
            raise DeviceError("", f"cannot open {port}: {exc}") from exc
        self._reader = FrameReader()
        self._sequence = 0
        self._id = 0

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

    def _call(self, **kind: Any) -> Any:
        pb = _pb()
        self._id = (self._id + 1) & 0xFFFFFFFF
        command = pb.Command(id=self._id, **kind)
        self._port.write(encode_frame(self._sequence, TYPE_COMMAND, command.SerializeToString()))
        self._sequence = (self._sequence + 1) & 0xFFFF
        while True:
            data = self._port.read(1)  # blocks up to the timeout; read(n) would wait for n
            if not data:
                raise DeviceError("", "no reply from the device (timed out)")
            waiting = self._port.in_waiting
            if waiting:
                data += self._port.read(waiting)
            for frame in self._reader.feed(data):
                if frame.type != TYPE_REPLY:
                    continue
                reply = pb.Reply.FromString(frame.payload)
                if reply.id != self._id:
                    continue  # a late reply to an earlier command
                if reply.error != pb.ERROR_NONE:
                    raise DeviceError(pb.ErrorCode.Name(reply.error), reply.message)
                return reply

    def info(self) -> Any:
        return self.call(get_info=_pb().GetInfo()).info

    def counters(self) -> Any:
        return self.call(get_counters=_pb().GetCounters()).counters

    def reset(self) -> None:
        self.call(reset=_pb().Reset())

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

    def write_calibration(self, record: bytes, progress: ProgressFn | None = None) -> int:
        """Write a calibration record; returns the store's new sequence number."""
        pb = _pb()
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


def session_frames(session: Any) -> list[Any]:
    """A recording's wavelength frames as DeviceWavelengthFrame messages (the FHRP layout)."""
    import numpy as np

    from fiberhand.firmware.replay import FRAME_DTYPE, encode_frames

    pb = _pb()
    rec = np.frombuffer(encode_frames(session), dtype=FRAME_DTYPE)
    return [pb.DeviceWavelengthFrame(t_ns=int(r["t_ns"]), present=int(r["present"]),
                                     wavelengths_q8=r["wavelengths"].reshape(-1).tolist(),
                                     valid=r["valid"].reshape(-1).tobytes())
            for r in rec]
