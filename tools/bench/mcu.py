"""The MCU figures of `make bench` (issue 7): the firmware on QEMU's mps2-an386.

- flash and RAM of the device image from ``arm-none-eabi-size`` (flash = text + data,
  RAM = data + bss, the 64 KiB main stack included), and the pipeline's own state;
- stack per entry point by painting on target (``Pipeline::process`` in
  fh_mps2_bench, ``Device::handle`` in fh_mps2_tests) beside the largest static frames
  of ``-fstack-usage``;
- instructions per frame under ``-icount shift=0`` (SysTick, calibrated on target
  against a loop of known length): a seeded simulated session tracked frame by frame
  (typical), then frames again after a pipeline reset (worst: full-range
  registration on every fiber, cold-start IK), each split into shape, registration
  and IK;
- the poses' SHA-256 from the same FHRP input on x86-64 (fh_replay), a 32-bit x86
  build of fh_replay (g++ -m32, build/firmware-m32) and the board.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from fiberhand.firmware.replay import encode_stream, firmware_binary
from fiberhand.glove import load_glove
from fiberhand.handmodel import scale_hand
from fiberhand.registration import build_tunnel_tables
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

REPO = Path(__file__).resolve().parents[2]
#: `make firmware-mps2`'s build; FIBERHAND_MPS2_DIR overrides (a second checkout's build).
MPS2 = Path(os.environ.get("FIBERHAND_MPS2_DIR", REPO / "build" / "firmware-mps2"))
IMAGES = MPS2 / "platform" / "mps2"
M32 = REPO / "build" / "firmware-m32" / "fh_replay"
# The libraries fh_replay links (firmware/CMakeLists.txt), for the -m32 build.
M32_SOURCES = ("replay", "numerics", "common", "registration", "shape", "handmodel", "ik",
               "pipeline")
BUDGET = {"instructions_per_frame_worst": 1_500_000, "pipeline_ram_bytes": 64 * 1024,
          "flash_bytes": 192 * 1024}
STATS = np.dtype([("pass", "<u4"), ("total", "<u4"), ("shape", "<u4"),
                  ("registration", "<u4"), ("ik", "<u4"), ("iterations", "<u4")])
COLD_FRAMES = 30


def _qemu(elf: Path, args: list[str], timeout_s: float) -> str:
    semihosting = ",".join(["enable=on", "target=native", f"arg={elf.stem}",
                            *(f"arg={a}" for a in args)])
    proc = subprocess.run(["qemu-system-arm", "-M", "mps2-an386", "-icount", "shift=0",
                           "-kernel", str(elf), "-display", "none", "-monitor", "none",
                           "-serial", "none", "-semihosting-config", semihosting],
                          capture_output=True, text=True, timeout=timeout_s)
    if proc.returncode != 0:
        raise RuntimeError(f"{elf.name} exited {proc.returncode}: {proc.stderr}")
    return proc.stderr


def _number(pattern: str, text: str) -> int:
    m = re.search(pattern, text)
    if m is None:
        raise RuntimeError(f"no {pattern!r} in:\n{text}")
    return int(m.group(1))


def sizes(elf: Path) -> dict[str, int]:
    out = subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True, text=True,
                         check=True).stdout.splitlines()[1].split()
    text, data, bss = (int(v) for v in out[:3])
    return {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss}


def static_frames(top: int = 4) -> list[tuple[str, int]]:
    """The largest stack frames of the libraries (-fstack-usage .su files)."""
    frames: list[tuple[str, int]] = []
    for su in MPS2.rglob("*.su"):
        if "platform" in su.parts:
            continue  # the images' own harness code
        for line in su.read_text().splitlines():
            where, size, _ = line.rsplit("\t", 2)
            name = where.split(":", 3)[-1]
            frames.append((name.split("(")[0], int(size)))
    return sorted(frames, key=lambda f: -f[1])[:top]


def _build_m32() -> Path | None:
    """fh_replay for 32-bit x86 (gcc-multilib), or None when g++ -m32 cannot link."""
    sources = [str(p) for d in M32_SOURCES for p in sorted((REPO / "firmware" / d).glob("*.cpp"))]
    M32.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(["g++", "-m32", "-O2", "-std=c++17", "-fno-exceptions", "-fno-rtti",
                           "-mgeneral-regs-only", "-I", str(REPO / "firmware"), *sources,
                           "-o", str(M32)], capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"bench: no -m32 build ({proc.stderr.strip().splitlines()[-1:]})", file=sys.stderr)
        return None
    return M32


def measure(seconds: float = 10.0) -> dict[str, object]:
    for tool in ("qemu-system-arm", "arm-none-eabi-size"):
        if shutil.which(tool) is None:
            raise FileNotFoundError(f"{tool} is missing: run `make firmware-mps2`")
    glove = load_glove()
    tables = build_tunnel_tables(glove, 3)
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        _, session = short_session(tmp / "s.mcap", ErrorModel(), seconds, 21)
        meta = session.metadata
        stream = encode_stream(session, tables, scale_hand(meta.hand_length_mm,
                                                           meta.hand_breadth_mm),
                               glove.hub.placement)
        (tmp / "in.fhrp").write_bytes(stream)
        hashes = {"x86_64": hashlib.sha256(subprocess.run(
            [str(firmware_binary("fh_replay"))], input=stream, capture_output=True,
            check=True).stdout).hexdigest()}
        m32 = _build_m32()
        if m32 is not None:
            hashes["x86_32"] = hashlib.sha256(subprocess.run(
                [str(m32)], input=stream, capture_output=True, check=True).stdout).hexdigest()
        console = _qemu(IMAGES / "fh_mps2_bench.elf",
                        ["--in", str(tmp / "in.fhrp"), "--poses", str(tmp / "mcu.fhpo"),
                         "--stats", str(tmp / "stats.bin"), "--cold", str(COLD_FRAMES)], 900)
        hashes["mps2_an386"] = hashlib.sha256((tmp / "mcu.fhpo").read_bytes()).hexdigest()
        stats = np.fromfile(tmp / "stats.bin", dtype=STATS)
    golden = REPO / "firmware" / "tests" / "golden"
    link = json.loads((golden / "goldens.json").read_text())["files"]["link.bin"]["sha256"]
    tests = _qemu(IMAGES / "fh_mps2_tests.elf",
                  ["--golden", str(golden), "--sha256", "link.bin", link], 120)
    calibration = _number(r"calibration ticks (\d+)", console)
    tracked, cold = stats[stats["pass"] == 0], stats[stats["pass"] == 1]
    worst = stats[np.argmax(stats["total"])]

    def split(rows: np.ndarray, how: str) -> dict[str, float]:
        f = np.mean if how == "mean" else np.max
        return {k: float(f(rows[k])) for k in ("total", "shape", "registration", "ik")}

    device = sizes(IMAGES / "fiberhand-mps2.elf")
    stack_process = _number(r"stack Pipeline::process (\d+)", console)
    stack_handle = _number(r"stack Device::handle (\d+)", tests)
    return {
        "mcu_instructions_per_frame_typical": float(np.mean(tracked["total"])),
        "mcu_instructions_per_frame_worst": float(worst["total"]),
        "mcu_flash_bytes": device["flash"],
        "mcu_ram_bytes": device["ram"],
        # A command that runs the pipeline (inject) nests Pipeline::process in
        # Device::handle: the sum bounds it.
        "mcu_stack_bytes_worst": stack_process + stack_handle,
        "mcu": {
            "board": "QEMU mps2-an386 (Cortex-M4, -icount shift=0), arm-none-eabi-gcc -O2",
            "frames": int(tracked.size), "cold_frames": int(cold.size),
            "systick_ticks_per_2M_instructions": calibration,
            "tracked_mean": split(tracked, "mean"), "tracked_max": split(tracked, "max"),
            "cold_mean": split(cold, "mean"), "worst_frame": {
                k: int(worst[k]) for k in ("pass", "total", "shape", "registration", "ik",
                                           "iterations")},
            "ik_iterations_at_bound": int(np.sum(tracked["iterations"] >= 10)),
            "device_image": device,
            "pipeline_state_bytes": _number(r"sizeof Pipeline (\d+)", console)
            + _number(r"IkModel (\d+)", console),
            "stack": {"Pipeline::process": stack_process, "Device::handle": stack_handle,
                      "largest_static_frames": static_frames()},
            "output_sha256": hashes,
            "budget": BUDGET,
        },
    }


def print_report(r: dict[str, object]) -> None:
    m = r["mcu"]
    assert isinstance(m, dict)
    print("MCU (QEMU mps2-an386, Cortex-M4; instructions under -icount shift=0)")
    print(f"{'instructions per frame':<28} {'total':>11} {'shape':>10} {'registr.':>10} "
          f"{'IK':>10}")
    for label, key in (("tracked, mean", "tracked_mean"), ("tracked, max", "tracked_max"),
                       ("after reset (cold), mean", "cold_mean"), ("worst frame", "worst_frame")):
        s = m[key]
        print(f"{label:<28} {s['total']:11,.0f} {s['shape']:10,.0f} {s['registration']:10,.0f} "
              f"{s['ik']:10,.0f}")
    b = m["budget"]
    print(f"worst {r['mcu_instructions_per_frame_worst']:,.0f} vs budget "
          f"{b['instructions_per_frame_worst']:,} ("
          f"{r['mcu_instructions_per_frame_worst'] / b['instructions_per_frame_worst']:.1f}x); "
          f"IK at its 10-iteration bound in {m['ik_iterations_at_bound']} of {m['frames']} "
          "tracked frames")
    print(f"flash {r['mcu_flash_bytes']:,} B (budget {b['flash_bytes']:,}); RAM "
          f"{r['mcu_ram_bytes']:,} B (device image, 64 KiB stack included); pipeline state "
          f"{m['pipeline_state_bytes']:,} B (budget {b['pipeline_ram_bytes']:,})")
    st = m["stack"]
    print(f"stack: Pipeline::process {st['Pipeline::process']:,} B, Device::handle "
          f"{st['Device::handle']:,} B; largest frames: "
          + ", ".join(f"{n} {s:,}" for n, s in st["largest_static_frames"]))
    hashes = m["output_sha256"]
    same = len(set(hashes.values())) == 1
    print("poses sha256: " + ", ".join(f"{k} {v[:16]}" for k, v in hashes.items())
          + (" (identical)" if same else " (DIFFER)"))
