"""The real host client against the x86 device process over TCP (fiberhand-fw-sim)."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from fiberhand.device import calibration_record
from fiberhand.device.client import DeviceClient, DeviceError, session_frames
from fiberhand.firmware import replay_session
from fiberhand.firmware.replay import firmware_binary
from fiberhand.glove import load_glove
from fiberhand.handmodel import scale_hand
from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb
from fiberhand.registration import build_tunnel_tables
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

GLOVE = load_glove()
TABLES = build_tunnel_tables(GLOVE, 3)
GLOVE_ID = "FH-L1-0007"


class DeviceProcess:
    def __init__(self, flash: Path, glove_id: str = GLOVE_ID) -> None:
        self.proc = subprocess.Popen(
            [str(firmware_binary("fiberhand-fw-sim")), "--listen", "127.0.0.1:0", "--flash", str(flash), "--glove-id", glove_id],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        assert line.startswith("listening on "), line
        self.url = "socket://" + line.split()[-1]

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)


@pytest.fixture
def device(tmp_path: Path) -> Iterator[DeviceProcess]:
    d = DeviceProcess(tmp_path / "flash.bin")
    yield d
    d.stop()


def test_info_calibration_restart_and_replay(tmp_path: Path, device: DeviceProcess) -> None:
    _, session = short_session(tmp_path / "s.mcap", ErrorModel(), 1.0, 21)
    meta = session.metadata
    shape = scale_hand(meta.hand_length_mm, meta.hand_breadth_mm)
    record = calibration_record(GLOVE_ID, TABLES, shape, GLOVE.hub.placement,
                                meta.hand_length_mm, meta.hand_breadth_mm)
    with DeviceClient(device.url) as client:
        info = client.info()
        assert info.glove_id.rstrip(b"\x00") == GLOVE_ID.encode()
        with pytest.raises(DeviceError, match="no calibration"):
            client.read_calibration()
        seen: list[int] = []
        assert client.write_calibration(record, lambda n, total: seen.append(n)) == 1
        assert seen[-1] == len(record)
        assert client.read_calibration() == record
    # A restarted device keeps the calibration (the flash file).
    device.stop()
    again = DeviceProcess(tmp_path / "flash.bin")
    try:
        with DeviceClient(again.url) as client:
            assert client.read_calibration() == record
            poses = [client.inject(f) for f in session_frames(session)]
            counters = client.counters()
    finally:
        again.stop()
    # The device's poses are the x86 firmware's (fh_replay) for the same inputs, bit for bit.
    fw = replay_session(session, TABLES, shape, GLOVE.hub.placement)
    theta = np.array([list(p.theta) for p in poses], dtype=np.int64)
    assert len(poses) == fw.t_ns.size == counters.frames_solved
    np.testing.assert_array_equal(theta[:, 6:] / 2.0**28, fw.theta[:, 6:])
    np.testing.assert_array_equal(theta[:, 3:6] / 2.0**16, fw.theta[:, 3:6])


def test_refusals_come_back_in_words(tmp_path: Path, device: DeviceProcess) -> None:
    with DeviceClient(device.url) as client:
        other = calibration_record("FH-L1-9999", TABLES, scale_hand(190.0), GLOVE.hub.placement,
                                   190.0, 85.0)
        with pytest.raises(DeviceError, match="another glove.*ERROR_FOREIGN_GLOVE"):
            client.write_calibration(other)
        with pytest.raises(DeviceError, match="ERROR_NO_CALIBRATION"):
            client.inject(session_frames_stub())
    with pytest.raises(DeviceError, match="cannot open"):
        DeviceClient("socket://127.0.0.1:1", timeout_s=0.5)


def session_frames_stub() -> pb.DeviceWavelengthFrame:

    return pb.DeviceWavelengthFrame(t_ns=0, present=31, wavelengths_q8=[0] * 390,
                                    valid=bytes(390))


def test_cli_device_commands(tmp_path: Path, device: DeviceProcess,
                             capsys: pytest.CaptureFixture[str]) -> None:
    from fiberhand.cli import main

    calib = tmp_path / "calib.pb"
    calib.write_bytes(calibration_record(GLOVE_ID, TABLES, scale_hand(190.0), GLOVE.hub.placement,
                                         190.0, 85.0))
    assert main(["device", "--port", device.url, "info"]) == 0
    assert f"glove {GLOVE_ID} (right)" in capsys.readouterr().out
    assert main(["device", "--port", device.url, "--quiet", "write-calib", str(calib)]) == 0
    out = capsys.readouterr().out
    assert "sequence 1" in out and "verified" in out
    assert main(["device", "--port", device.url, "read-calib", str(tmp_path / "back.pb")]) == 0
    assert (tmp_path / "back.pb").read_bytes() == calib.read_bytes()
    other = tmp_path / "other.pb"
    other.write_bytes(calib.read_bytes()[:-10] + bytes(10))
    assert main(["device", "--port", device.url, "verify", str(other)]) == 2
    assert "verification failed" in capsys.readouterr().err
    assert main(["device", "--port", "socket://127.0.0.1:1", "--timeout", "0.5", "info"]) == 2
    assert "cannot open" in capsys.readouterr().err


def test_power_cut_during_a_calibration_write_keeps_old_or_new(tmp_path: Path) -> None:
    """The device process dies mid-write (--power-cut-after N) at offsets across the write."""
    old = calibration_record(GLOVE_ID, TABLES, scale_hand(180.0), GLOVE.hub.placement, 180.0, 80.0)
    new = calibration_record(GLOVE_ID, TABLES, scale_hand(200.0), GLOVE.hub.placement, 200.0, 90.0)
    flash = tmp_path / "flash.bin"
    first = DeviceProcess(flash)
    try:
        with DeviceClient(first.url) as client:
            client.write_calibration(old)
    finally:
        first.stop()
    image = flash.read_bytes()
    # Byte operations of the write (store layout): erase the 24 KiB slot, then the
    # 40-byte header, the padded record and the 4-byte commit marker.
    total = 6 * 4096 + 40 + (len(new) + 3) // 4 * 4 + 4
    offsets = sorted({*range(0, total, total // 24), total - 5, total - 4, total - 1, total})
    outcomes = {"old": 0, "new": 0}
    for cut in offsets:
        flash.write_bytes(image)
        cutting = subprocess.Popen(
            [str(firmware_binary("fiberhand-fw-sim")), "--listen", "127.0.0.1:0", "--flash", str(flash), "--glove-id", GLOVE_ID,
             "--power-cut-after", str(cut)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        assert cutting.stdout is not None
        url = "socket://" + cutting.stdout.readline().split()[-1]
        try:
            with DeviceClient(url, timeout_s=5.0) as client:
                client.write_calibration(new)
        except DeviceError:
            pass  # the supply dropped
        if cutting.poll() is None:  # the budget outlasted the write: no cut
            cutting.kill()
        cutting.wait(timeout=10)
        after = DeviceProcess(flash)
        try:
            with DeviceClient(after.url) as client:
                now = client.read_calibration()
        finally:
            after.stop()
        assert now in (old, new), f"cut after {cut} byte operations"
        outcomes["old" if now == old else "new"] += 1
        if cut < total:
            assert now == old, f"cut after {cut}: the write committed early"
    assert outcomes["new"] >= 1 and outcomes["old"] >= len(offsets) - 2
