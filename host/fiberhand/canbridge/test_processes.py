"""`fiberhand can-bridge` and `fiberhand can-monitor` as separate processes on
python-can's udp_multicast bus, fed by the x86 device (fiberhand-fw-sim)
replaying a simulated session.

Everything runs inside a network namespace of its own (``unshare -n``, root):
its loopback is brought up with a multicast route, so no packet can reach
the machine's real network. The oracle is fh_replay's output for the same
session (bit for bit the device's, test_device_link.py), through the DBC's
stated resolution.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from fiberhand.device import calibration_record
from fiberhand.device.unlock import device_secret
from fiberhand.firmware import DIGIT_STATUS, replay_session
from fiberhand.firmware.replay import firmware_binary
from fiberhand.glove import load_glove
from fiberhand.handmodel import scale_hand
from fiberhand.registration import build_tunnel_tables
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

GLOVE_ID = "FH-L1-0007"
STATION_KEY = bytes(range(7, 39))  # the factory unlock (device/unlock.py) for the write
GROUP = "239.74.163.2"  # python-can's IPv4 default group, only ever on the namespace's lo
FIBERHAND = Path(sys.executable).with_name("fiberhand")


def _line(stream: object, expect: str) -> str:
    """The next line of a child's pipe, which must start with ``expect``."""
    line = stream.readline()  # type: ignore[attr-defined]
    assert line.startswith(expect), f"expected {expect!r}, got {line!r}"
    return str(line)


@pytest.fixture
def netns() -> Iterator[list[str]]:
    """A prefix that runs a command in a fresh network namespace (lo + multicast route)."""
    for tool in ("unshare", "nsenter", "ip"):
        assert shutil.which(tool), f"{tool} is needed (util-linux, iproute2)"
    assert os.geteuid() == 0, "unshare -n needs root"
    holder = subprocess.Popen(
        ["unshare", "-n", "sh", "-c", "ip link set lo up && ip route add 224.0.0.0/4 dev lo "
         "&& echo ready && exec sleep 600"], stdout=subprocess.PIPE, text=True)
    try:
        _line(holder.stdout, "ready")
        yield ["nsenter", f"--net=/proc/{holder.pid}/ns/net", "--"]
    finally:
        holder.kill()
        holder.wait(timeout=10)


def test_bridge_and_monitor_across_processes(tmp_path: Path, netns: list[str]) -> None:
    assert FIBERHAND.is_file(), f"the console script {FIBERHAND} (pip install -e host)"
    glove = load_glove()
    tables = build_tunnel_tables(glove, 3)
    _, session = short_session(tmp_path / "s.mcap", ErrorModel(), 1.0, 21)
    meta = session.metadata
    shape = scale_hand(meta.hand_length_mm, meta.hand_breadth_mm)
    (tmp_path / "calib.pb").write_bytes(calibration_record(
        GLOVE_ID, tables, shape, glove.hub.placement, meta.hand_length_mm, meta.hand_breadth_mm))
    (tmp_path / "station.key").write_text(STATION_KEY.hex())
    (tmp_path / "device.secret").write_text(device_secret(STATION_KEY, GLOVE_ID.encode()).hex())
    expected = replay_session(session, tables, shape, glove.hub.placement)
    n = expected.t_ns.size

    device = subprocess.Popen(
        [*netns, str(firmware_binary("fiberhand-fw-sim")), "--listen", "127.0.0.1:0",
         "--flash", str(tmp_path / "flash.bin"), "--glove-id", GLOVE_ID,
         "--secret-file", str(tmp_path / "device.secret")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    monitor = None
    try:
        url = "socket://" + _line(device.stdout, "listening on ").split()[-1]
        calib = subprocess.run(
            [*netns, str(FIBERHAND), "device", "--port", url, "--quiet", "write-calib",
             str(tmp_path / "calib.pb"), "--station-key", str(tmp_path / "station.key")],
            capture_output=True, text=True, timeout=60)
        assert calib.returncode == 0, calib.stderr
        bus = ["--interface", "udp_multicast", "--channel", GROUP]
        monitor = subprocess.Popen(
            [*netns, str(FIBERHAND), "can-monitor", *bus, "--count", str(n), "--timeout", "30",
             "--output", str(tmp_path / "poses.jsonl"), "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _line(monitor.stderr, "can-monitor: listening on udp_multicast")
        bridge = subprocess.run(
            [*netns, str(FIBERHAND), "can-bridge", "--port", url, "--session",
             str(tmp_path / "s.mcap"), *bus], capture_output=True, text=True, timeout=120)
        assert bridge.returncode == 0, bridge.stderr
        assert f"published {n} pose frames ({5 * n} messages" in bridge.stdout
        assert "0 send errors, 0 malformed" in bridge.stdout
        out, err = monitor.communicate(timeout=60)
        assert monitor.returncode == 0, out + err
        assert f"received {n} pose frames" in out and "problems: none" in out
    finally:
        for p in (device, monitor):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate(timeout=10)

    poses = [json.loads(line) for line in (tmp_path / "poses.jsonl").read_text().splitlines()]
    assert [p["counter"] for p in poses] == [k % 256 for k in range(n)]
    assert [p["t_ns"] for p in poses] == expected.t_ns.tolist()
    assert [p["solved"] for p in poses] == expected.solved.tolist()
    assert [p["status"] for p in poses] == [[DIGIT_STATUS[s] for s in row]
                                            for row in expected.status]
    theta = np.array([p["theta"] for p in poses])
    step = np.array([2.0**-16] * 3 + [2.0**-6] * 3 + [2.0**-16] * 22)
    assert np.all(np.abs(theta - expected.theta) <= step / 2)
    landmarks = np.array([p["landmarks_mm"] for p in poses])
    assert np.all(np.abs(landmarks - expected.landmarks_mm) <= 2.0**-7)
    assert expected.solved.any()
