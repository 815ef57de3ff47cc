"""Link frames on the host: the layout, round trips, and a stream gone wrong."""

from __future__ import annotations

import random
import struct
import zlib

import pytest
from cobs import cobs

from fiberhand.device import MAX_PAYLOAD, FrameReader, encode_frame


def test_layout_is_the_firmwares() -> None:
    wire = encode_frame(0x0102, 3, b"\x00\x01")
    assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
    raw = cobs.decode(wire[:-1])
    body = bytes([0x02, 0x01, 0x03, 0x02, 0x00, 0x00, 0x01])  # seq LE, type, len LE, payload
    assert raw == body + struct.pack("<I", zlib.crc32(body))


def test_frames_round_trip_in_any_chunking() -> None:
    rng = random.Random(3)
    sent = [(seq, rng.randrange(256), rng.randbytes(rng.randrange(400))) for seq in range(200)]
    stream = b"".join(encode_frame(*s) for s in sent)
    reader = FrameReader()
    got = []
    i = 0
    while i < len(stream):
        n = rng.randrange(1, 64)
        got += reader.feed(stream[i : i + n])
        i += n
    assert [(f.sequence, f.type, f.payload) for f in got] == sent
    assert reader.counters.frames == 200 and reader.counters.lost == 0


def test_noisy_stream_never_yields_a_corrupted_frame() -> None:
    rng = random.Random(9)
    sent = {seq: rng.randbytes(40 + rng.randrange(200)) for seq in range(3000)}
    noisy = bytearray()
    for seq, payload in sent.items():
        for b in encode_frame(seq, 1, payload):
            roll = rng.randrange(1000)
            if roll == 0:
                continue  # dropped
            noisy.append(b ^ (1 << rng.randrange(8)) if roll == 1 else b)
    reader = FrameReader()
    got = reader.feed(bytes(noisy))
    assert all(f.payload == sent[f.sequence] for f in got)
    c = reader.counters
    assert len(got) > 2000 and c.crc_errors + c.cobs_errors + c.length_errors > 0
    assert len(got) + c.lost == got[-1].sequence - got[0].sequence + 1


def test_truncated_oversized_and_garbage_are_counted() -> None:
    reader = FrameReader()
    wire = encode_frame(1, 2, b"\x5a" * 100)
    assert reader.feed(wire[:-10] + b"\x00") == []
    assert reader.feed(b"\x42" * 5000 + b"\x00") == []
    assert reader.counters.oversized == 1
    c = reader.counters
    assert c.crc_errors + c.length_errors + c.cobs_errors == 1
    assert [f.payload for f in reader.feed(encode_frame(2, 3, b"ok"))] == [b"ok"]
    rng = random.Random(1)
    garbage = bytes(0 if rng.randrange(64) == 0 else rng.randrange(1, 256) for _ in range(100_000))
    assert FrameReader().feed(garbage) == []


def test_bad_arguments_are_refused() -> None:
    encode_frame(0, 0, bytes(MAX_PAYLOAD))
    with pytest.raises(ValueError, match="at most"):
        encode_frame(0, 0, bytes(MAX_PAYLOAD + 1))
    with pytest.raises(ValueError, match="out of range"):
        encode_frame(1 << 16, 0, b"")
