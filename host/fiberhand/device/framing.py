"""The device link's frames on the host side (the layout of firmware/link/frame.hpp).

A frame on the wire is COBS-encoded (the `cobs` package) and ends with a
0x00 delimiter. Decoded, little-endian::

    u16 sequence | u8 type | u16 length | payload[length] | u32 crc32

with zlib's CRC-32 over everything before it. `FrameReader` takes bytes as
they arrive and returns whole, checked frames; a frame that is oversized,
fails COBS, has a length that disagrees with its size or a wrong CRC is
counted and dropped, and sequence jumps count lost frames, as the firmware's
reader does.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

from cobs import cobs

MAX_PAYLOAD = 4096  # firmware kLinkMaxPayload
_HEADER = struct.Struct("<HBH")
_CRC = struct.Struct("<I")
MAX_FRAME = _HEADER.size + MAX_PAYLOAD + _CRC.size
#: Bytes a frame may take before its delimiter (firmware kLinkMaxEncoded).
MAX_ENCODED = MAX_FRAME + MAX_FRAME // 254 + 2  # as the firmware's reader buffer


@dataclass(frozen=True)
class Frame:
    sequence: int
    type: int
    payload: bytes


@dataclass
class LinkCounters:
    frames: int = 0
    oversized: int = 0
    cobs_errors: int = 0
    length_errors: int = 0
    crc_errors: int = 0
    lost: int = 0
    sequence_resets: int = 0

    @property
    def damaged(self) -> int:
        """Frames dropped because their bytes were damaged."""
        return self.oversized + self.cobs_errors + self.length_errors + self.crc_errors


def encode_frame(sequence: int, type_: int, payload: bytes) -> bytes:
    """The bytes to send for one frame, delimiter included.

    Raises ValueError for a payload over MAX_PAYLOAD bytes or fields out of range.
    """
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes; the link carries at most {MAX_PAYLOAD}")
    if not (0 <= sequence < 1 << 16 and 0 <= type_ < 1 << 8):
        raise ValueError(f"sequence {sequence} or type {type_} out of range")
    body = _HEADER.pack(sequence, type_, len(payload)) + bytes(payload)
    return bytes(cobs.encode(body + _CRC.pack(zlib.crc32(body)))) + b"\x00"


@dataclass
class FrameReader:
    """Incremental decoder: ``feed(bytes)`` returns the frames those bytes completed."""

    counters: LinkCounters = field(default_factory=LinkCounters)
    _buffer: bytearray = field(default_factory=bytearray)
    _overflow: bool = False
    _last_sequence: int | None = None

    def feed(self, data: bytes) -> list[Frame]:
        out: list[Frame] = []
        for chunk_end, part in _split_keep(data):
            if len(self._buffer) + len(part) > MAX_ENCODED:
                self._overflow = True
                self._buffer.clear()
            elif not self._overflow:
                self._buffer += part
            if chunk_end:
                frame = self._finish()
                if frame is not None:
                    out.append(frame)
        return out

    def _finish(self) -> Frame | None:
        encoded, overflow = bytes(self._buffer), self._overflow
        self._buffer.clear()
        self._overflow = False
        c = self.counters
        if overflow:
            c.oversized += 1
            return None
        if not encoded:
            return None  # back-to-back delimiters: an idle line
        try:
            raw = cobs.decode(encoded)
        except cobs.DecodeError:
            c.cobs_errors += 1
            return None
        n = _HEADER.size + _CRC.size
        if len(raw) < n or len(raw) != n + _HEADER.unpack_from(raw)[2]:
            c.length_errors += 1
            return None
        body = raw[: -_CRC.size]
        if zlib.crc32(body) != _CRC.unpack_from(raw, len(body))[0]:
            c.crc_errors += 1
            return None
        sequence, type_, _ = _HEADER.unpack_from(raw)
        if self._last_sequence is not None:
            gap = (sequence - self._last_sequence - 1) & 0xFFFF
            if gap < 0x8000:
                c.lost += gap
            else:
                c.sequence_resets += 1
        self._last_sequence = sequence
        c.frames += 1
        return Frame(sequence, type_, bytes(body[_HEADER.size :]))


def _split_keep(data: bytes) -> list[tuple[bool, bytes]]:
    """(ends a frame, bytes before the delimiter) for each delimiter-separated piece."""
    parts = data.split(b"\x00")
    return [(i < len(parts) - 1, p) for i, p in enumerate(parts)]
