"""The demo's device stage: the calibration goes to the x86 device over the
link and every recording is replayed through it (DESIGN.md "Device link").

The device is ``fiberhand-fw-sim`` on a loopback TCP port with its flash in
``<out>/device``, provisioned with a secret derived from a station key made
for this run. Everything goes through the real command line
(``fiberhand device ...`` in a subprocess): the factory station's record is
written as it is (``--station-key``: its tunnel tables are factory data) and
verified; then each don rewrites only the user-level part (its hand and
self-calibrated hub placement, `with_user_part`), which needs no unlock, and
replays its recordings. The device's poses are held against ``fh_replay``'s,
which the aligned pass already computed from the same inputs: they must be
equal bit for bit.
"""

from __future__ import annotations

import secrets
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fiberhand.demo.factory import GLOVE_ID, DemoStageError, FactoryRun
from fiberhand.device.calibration import with_user_part
from fiberhand.device.simdevice import SimDevice
from fiberhand.firmware.encode import theta_value
from fiberhand.glove import HubPlacement
from fiberhand.handmodel import scale_hand


@dataclass(frozen=True)
class DeviceDon:
    """One don for the device: its recordings, hand placement and fh_replay's angles."""

    session: str  # e.g. S00_session0
    recordings: Sequence[Path]
    placement: HubPlacement
    hand_length_mm: float
    hand_breadth_mm: float
    fh_replay_theta: Sequence[NDArray[np.float64]]  # per recording, (G, 28)


def _fiberhand(args: Sequence[str], log: Path) -> str:
    """Run ``fiberhand ARGS`` (this interpreter's package); its stdout, or the error in words."""
    proc = subprocess.run([sys.executable, "-m", "fiberhand", *args], capture_output=True,
                          text=True, check=False)
    with log.open("a", encoding="utf-8") as f:
        f.write(f"$ fiberhand {' '.join(args)}\n{proc.stdout}{proc.stderr}")
    if proc.returncode != 0:
        said = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise DemoStageError(f"fiberhand device {args[4] if len(args) > 4 else ''} failed: "
                             f"{said} (log: {log})")
    return proc.stdout


def run_device_stage(out: Path, dons: Sequence[DeviceDon], factory: FactoryRun,
                     progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Flash the factory calibration to the x86 device, then per don its wearer, and replay
    every recording through it; the summary."""
    folder = out / "device"
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / "device.log"
    log.write_text("", encoding="utf-8")
    flash = folder / "flash.bin"
    flash.unlink(missing_ok=True)  # a fresh device, as off the production line
    station_key = secrets.token_bytes(32)
    key_file = folder / "station.key"
    key_file.write_text(station_key.hex() + "\n", encoding="utf-8")
    try:
        sim = SimDevice(flash, GLOVE_ID, station_key)
    except RuntimeError as exc:
        raise DemoStageError(str(exc)) from exc
    with sim:
        port = ["device", "--port", sim.url, "--quiet"]
        return _run(folder, log, port, key_file, dons, factory, progress)


def _run(folder: Path, log: Path, port: list[str], key_file: Path, dons: Sequence[DeviceDon],
         factory: FactoryRun, progress: Callable[[int, int], None] | None) -> dict[str, Any]:
    frames = identical = 0
    seconds = 0.0
    total = sum(t.shape[0] for d in dons for t in d.fh_replay_theta)
    factory_file = str(factory.record_file)  # the station's record (or, on FAIL, the rejected one)
    _fiberhand([*port, "write-calib", factory_file, "--station-key", str(key_file)], log)
    _fiberhand([*port, "verify", factory_file], log)
    writes = 1
    for don in dons:
        shape = scale_hand(don.hand_length_mm, don.hand_breadth_mm)
        calib = folder / f"{don.session}.calib.pb"
        calib.write_bytes(with_user_part(factory.record, shape, don.placement,
                                         don.hand_length_mm, don.hand_breadth_mm))
        _fiberhand([*port, "write-calib", str(calib)], log)
        writes += 1
        for path, want in zip(don.recordings, don.fh_replay_theta, strict=True):
            poses = folder / f"{path.stem}.poses.npz"
            _fiberhand([*port, "reset"], log)
            started = time.perf_counter()
            _fiberhand([*port, "replay", str(path), "--out", str(poses)], log)
            seconds += time.perf_counter() - started
            got = theta_value(np.load(poses)["theta"])
            if got.shape != want.shape:
                raise DemoStageError(f"{path.name}: the device returned {got.shape[0]} poses "
                                       f"for {want.shape[0]} frames")
            same = np.all((got == want) | (np.isnan(got) & np.isnan(want)), axis=1)
            frames += got.shape[0]
            identical += int(np.count_nonzero(same))
            if progress is not None:
                progress(frames, total)
    counters = _fiberhand([*port, "counters"], log)
    return {
        "glove_id": GLOVE_ID,
        "transport": "TCP (fiberhand-fw-sim), fiberhand device over a pyserial socket:// URL",
        "calibration_writes": writes,
        "factory_writes": 1,
        "factory_calibration": factory_file,
        "factory_calibration_passed": factory.passed,
        "frames_replayed": frames,
        "frames_identical_to_fh_replay": identical,
        "replay_s_per_frame_over_link": seconds / max(frames, 1),
        "device_counters": dict(_parse_counters(counters)),
        "log": str(log),
    }


def _parse_counters(text: str) -> list[tuple[str, int]]:
    out = []
    for line in text.splitlines():
        name, _, value = line.partition(" ")
        if value.strip().isdigit():
            out.append((name, int(value)))
    return out
