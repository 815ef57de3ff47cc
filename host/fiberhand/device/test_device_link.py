"""The real host client against the x86 device process over TCP (fiberhand-fw-sim)."""

from __future__ import annotations

import hashlib
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from fiberhand.device import calibration_record
from fiberhand.device.calibration import seal, unsealed
from fiberhand.device.client import DeviceClient, DeviceError, session_frames
from fiberhand.device.simdevice import SimDevice
from fiberhand.firmware.replay import replay_raw_theta
from fiberhand.glove import load_glove
from fiberhand.handmodel import scale_hand
from fiberhand.recording import Session
from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb
from fiberhand.registration import build_tunnel_tables
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

GLOVE = load_glove()
TABLES = build_tunnel_tables(GLOVE, 3)
GLOVE_ID = "FH-L1-0007"
STATION_KEY = bytes(range(7, 39))


def sim_device(flash: Path, glove_id: str = GLOVE_ID, *extra: str) -> SimDevice:
    """fiberhand-fw-sim provisioned with its secret (derived from STATION_KEY)."""
    return SimDevice(flash, glove_id, STATION_KEY, *extra)


@pytest.fixture
def device(tmp_path: Path) -> Iterator[SimDevice]:
    d = sim_device(tmp_path / "flash.bin")
    yield d
    d.stop()


def record_for(session: Session, glove_id: str = GLOVE_ID) -> bytes:
    meta = session.metadata
    return calibration_record(glove_id, TABLES, scale_hand(meta.hand_length_mm,
                                                           meta.hand_breadth_mm),
                              GLOVE.hub.placement, meta.hand_length_mm, meta.hand_breadth_mm)


def firmware_theta(session: Session, frames: np.ndarray | None = None) -> np.ndarray:
    """fh_replay's raw theta for the session's frames (or the subsequence ``frames``)."""
    meta = session.metadata
    return replay_raw_theta(session, TABLES, scale_hand(meta.hand_length_mm,
                                                        meta.hand_breadth_mm),
                            GLOVE.hub.placement, frames)


def theta_of(poses: list[pb.PoseFrame]) -> np.ndarray:
    return np.array([list(p.theta) for p in poses], dtype=np.int64)


def test_info_calibration_restart_and_replay(tmp_path: Path, device: SimDevice) -> None:
    _, session = short_session(tmp_path / "s.mcap", ErrorModel(), 1.0, 21)
    record = record_for(session)
    with DeviceClient(device.url) as client:
        info = client.info()
        assert info.glove_id.rstrip(b"\x00") == GLOVE_ID.encode()
        with pytest.raises(DeviceError, match="no calibration"):
            client.read_calibration()
        seen: list[int] = []
        assert client.write_calibration(record, lambda n, total: seen.append(n),
                                        station_key=STATION_KEY) == 1
        assert seen[-1] == len(record)
        assert client.read_calibration() == record
    # A restarted device keeps the calibration (the flash file).
    device.stop()
    again = sim_device(tmp_path / "flash.bin")
    try:
        with DeviceClient(again.url) as client:
            assert client.read_calibration() == record
            poses = [client.inject(f) for f in session_frames(session)]
            counters = client.counters()
            # Streaming the same frames (type-4 frames, pipelined) gives the same poses.
            client.reset()
            streamed = list(client.stream(session_frames(session)))
    finally:
        again.stop()
    # The device's poses are the x86 firmware's (fh_replay) for the same inputs, bit for bit.
    want = firmware_theta(session)
    assert len(poses) == len(want) == counters.frames_solved
    np.testing.assert_array_equal(theta_of(poses), want)
    np.testing.assert_array_equal(theta_of(streamed), want)


def test_factory_lock_and_refusals_come_back_in_words(tmp_path: Path,
                                                      device: SimDevice) -> None:
    _, session = short_session(tmp_path / "s.mcap", ErrorModel(), 0.25, 21)
    record = record_for(session)
    with DeviceClient(device.url) as client:
        with pytest.raises(DeviceError, match="write-protected.*ERROR_LOCKED"):
            client.write_calibration(record)
        with pytest.raises(DeviceError, match="wrong station key.*ERROR_UNLOCK_FAILED"):
            client.write_calibration(record, station_key=bytes(32))
        other = calibration_record("FH-L1-9999", TABLES, scale_hand(190.0), GLOVE.hub.placement,
                                   190.0, 85.0)
        with pytest.raises(DeviceError, match="another glove.*ERROR_FOREIGN_GLOVE"):
            client.write_calibration(other, station_key=STATION_KEY)
        with pytest.raises(DeviceError, match="ERROR_NO_CALIBRATION"):
            client.inject(session_frames(session)[0])
        assert client.write_calibration(record, station_key=STATION_KEY) == 1
        # The user-level part (the wearer's hand) needs no unlock; the factory part does.
        user = calibration_record(GLOVE_ID, TABLES, scale_hand(201.0, 88.0), GLOVE.hub.placement,
                                  201.0, 88.0)
        assert client.write_calibration(user) == 2
        factory = calibration_record(GLOVE_ID, build_tunnel_tables(GLOVE, 2),
                                     scale_hand(201.0, 88.0), GLOVE.hub.placement, 201.0, 88.0)
        with pytest.raises(DeviceError, match="ERROR_LOCKED"):
            client.write_calibration(factory)
        assert client.read_calibration() == user
        bad = pb.DeviceWavelengthFrame(t_ns=0, present=31, shift_q8=[0] * 389,
                                       valid_bits=bytes(49))
        with pytest.raises(DeviceError, match="5 x 3 x 26 peaks.*ERROR_MALFORMED"):
            client.inject(bad)
        assert client.counters().unlock_failures == 1
    with pytest.raises(DeviceError, match="cannot open"):
        DeviceClient("socket://127.0.0.1:1", timeout_s=0.5)


class NoisyLink:
    """A TCP relay between host and device that damages bytes at ``rate``, half of them
    dropped and half with a bit flipped (host to device only when not ``both_ways``)."""

    def __init__(self, device_address: str, rate: float, seed: int, both_ways: bool = True) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
        self.target = device_address
        self.rate = rate
        self.both_ways = both_ways
        self.rng = np.random.default_rng(seed)
        self.dropped = self.flipped = 0
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        host, port = self.target.split(":")
        a, _ = self.server.accept()
        b = socket.create_connection((host, int(port)))
        for src, dst, noisy in ((a, b, True), (b, a, self.both_ways)):
            threading.Thread(target=self._pump, args=(src, dst, noisy), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, noisy: bool) -> None:
        try:
            self._relay(src, dst, noisy)
        except OSError:
            pass  # one side went away: the test is over
        finally:
            try:
                dst.shutdown(socket.SHUT_WR)  # the FIN goes on, so the device frees its port
            except OSError:
                pass

    def _relay(self, src: socket.socket, dst: socket.socket, noisy: bool) -> None:
        while data := src.recv(65536):
            buf = np.frombuffer(data, dtype=np.uint8).copy()
            u = self.rng.random(buf.size) if noisy else np.ones(buf.size)
            drop = u < self.rate / 2
            flip = (u >= self.rate / 2) & (u < self.rate)
            buf[flip] ^= (1 << self.rng.integers(0, 8, int(flip.sum()))).astype(np.uint8)
            self.dropped += int(drop.sum())
            self.flipped += int(flip.sum())
            dst.sendall(buf[~drop].tobytes())


def test_a_noisy_link_never_yields_a_corrupted_pose(tmp_path: Path,
                                                    device: SimDevice) -> None:
    """Bytes dropped or flipped at 1e-3 each way: every frame of a replay still comes
    back, bit for bit the firmware's. A stream (nothing resent) loses frames, counted,
    and every pose it yields is the firmware's for the frames the device got."""
    _, session = short_session(tmp_path / "s.mcap", ErrorModel(), 10.0, 23)
    with DeviceClient(device.url) as client:
        client.write_calibration(record_for(session), station_key=STATION_KEY)
    frames = session_frames(session)
    noisy = NoisyLink(device.address, 1e-3, seed=5)
    with DeviceClient(noisy.url, timeout_s=10.0, retry_after_s=0.1) as client:
        client.reset()
        poses = [client.inject(f) for f in frames]
        counters = client.counters()
        seen = client.counters_seen
        damaged = client.link_counters.crc_errors + client.link_counters.length_errors
    assert len(poses) == len(frames) > 500
    np.testing.assert_array_equal(theta_of(poses), firmware_theta(session))
    assert noisy.dropped > 100 and noisy.flipped > 100
    assert seen.retries > 0 and damaged > 0
    assert counters.link_crc_errors + counters.link_length_errors + counters.link_cobs_errors > 0
    assert counters.commands_repeated > 0  # lost replies answered from the cache

    upstream = NoisyLink(device.address, 1e-3, seed=6, both_ways=False)
    with DeviceClient(upstream.url, timeout_s=10.0, retry_after_s=0.1) as client:
        client.reset()
        streamed = list(client.stream(frames))
        assert client.counters_seen.stream_sent == len(frames)
    index = {int(f.t_ns): k for k, f in enumerate(frames)}
    got = np.array([index[int(p.t_ns)] for p in streamed])
    assert np.all(np.diff(got) > 0) and 0 < len(got) < len(frames)
    np.testing.assert_array_equal(theta_of(streamed), firmware_theta(session, got))


def test_cli_device_commands(tmp_path: Path, device: SimDevice,
                             capsys: pytest.CaptureFixture[str]) -> None:
    from fiberhand.cli import main

    calib = tmp_path / "calib.pb"
    calib.write_bytes(calibration_record(GLOVE_ID, TABLES, scale_hand(190.0), GLOVE.hub.placement,
                                         190.0, 85.0))
    key = tmp_path / "station.key"
    key.write_text(STATION_KEY.hex())
    port = ["device", "--port", device.url]
    assert main([*port, "info"]) == 0
    assert f"glove {GLOVE_ID} (right)" in capsys.readouterr().out
    assert main([*port, "--quiet", "write-calib", str(calib)]) == 2
    assert "pass --station-key" in capsys.readouterr().err
    assert main([*port, "--quiet", "write-calib", str(calib), "--station-key", str(key)]) == 0
    out = capsys.readouterr().out
    assert "sequence 1" in out and "verified" in out
    assert main([*port, "read-calib", str(tmp_path / "back.pb")]) == 0
    assert (tmp_path / "back.pb").read_bytes() == calib.read_bytes()
    assert main([*port, "verify", str(calib)]) == 0
    out = capsys.readouterr().out
    assert f"sha256 on both: {hashlib.sha256(calib.read_bytes()).hexdigest()}" in out
    assert "device: digest verified" in out
    assert main([*port, "info"]) == 0
    assert "calibration record digest: digest verified" in capsys.readouterr().out
    # Another good record: the device's digest differs from the file's.
    other = tmp_path / "other.pb"
    other.write_bytes(calibration_record(GLOVE_ID, TABLES, scale_hand(200.0),
                                         GLOVE.hub.placement, 200.0, 90.0))
    assert main([*port, "verify", str(other)]) == 2
    assert "verification failed: the device's calibration has sha256" in capsys.readouterr().err
    # A corrupted file: refused before the device is asked anything.
    bad = tmp_path / "bad.pb"
    bad.write_bytes(calib.read_bytes()[:-10] + bytes(10))
    for action in ("verify", "write-calib"):
        assert main([*port, action, str(bad)]) == 2
        err = capsys.readouterr().err
        assert f"{bad}: its digest does not match its bytes" in err
        assert err.count("\n") == 1
    short_session(tmp_path / "s.mcap", ErrorModel(), 0.5, 21)
    assert main([*port, "--quiet", "replay", str(tmp_path / "s.mcap"),
                 "--out", str(tmp_path / "replay.npz")]) == 0
    assert "replayed 30 frames" in capsys.readouterr().out
    assert main([*port, "reset"]) == 0
    assert main([*port, "--quiet", "stream", "--session", str(tmp_path / "s.mcap"),
                 "--out", str(tmp_path / "stream.npz")]) == 0
    assert "streamed 30 poses of 30 frames sent" in capsys.readouterr().out
    np.testing.assert_array_equal(np.load(tmp_path / "replay.npz")["theta"],
                                  np.load(tmp_path / "stream.npz")["theta"])
    assert main(["device", "--port", "socket://127.0.0.1:1", "--timeout", "0.5", "info"]) == 2
    assert "cannot open" in capsys.readouterr().err


def test_power_cut_during_a_calibration_write_keeps_old_or_new(tmp_path: Path) -> None:
    """The device process dies mid-write (--power-cut-after N) at offsets across the write."""
    old = calibration_record(GLOVE_ID, TABLES, scale_hand(180.0), GLOVE.hub.placement, 180.0, 80.0)
    new = calibration_record(GLOVE_ID, TABLES, scale_hand(200.0), GLOVE.hub.placement, 200.0, 90.0)
    flash = tmp_path / "flash.bin"
    first = sim_device(flash)
    try:
        with DeviceClient(first.url) as client:
            client.write_calibration(old, station_key=STATION_KEY)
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
        cutting = sim_device(flash, GLOVE_ID, "--power-cut-after", str(cut))
        try:
            with DeviceClient(cutting.url, timeout_s=2.0) as client:
                client.write_calibration(new)  # the wearer's hand: a user-level write
        except DeviceError:
            pass  # the supply dropped
        if cutting.proc.poll() is None:  # the budget outlasted the write: no cut
            cutting.stop()
        cutting.proc.wait(timeout=10)
        after = sim_device(flash)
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


def test_a_device_lost_mid_replay_keeps_the_poses_received(
        tmp_path: Path, device: SimDevice, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """The device process dies after 12 frames: the CLI saves those 12 poses and says so."""
    from fiberhand.cli import main

    _, session = short_session(tmp_path / "s.mcap", ErrorModel(), 0.5, 21)  # 30 frames
    with DeviceClient(device.url) as client:
        client.write_calibration(record_for(session), station_key=STATION_KEY)
    inject = DeviceClient.inject
    done = []

    def inject_then_die(self: DeviceClient, frame: object) -> object:
        pose = inject(self, frame)
        done.append(pose)
        if len(done) == 12:
            device.stop()  # the real process, killed: the link is lost
        return pose

    monkeypatch.setattr(DeviceClient, "inject", inject_then_die)
    out = tmp_path / "partial.npz"
    assert main(["device", "--port", device.url, "--quiet", "replay",
                 str(tmp_path / "s.mcap"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "after 12 of 30 frames" in err and f"the 12 poses received are in {out}" in err
    with np.load(out) as saved:
        assert saved["t_ns"].shape == (12,)
        np.testing.assert_array_equal(saved["t_ns"], [p.t_ns for p in done])


@pytest.mark.parametrize("args, message", [
    (["--listen", "127.0.0.1:abc"], "the port must be 0..65535"),
    (["--listen", "127.0.0.1:99999"], "the port must be 0..65535"),
    (["--listen", "127.0.0.1:0", "--power-cut-after", "abc"], "expected a byte count >= 0"),
    (["--listen", "127.0.0.1:0", "--power-cut-after", "-1"], "expected a byte count >= 0"),
])
def test_the_device_process_refuses_bad_arguments(tmp_path: Path, args: list[str],
                                                  message: str) -> None:
    import subprocess

    from fiberhand.firmware.replay import firmware_binary

    proc = subprocess.run([str(firmware_binary("fiberhand-fw-sim")), *args, "--flash",
                           str(tmp_path / "f.bin")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and message in proc.stderr and proc.stdout == ""
    shown = subprocess.run([str(firmware_binary("fiberhand-fw-sim")), "--help"],
                           capture_output=True, text=True, timeout=60)
    assert shown.returncode == 0 and shown.stdout.startswith("usage: fiberhand-fw-sim")


def test_info_and_log_say_the_calibration_state_its_writes_and_refusals(
        tmp_path: Path, device: SimDevice, capsys: pytest.CaptureFixture[str]) -> None:
    """`device info` before and after a write (the digest is hashlib's of the bytes
    written), a refused write in `device log` with its reason, and a restart's boot."""
    import hashlib

    from fiberhand.cli import main

    record = calibration_record(GLOVE_ID, TABLES, scale_hand(190.0), GLOVE.hub.placement,
                                190.0, 85.0)
    calib = tmp_path / "calib.pb"
    calib.write_bytes(record)
    corrupted = bytearray(unsealed(record))
    corrupted[len(record) // 2] ^= 0x01  # inside a tunnel table: its own CRC fails
    corrupted = bytearray(seal(bytes(corrupted)))  # ... behind a digest that holds
    bad = tmp_path / "bad.pb"
    bad.write_bytes(bytes(corrupted))
    key = tmp_path / "station.key"
    key.write_text(STATION_KEY.hex())
    port = ["device", "--port", device.url]
    assert main([*port, "info"]) == 0
    out = capsys.readouterr().out
    assert "calibration: none" in out and "boot 1 " in out
    assert main([*port, "--quiet", "write-calib", str(calib), "--station-key", str(key)]) == 0
    capsys.readouterr()
    # The host refuses it before sending anything; forced past that, the device does.
    assert main([*port, "--quiet", "write-calib", str(bad), "--no-verify"]) == 2
    assert f"{bad}: tunnel table 1 (index): tunnel table CRC mismatch" in capsys.readouterr().err
    with DeviceClient(device.url) as client, pytest.raises(
            DeviceError, match=r"tunnel table CRC mismatch \(ERROR_CALIBRATION_INVALID\)"):
        client.write_calibration(bytes(corrupted), check=False)
    assert main([*port, "info"]) == 0
    out = capsys.readouterr().out
    digest = hashlib.sha256(record).hexdigest()
    assert (f"calibration: loaded, sequence 1, {len(record)} bytes, sha256 {digest}"
            in out.splitlines())
    assert "factory part sha256 " in out

    assert main([*port, "log"]) == 0
    lines = capsys.readouterr().out.splitlines()
    events, summary = lines[:-1], lines[-1]
    assert len(events) == 4, lines
    assert [int(line.split()[0]) for line in events] == [1, 2, 3, 4]
    assert "boot: no calibration stored" in events[0]
    assert "unlocked" in events[1]
    assert "calibration written: factory part changed" in events[2]
    assert f"sequence 1, {len(record)} bytes, sha256 {digest[:32]}..." in events[2]
    bad_digest = hashlib.sha256(bytes(corrupted)).hexdigest()
    assert ("calibration refused (ERROR_CALIBRATION_INVALID): tunnel table CRC mismatch; "
            f"{len(record)} bytes, sha256 {bad_digest[:32]}...") in events[3]
    assert "events 1..4 in flash, kept across power cuts" in summary

    # A restart: the log goes on with the second boot, which found the calibration.
    device.stop()
    again = sim_device(device.flash)
    try:
        port = ["device", "--port", again.url]
        assert main([*port, "log", "--from", "4"]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert len(lines) == 3
        assert lines[0].split()[0] == "4"
        assert lines[1].split()[:3] == ["5", "boot", "2"]
        assert (f"boot: calibration loaded (digest verified); sequence 1, {len(record)} bytes"
                in lines[1])
        assert main([*port, "info"]) == 0
        assert "boot 2 " in capsys.readouterr().out
    finally:
        again.stop()


def test_a_power_cut_while_an_event_is_appended_loses_at_most_that_event(
        tmp_path: Path) -> None:
    """The device process dies (--power-cut-after N) at every byte of the reset
    event's 48-byte record: after a restart the log reads back whole, in order,
    with the reset only when all of it was written."""
    flash = tmp_path / "flash.bin"
    first = sim_device(flash)
    try:
        with DeviceClient(first.url) as client:
            client.write_calibration(record_for_hand(180.0), station_key=STATION_KEY)
            before, _ = client.log()
    finally:
        first.stop()
    image = flash.read_bytes()
    kinds_before = [e.kind for e in before] + [pb.EVENT_BOOT]  # the cutting run's boot
    with_reset = 0
    for cut in range(0, 49):
        flash.write_bytes(image)
        cutting = sim_device(flash, GLOVE_ID, "--power-cut-after", str(cut))
        try:
            with DeviceClient(cutting.url, timeout_s=2.0) as client:
                client.reset()
        except DeviceError:
            pass  # the supply dropped
        if cutting.proc.poll() is None:
            cutting.stop()
        assert cutting.proc.wait(timeout=10) == (3 if cut < 48 else -9), f"cut after {cut}"
        after = sim_device(flash)
        try:
            with DeviceClient(after.url) as client:
                events, log = client.log()
        finally:
            after.stop()
        kinds = [e.kind for e in events]
        # Every event whole and in order: the boots, the write, maybe the reset, this boot.
        assert [e.sequence for e in events] == list(range(1, len(events) + 1)), f"cut {cut}"
        assert kinds[:len(kinds_before)] == kinds_before, f"cut after {cut}"
        tail = kinds[len(kinds_before):]
        assert tail in ([pb.EVENT_BOOT], [pb.EVENT_RESET, pb.EVENT_BOOT]), f"cut after {cut}"
        if tail[0] == pb.EVENT_RESET:
            with_reset += 1
            # A record is whole when the bytes not yet written were erased-flash 0xFF anyway.
            assert cut >= 44, f"cut after {cut}: a reset that was not written"
        assert log.next_sequence == len(events) + 1
    assert with_reset >= 1


def record_for_hand(length_mm: float) -> bytes:
    return calibration_record(GLOVE_ID, TABLES, scale_hand(length_mm), GLOVE.hub.placement,
                              length_mm, 85.0)


def test_every_firmware_program_says_its_version_and_build(tmp_path: Path,
                                                          device: SimDevice) -> None:
    """--version of fiberhand-fw-sim, fh_replay and fh_bench: the project version in
    firmware/CMakeLists.txt and one build id, which `device info` reports too."""
    import re
    import subprocess

    from fiberhand.firmware.replay import REPO, firmware_binary

    cmake = (REPO / "firmware" / "CMakeLists.txt").read_text()
    found = re.search(r"project\(fiberhand_firmware VERSION (\S+)", cmake)
    assert found is not None
    version = found.group(1)
    lines = {}
    for name in ("fiberhand-fw-sim", "fh_replay", "fh_bench"):
        proc = subprocess.run([str(firmware_binary(name)), "--version"], capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 0, name
        got = re.fullmatch(rf"{re.escape(name)} (\S+) \((\S+)\)\n", proc.stdout)
        assert got is not None, proc.stdout
        lines[name] = got.groups()
    assert len(set(lines.values())) == 1, lines
    assert lines["fh_replay"][0] == version
    build = lines["fh_replay"][1]
    with DeviceClient(device.url) as client:
        info = client.info()
    assert (info.firmware_version, info.build_id) == (version, build)


def test_a_flash_image_from_before_the_event_log_is_extended_and_keeps_its_calibration(
        tmp_path: Path) -> None:
    """A 48 KiB image (the two calibration slots, as firmware 0.1.0 wrote it): the device
    extends it with erased log sectors, keeps the calibration and starts its log."""
    flash = tmp_path / "flash.bin"
    record = record_for_hand(185.0)
    first = sim_device(flash)
    try:
        with DeviceClient(first.url) as client:
            client.write_calibration(record, station_key=STATION_KEY)
    finally:
        first.stop()
    slots = 2 * 6 * 4096
    flash.write_bytes(flash.read_bytes()[:slots])  # the old layout: no log sectors
    again = sim_device(flash)
    try:
        with DeviceClient(again.url) as client:
            assert client.read_calibration() == record
            events, log = client.log()
    finally:
        again.stop()
    assert flash.stat().st_size == slots + 4 * 4096
    assert [e.kind for e in events] == [pb.EVENT_BOOT] and events[0].boot == 1
    assert events[0].calibration_state == pb.CALIBRATION_STATE_LOADED
    assert log.first_sequence == 1 and log.next_sequence == 2 and log.persistent


def test_corrupted_records_forced_past_the_host_are_refused_by_the_device(
        tmp_path: Path, device: SimDevice) -> None:
    """The host's check off (DeviceClient.write_calibration(check=False)): single-bit
    flips (the issue's bone flip, every bit of the digest's tag and length, bytes across
    the record and its digest) and truncations reach the device, which refuses each with
    ERROR_INTEGRITY and its reason, logs it, and keeps the record it had. (Every flip and
    every truncation is refused by the host in test_calibration.py, and by the device's
    check in firmware/tests/test_device.cpp.)"""
    from fiberhand.device.calibration import factory_sha256
    from fiberhand.device.test_calibration import bone_flip

    record = calibration_record(GLOVE_ID, TABLES, scale_hand(190.0), GLOVE.hub.placement,
                                190.0, 85.0)
    n = len(record)
    at, bit = bone_flip(record)
    flips = [(at, bit)] + [(i, b) for i in (n - 34, n - 33) for b in range(8)]
    flips += [(i, i % 8) for i in range(0, n, n // 24)] + [(n - 32, 0), (n - 1, 7)]
    cuts = [1, n // 2, n - 35, n - 34, n - 33, n - 1]
    with DeviceClient(device.url) as client:
        assert client.write_calibration(record, station_key=STATION_KEY) == 1
        info = client.info()
        assert info.calibration_integrity == pb.CALIBRATION_INTEGRITY_VERIFIED
        assert bytes(info.factory_sha256) == factory_sha256(pb.CalibrationRecord.FromString(
            record))
        _, page = client.log()
        first = page.next_sequence
        for i, b in flips:
            bad = bytearray(record)
            bad[i] ^= 1 << b
            words = ("no digest" if n - 34 <= i < n - 32
                     else "record digest does not match its bytes")
            with pytest.raises(DeviceError, match=f"{words}.*ERROR_INTEGRITY"):
                client.write_calibration(bytes(bad), check=False)
        for k in cuts:
            with pytest.raises(DeviceError, match="ERROR_INTEGRITY"):
                client.write_calibration(record[:k], check=False)
        events, _ = client.log(first)
        assert len(events) == len(flips) + len(cuts)
        assert all(e.kind == pb.EVENT_CALIBRATION_REFUSED and e.error == pb.ERROR_INTEGRITY
                   and e.message for e in events)
        assert client.info().calibration_sequence == 1
        assert client.read_calibration() == record
