"""Encode -> python-can virtual bus -> decode, against cantools' own decoding and
the firmware's fixed-point definitions; and every way a message can go wrong."""

from __future__ import annotations

import binascii
import threading
from collections.abc import Iterator

import can
import cantools
import numpy as np
import pytest
from numpy.typing import NDArray

from fiberhand.canbridge.bridge import BridgeCounters, publish
from fiberhand.canbridge.codec import CanPose, PoseDecoder, PoseEncoder
from fiberhand.canbridge.layout import DBC_PATH, DEFAULT_BASE_ID, MESSAGES
from fiberhand.firmware.replay import DIGIT_STATUS
from fiberhand.handmodel import LANDMARK_NAMES, PARAMETER_NAMES
from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb

N = len(MESSAGES)
FloatArray = NDArray[np.float64]
INT32 = (-(2**31), 2**31 - 1)


def random_pose(rng: np.random.Generator, t_ns: int) -> pb.PoseFrame:
    theta = rng.integers(*INT32, 28, endpoint=True)
    landmarks = rng.integers(*INT32, 63, endpoint=True)
    theta[:4] = [INT32[0], INT32[1], 2**31 - 2048, 2048]  # the extremes and a rounding tie
    landmarks[:2] = INT32
    return pb.PoseFrame(
        t_ns=t_ns, solved=bool(rng.integers(2)), converged=bool(rng.integers(2)),
        iterations=int(rng.integers(0, 256)), status=rng.integers(0, 5, 5).tolist(),
        detail=rng.integers(0, 256, 5).tolist(),
        start_index=rng.integers(-(2**15), 2**15, 5).tolist(),
        digit_rms_q16=rng.integers(0, 2**31, 5).tolist(), theta=theta.tolist(),
        landmarks_q16=landmarks.tolist(), pipeline_us=int(rng.integers(0, 2**32)))


def frames(count: int, seed: int = 0) -> list[pb.PoseFrame]:
    rng = np.random.default_rng(seed)
    return [random_pose(rng, 1_000_000_000 + k * 16_666_667) for k in range(count)]


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    tx = can.Bus(interface="virtual", channel="fh-test", fd=True)
    rx = can.Bus(interface="virtual", channel="fh-test", fd=True)
    yield tx, rx
    tx.shutdown()
    rx.shutdown()


def check_pose(got: CanPose, sent: pb.PoseFrame) -> None:
    """The consumer's values are the device's within the DBC's stated resolution."""
    assert got.t_ns == sent.t_ns
    assert (got.solved, got.converged, got.iterations) == (sent.solved, sent.converged,
                                                          sent.iterations)
    assert got.status == tuple(DIGIT_STATUS[s] for s in sent.status)
    assert got.detail == tuple(sent.detail)
    assert got.start_index == tuple(sent.start_index)
    assert got.pipeline_us == sent.pipeline_us
    # Q3.28 rad carried at 2^-16 rad, Q15.16 mm at 2^-6 mm (a 20- and a 22-bit
    # signal): half a step at most, a whole one in the top half step of the range.
    theta = np.array(sent.theta, dtype=np.float64)
    exact = np.concatenate([theta[:3] / 2**28, theta[3:6] / 2**16, theta[6:] / 2**28])
    step = np.array([2.0**-16] * 3 + [2.0**-6] * 3 + [2.0**-16] * 22)
    assert_within(got.theta, exact, step, np.array([8.0] * 3 + [32768.0] * 3 + [8.0] * 22))
    lm = np.array(sent.landmarks_q16, dtype=np.float64).reshape(21, 3) / 2**16
    assert_within(got.landmarks_mm, lm, 2.0**-6, 32768.0)
    rms = np.array(sent.digit_rms_q16, dtype=np.float64) / 2**16
    assert_within(got.digit_rms_mm, rms, 2.0**-6, 32768.0)


def assert_within(got: FloatArray, exact: FloatArray, step: float | FloatArray,
                  top: float | FloatArray) -> None:
    error = np.abs(got - exact)
    edge = exact > np.asarray(top) - np.asarray(step)  # above the maximum: clamped
    assert np.all(error <= np.where(edge, np.asarray(step), np.asarray(step) / 2))
    assert np.all(got / step == np.round(got / step))  # on the signal's grid


def test_round_trip_over_the_virtual_bus(buses: tuple[can.BusABC, can.BusABC]) -> None:
    tx, rx = buses
    sent = frames(40)
    counters = publish(sent, tx, PoseEncoder())
    assert (counters.frames_published, counters.messages_sent) == (40, 40 * N)
    assert counters.send_errors == 0
    db = cantools.database.load_file(str(DBC_PATH))
    assert isinstance(db, cantools.database.can.Database)
    decoder = PoseDecoder()
    poses: list[CanPose] = []
    for _ in range(40 * N):
        msg = rx.recv(timeout=1.0)
        assert msg is not None and msg.is_fd and msg.bitrate_switch and len(msg.data) == 64
        k = msg.arbitration_id - DEFAULT_BASE_ID
        # The E2E CRC by its definition (binascii's CRC-CCITT, init 0xFFFF), not cantools'.
        definition = db.get_message_by_frame_id(msg.arbitration_id)
        assert definition.dbc is not None
        data_id = int(definition.dbc.attributes["FH_E2EDataID"].value)
        crc = binascii.crc_hqx(bytes(msg.data[2:]) + data_id.to_bytes(2, "little"), 0xFFFF)
        assert int.from_bytes(msg.data[:2], "little") == crc
        # cantools' own decoding of the bytes is what the decoder hands out.
        theirs = definition.decode(bytes(msg.data), decode_choices=False)
        assert isinstance(theirs, dict)
        assert theirs["E2E_Counter"] == (len(poses)) % 256
        pose = decoder.feed(msg)
        if k < N - 1:
            assert pose is None
            continue
        assert pose is not None
        poses.append(pose)
        expected = dict(zip(PARAMETER_NAMES, pose.theta, strict=True))
        expected.update({f"{n}_{a}": pose.landmarks_mm[i, j] for i, n in enumerate(LANDMARK_NAMES)
                         for j, a in enumerate("xyz")})
        for name, value in theirs.items():
            if name in expected:
                assert value == expected[name], name
    assert len(poses) == 40
    for got, want in zip(poses, sent, strict=True):
        check_pose(got, want)
    assert decoder.counters.frames == 40 and not decoder.counters.problems()


def encoded(count: int, encoder: PoseEncoder | None = None,
            seed: int = 0) -> list[list[can.Message]]:
    encoder = encoder or PoseEncoder()
    return [encoder.encode(p) for p in frames(count, seed)]


def feed(decoder: PoseDecoder, messages: list[can.Message]) -> list[CanPose]:
    return [p for p in (decoder.feed(m) for m in messages) if p is not None]


def flipped(msg: can.Message, bit: int) -> can.Message:
    data = bytearray(msg.data)
    data[bit // 8] ^= 1 << (bit % 8)
    return fd_message(msg.arbitration_id, bytes(data))


def fd_message(frame_id: int, data: bytes | bytearray) -> can.Message:
    return can.Message(arbitration_id=frame_id, is_extended_id=False, is_fd=True, data=data)


def test_every_single_bit_flip_is_caught() -> None:
    one = encoded(1)[0]
    for j, msg in enumerate(one):
        for bit in range(8 * 64):
            decoder = PoseDecoder()
            damaged = [*one[:j], flipped(msg, bit), *one[j + 1 :]]
            assert feed(decoder, damaged) == []
            assert decoder.counters.crc_errors == 1


def test_a_message_under_another_id_fails_its_crc() -> None:
    one = encoded(1)[0]
    decoder = PoseDecoder()
    swapped = fd_message(one[2].arbitration_id, one[3].data)
    assert feed(decoder, [*one[:2], swapped, *one[3:]]) == []
    assert decoder.counters.crc_errors == 1


def test_lost_and_incomplete_frames_are_counted() -> None:
    batch = encoded(5)
    decoder = PoseDecoder()
    stream = [*batch[0], *batch[1][:2], *batch[1][3:], *batch[3], *batch[4]]  # frame 2 never
    poses = feed(decoder, stream)
    assert [p.counter for p in poses] == [0, 3, 4]
    assert [p.lost_before for p in poses] == [0, 2, 0]
    c = decoder.counters
    assert (c.lost_frames, c.incomplete, c.frames) == (2, 1, 3)


def test_reordering_within_a_frame_is_fine_across_frames_it_is_caught() -> None:
    batch = encoded(3)
    decoder = PoseDecoder()
    poses = feed(decoder, [*batch[0][::-1], *batch[1][:4], *batch[2], batch[1][4]])
    assert [p.counter for p in poses] == [0, 2]
    c = decoder.counters
    assert (c.incomplete, c.lost_frames, c.stale) == (1, 1, 1)  # the late message is stale


def test_repeated_and_stale_frames_are_refused() -> None:
    batch = encoded(4)
    decoder = PoseDecoder()
    poses = feed(decoder, [*batch[0], *batch[1], *batch[1], *batch[0], *batch[2]])
    assert [p.counter for p in poses] == [0, 1, 2]
    c = decoder.counters
    assert (c.repeated, c.stale, c.lost_frames) == (N, N, 0)
    # A duplicated message inside one frame.
    assert feed(decoder, [batch[3][0], batch[3][0]]) == []
    assert decoder.counters.duplicates == 1


def test_a_restarted_sender_is_followed_after_two_frames() -> None:
    first = encoded(60)
    decoder = PoseDecoder()
    assert len(feed(decoder, [m for f in first for m in f])) == 60
    again = encoded(3, seed=1)  # a new encoder: counter 0 again, behind 59
    poses = feed(decoder, [m for f in again for m in f])
    assert [p.counter for p in poses] == [1, 2]
    c = decoder.counters
    assert (c.resyncs, c.stale, c.time_backwards) == (1, 2 * N, 1)  # its clock restarted too


def test_wrong_length_other_ids_and_extended_ids() -> None:
    one = encoded(1)[0]
    decoder = PoseDecoder()
    short = fd_message(one[0].arbitration_id, one[0].data[:48])
    other = fd_message(0x123, b"\x01\x02")
    assert feed(decoder, [short, other]) == []
    assert (decoder.counters.length_errors, decoder.counters.foreign) == (1, 1)
    ext = PoseEncoder(base_id=0x18FF0000, extended=True)
    messages = ext.encode(frames(1)[0])
    assert all(m.is_extended_id and m.arbitration_id >= 0x18FF0000 for m in messages)
    assert feed(decoder, messages) == [] and decoder.counters.foreign == 1 + N
    assert len(feed(PoseDecoder(0x18FF0000, extended=True), messages)) == 1
    with pytest.raises(ValueError, match="does not leave room"):
        PoseEncoder(base_id=0x7FE)


def test_malformed_pose_frames_are_refused_in_words(buses: tuple[can.BusABC, can.BusABC]) -> None:
    good = frames(1)[0]
    bad = pb.PoseFrame()
    bad.CopyFrom(good)
    del bad.theta[-1]
    with pytest.raises(ValueError, match="theta has 27 values, expected 28"):
        PoseEncoder().encode(bad)
    unknown = pb.PoseFrame()
    unknown.CopyFrom(good)
    unknown.status[0] = 7
    with pytest.raises(ValueError, match="unknown DigitStatus"):
        PoseEncoder().encode(unknown)
    tx, _ = buses
    counters = publish([good, bad, good], tx, PoseEncoder())
    assert (counters.frames_published, counters.malformed) == (2, 1)


def test_bridge_counts_send_errors_and_stops_when_asked(
        buses: tuple[can.BusABC, can.BusABC]) -> None:
    tx, rx = buses
    stop = threading.Event()

    def progress(c: BridgeCounters) -> None:
        if c.frames_in == 3:
            stop.set()

    counters = publish(frames(10), tx, PoseEncoder(), stop=stop, progress=progress)
    assert (counters.frames_in, counters.frames_published) == (3, 3)
    closed = can.Bus(interface="virtual", channel="fh-closed", fd=True)
    closed.shutdown()
    counters = publish(frames(2), closed, PoseEncoder())
    assert (counters.send_errors, counters.frames_published, counters.messages_sent) == (2, 0, 0)
    assert "closed" in counters.last_error
