"""`make bench`: the firmware's x86 stages and the Python float reference, timed side by side.

    build/venv/bin/python tools/bench/bench.py [--repeats N]

Both run on the same inputs, the golden vectors in firmware/tests/golden
(simulated reconstructions and wavelengths). Stages timed so far: shape
reconstruction and registration (x3, full range and the tracking window);
the IK is not in the firmware yet. Prints the ratios and writes
``build/bench/bench.json``. A benchmark, not a test: no thresholds.
"""

from __future__ import annotations

import argparse
import json
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from fiberhand.glove import DIGITS, load_glove
from fiberhand.registration import build_tunnel_tables, register_fiber
from fiberhand.shape import reconstruct_shape

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "firmware" / "tests" / "golden"
FW_BENCH = REPO / "build" / "firmware-host" / "fh_bench"
OUT = REPO / "build" / "bench" / "bench.json"


def _shape_inputs() -> list[np.ndarray]:
    blob = (GOLDEN / "shape.bin").read_bytes()
    n = struct.unpack_from("<H", blob, 6)[0]
    record = 1 + 78 * 4 + 78 + 3 * 26 * 8 + 26
    out = []
    for k in range(n):
        base = 8 + k * record + 1
        wl = np.frombuffer(blob, "<i4", 78, base).reshape(3, 26) / 256.0
        valid = np.frombuffer(blob, np.uint8, 78, base + 312).reshape(3, 26).astype(bool)
        out.append(np.where(valid, wl, np.nan))
    return out


def _fiber_inputs() -> list[tuple[int, int, np.ndarray]]:
    blob = (GOLDEN / "registration.bin").read_bytes()
    n = struct.unpack_from("<H", blob, 6)[0]
    pos, out = 8, []
    for _ in range(n):
        digit, _ok, n_pts, start = struct.unpack_from("<BBHi", blob, pos)
        pos += 8 + 13 * 8
        pts = np.frombuffer(blob, "<i4", 3 * n_pts, pos).reshape(n_pts, 3) / 65536.0
        pos += 12 * n_pts
        out.append((digit, start, pts))
    return out


def reference_us(repeats: int) -> dict[str, float]:
    fiber = load_glove().fiber
    tables = build_tunnel_tables(load_glove(), 3)
    shapes, fibers = _shape_inputs(), _fiber_inputs()
    t0 = time.perf_counter()
    for _ in range(repeats):
        for wl in shapes:
            reconstruct_shape(wl, fiber)
    t1 = time.perf_counter()
    for _ in range(repeats):
        for digit, _start, pts in fibers:
            register_fiber(pts, tables[DIGITS[digit]])
    t2 = time.perf_counter()
    for _ in range(repeats):
        for digit, start, pts in fibers:
            register_fiber(pts, tables[DIGITS[digit]], (start - 24, start + 24))
    t3 = time.perf_counter()
    return {"shape_us_per_fiber": 1e6 * (t1 - t0) / (repeats * len(shapes)),
            "registration_us_per_fiber": 1e6 * (t2 - t1) / (repeats * len(fibers)),
            "registration_windowed_us_per_fiber": 1e6 * (t3 - t2) / (repeats * len(fibers))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="passes over the goldens (3)")
    args = parser.parse_args(argv)
    if not FW_BENCH.exists():
        print(f"bench: {FW_BENCH} is missing; run `make test-firmware` first", file=sys.stderr)
        return 2
    fw_run = subprocess.run([str(FW_BENCH), str(GOLDEN), str(20 * args.repeats)], check=True,
                            capture_output=True, text=True)
    fw = json.loads(fw_run.stdout)
    ref = reference_us(args.repeats)
    keys = ("shape_us_per_fiber", "registration_us_per_fiber",
            "registration_windowed_us_per_fiber")
    per_frame = {name: 5 * (src["shape_us_per_fiber"] + src["registration_windowed_us_per_fiber"])
                 for name, src in (("firmware", fw), ("reference", ref))}
    report = {
        "stages": ["shape", "registration (x3)"],
        "not_yet_in_firmware": ["ik"],
        "firmware_x86": {k: fw[k] for k in keys},
        "reference": ref,
        "ratio": {k: ref[k] / fw[k] for k in keys},
        "firmware_x86_us_per_frame": per_frame["firmware"],
        "reference_us_per_frame": per_frame["reference"],
        "ratio_per_frame": per_frame["reference"] / per_frame["firmware"],
        "per_frame_means": "5 fibers x (shape + tracked registration), IK excluded",
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    print(f"{'stage (per fiber)':<36} {'firmware us':>12} {'reference us':>13} {'ratio':>7}")
    for k in keys:
        print(f"{k:<36} {fw[k]:12.1f} {ref[k]:13.1f} {ref[k] / fw[k]:7.0f}")
    print(f"per frame (5 fibers, shape + tracked registration, no IK yet): firmware "
          f"{per_frame['firmware']:.0f} us, reference {per_frame['reference']:.0f} us, ratio "
          f"{report['ratio_per_frame']:.0f}; wrote {OUT.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
