"""The MCU image on QEMU's mps2-an386 driven by the real host client over its UART
(a TCP socket): calibration across a restart, a replayed session bit for bit the x86
firmware's, and a power cut in the middle of a calibration write."""

from __future__ import annotations

import hashlib
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fiberhand.cli import main as cli_main
from fiberhand.device import calibration_record
from fiberhand.device.client import DeviceClient, DeviceError, session_frames
from fiberhand.device.unlock import device_secret
from fiberhand.firmware.replay import replay_raw_theta
from fiberhand.glove import load_glove
from fiberhand.handmodel import scale_hand
from fiberhand.recording import Session
from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb
from fiberhand.registration import build_tunnel_tables
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

from .qemu import Board

pytestmark = pytest.mark.qemu

SLOT_BYTES = 6 * 4096
GLOVE = load_glove()
TABLES = build_tunnel_tables(GLOVE, 3)
GLOVE_ID = "FH-L1-0007"
STATION_KEY = bytes(range(7, 39))


def record_for(session: Session) -> bytes:
    meta = session.metadata
    return calibration_record(GLOVE_ID, TABLES, scale_hand(meta.hand_length_mm,
                                                           meta.hand_breadth_mm),
                              GLOVE.hub.placement, meta.hand_length_mm, meta.hand_breadth_mm)


def firmware_theta(session: Session) -> np.ndarray:
    """fh_replay's raw theta for the same inputs: the bit-for-bit oracle."""
    meta = session.metadata
    return replay_raw_theta(session, TABLES, scale_hand(meta.hand_length_mm,
                                                        meta.hand_breadth_mm),
                            GLOVE.hub.placement)


def theta_of(poses: list[pb.PoseFrame]) -> np.ndarray:
    return np.array([list(p.theta) for p in poses], dtype=np.int64)


def board(flash: Path, *extra: str) -> Board:
    secret = flash.with_suffix(".secret")
    secret.write_text(device_secret(STATION_KEY, GLOVE_ID.encode()).hex() + "\n")
    return Board(["--flash", str(flash), "--glove-id", GLOVE_ID, "--secret-file", str(secret),
                  *extra])


@pytest.fixture
def flash(tmp_path: Path) -> Iterator[Path]:
    yield tmp_path / "flash.bin"


def test_cli_info_calibration_across_a_restart_and_a_replay(tmp_path: Path, flash: Path,
                                                            capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    _, session = short_session(tmp_path / "s.mcap", ErrorModel(), 10.5, 21)
    record = record_for(session)
    calib = tmp_path / "calib.pb"
    calib.write_bytes(record)
    key = tmp_path / "station.key"
    key.write_text(STATION_KEY.hex())
    first = board(flash)
    try:
        port = ["device", "--port", first.url, "--timeout", "20"]
        assert cli_main([*port, "info"]) == 0
        out = capsys.readouterr().out
        assert f"glove {GLOVE_ID} (right)" in out and "mps2-an386" in out
        assert cli_main([*port, "--quiet", "write-calib", str(calib), "--station-key",
                         str(key)]) == 0
        assert "verified" in capsys.readouterr().out
    finally:
        first.kill()
    # A restarted board keeps the calibration (the flash file behind semihosting).
    again = board(flash)
    try:
        port = ["device", "--port", again.url, "--timeout", "20"]
        assert cli_main([*port, "read-calib", str(tmp_path / "back.pb")]) == 0
        assert (tmp_path / "back.pb").read_bytes() == record
        assert cli_main([*port, "info"]) == 0
        out = capsys.readouterr().out
        assert (f"calibration: loaded, sequence 1, {len(record)} bytes, sha256 "
                f"{hashlib.sha256(record).hexdigest()}") in out and "boot 2 " in out
        # The board's event log survived the restart: boot, unlock, the write, this boot.
        assert cli_main([*port, "log"]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert [line.split()[0] for line in lines[:-1]] == ["1", "2", "3", "4"], lines
        assert "calibration written" in lines[2] and "boot: calibration loaded" in lines[3]
        with DeviceClient(again.url, timeout_s=20.0) as client:
            frames = session_frames(session)
            assert len(frames) >= 600
            poses = [client.inject(f) for f in frames]
            counters = client.counters()
    finally:
        again.kill()
    # The MCU's poses are the x86 firmware's (fh_replay) for the same inputs, bit for bit.
    want = firmware_theta(session)
    assert len(poses) == len(want) == counters.frames_solved
    np.testing.assert_array_equal(theta_of(poses), want)


def write_old(flash: Path) -> tuple[bytes, bytes, bytes]:
    old = calibration_record(GLOVE_ID, TABLES, scale_hand(180.0), GLOVE.hub.placement,
                             180.0, 80.0)
    new = calibration_record(GLOVE_ID, TABLES, scale_hand(200.0), GLOVE.hub.placement,
                             200.0, 90.0)
    first = board(flash)
    try:
        with DeviceClient(first.url, timeout_s=20.0) as client:
            client.write_calibration(old, station_key=STATION_KEY)
    finally:
        first.kill()
    return old, new, flash.read_bytes()


def read_back(flash: Path) -> bytes:
    after = board(flash)
    try:
        with DeviceClient(after.url, timeout_s=20.0) as client:
            return client.read_calibration()
    finally:
        after.kill()


def test_power_cut_at_byte_offsets_keeps_old_or_new(flash: Path) -> None:
    """The board stops dead (--power-cut-after N: QEMU exits, code 3) at offsets across
    the write: erase of the 24 KiB slot, 40-byte header, padded record, commit marker."""
    old, new, image = write_old(flash)
    total = SLOT_BYTES + 40 + (len(new) + 3) // 4 * 4 + 4
    offsets = [0, SLOT_BYTES // 2, SLOT_BYTES + 20, SLOT_BYTES + 40 + len(new) // 2,
               total - 4, total - 1, total]
    for cut in offsets:
        flash.write_bytes(image)
        cutting = board(flash, "--power-cut-after", str(cut))
        try:
            with DeviceClient(cutting.url, timeout_s=5.0) as client:
                client.write_calibration(new)  # the wearer's hand: no unlock needed
        except DeviceError:
            pass  # the supply dropped
        finally:
            if cut < total:
                assert cutting.wait(30) == 3, f"cut after {cut}: the board did not stop"
            cutting.kill()
        now = read_back(flash)
        assert now == (new if cut == total else old), f"cut after {cut} byte operations"


def test_killing_qemu_in_the_middle_of_a_write_keeps_old_or_new(flash: Path) -> None:
    """SIGKILL to QEMU as soon as the write has changed the flash file: a real power cut
    at whatever byte the board was at."""
    old, new, image = write_old(flash)
    cutting = board(flash)
    errors: list[BaseException] = []

    def write() -> None:
        try:
            with DeviceClient(cutting.url, timeout_s=5.0) as client:
                client.write_calibration(new)
        except (DeviceError, OSError) as e:
            errors.append(e)

    writer = threading.Thread(target=write, daemon=True)
    writer.start()
    deadline = time.monotonic() + 60
    # The calibration slots only: the board's boot event changes the log's sectors first.
    slots = 2 * SLOT_BYTES
    while flash.read_bytes()[:slots] == image[:slots] and time.monotonic() < deadline:
        time.sleep(0.001)
    cutting.kill()
    writer.join(timeout=30)
    assert flash.read_bytes()[:slots] != image[:slots], "the write never reached the flash"
    assert read_back(flash) in (old, new)
