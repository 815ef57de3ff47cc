"""`make bench`: the firmware's x86 build and the Python float reference, timed side by side.

    build/venv/bin/python tools/bench/bench.py [--repeats N] [--seconds S]

Per frame, end to end (the issue's figure): one simulated session (default
error sources, seeded) through the reference's stages (`register_session`,
`solve_session`) and through ``fh_replay`` (the firmware's own pipeline
time, no I/O), in the same run: ``firmware_x86_us_per_frame``,
``reference_us_per_frame`` and their ``ratio``.

Per stage, on the golden vectors in firmware/tests/golden: shape
reconstruction and registration (x3, full range and the tracking window)
per fiber from ``fh_bench``, and the IK per frame (ik.bin's frames, each
from its recorded start) beside the reference's `reconstruct_shape`,
`register_fiber` and `solve_frame` on the same inputs.

Prints both and writes ``build/bench/bench.json``. A benchmark, not a test:
no thresholds; the machine's load moves every figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mcu  # tools/bench/mcu.py, beside this script
import numpy as np
from fiberhand.firmware import replay_session
from fiberhand.firmware.encode import theta_value
from fiberhand.glove import DIGITS, load_glove
from fiberhand.handmodel import scale_hand
from fiberhand.ik import solve_frame
from fiberhand.reference import register_session, solve_session
from fiberhand.registration import build_tunnel_tables, register_fiber
from fiberhand.shape import reconstruct_shape
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "firmware" / "tests" / "golden"
FW_BENCH = REPO / "build" / "firmware-host" / "fh_bench"
OUT = REPO / "build" / "bench" / "bench.json"
Q16 = 65536.0
GOLDEN_SEED = 17  # tools/goldens/make_goldens.py SEED: the goldens' session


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


@dataclasses.dataclass(frozen=True)
class _IkFrame:
    fibers: dict[str, np.ndarray | None]
    initial: np.ndarray
    previous: np.ndarray | None
    gap_s: float | None


def _ik_inputs() -> tuple[np.ndarray, np.ndarray, list[_IkFrame]]:
    """ik.bin's frames as solve_frame arguments (the layout in tools/goldens/make_goldens.py)."""
    blob = (GOLDEN / "ik.bin").read_bytes()
    n = struct.unpack_from("<H", blob, 6)[0]
    pos = 8
    shape_i32 = 5 * 3 + 5 * 3 + 9 + 3 + 3 + 14 + 14
    pos += 4 * shape_i32
    r = np.frombuffer(blob, "<i4", 9, pos).reshape(3, 3) / 2.0**30
    t = np.frombuffer(blob, "<i4", 3, pos + 36) / 2.0**16
    pos += 48
    (n_points,) = struct.unpack_from("<H", blob, pos)
    pos += 2 + 28 * 8
    out: list[_IkFrame] = []
    for _ in range(n):
        mask, has_prev = struct.unpack_from("<BB", blob, pos)
        pos += 2
        initial = theta_value(np.frombuffer(blob, "<i4", 28, pos))
        previous = theta_value(np.frombuffer(blob, "<i4", 28, pos + 112))
        pos += 224
        fibers: dict[str, np.ndarray | None] = {}
        for d, digit in enumerate(DIGITS):
            if mask & (1 << d):
                fibers[digit] = np.frombuffer(blob, "<i4", 3 * n_points, pos).reshape(-1, 3) / Q16
                pos += 12 * n_points
            else:
                fibers[digit] = None
        pos += 28 * 8 + 21 * 24 + 8 + 2
        out.append(_IkFrame(fibers, initial, previous if has_prev else None,
                            1.0 / 60.0 if has_prev else None))
    return r, t, out


def reference_ik_us(repeats: int) -> float:
    glove = load_glove()
    r, t, frames = _ik_inputs()
    placement = dataclasses.replace(glove.hub.placement, rotation=r, translation_mm=t)
    meta = _session_metadata()
    shape = scale_hand(meta[0], meta[1])
    t0 = time.perf_counter()
    for _ in range(repeats):
        for f in frames:
            solve_frame(shape, f.fibers, placement=placement, initial=f.initial,
                        previous=f.previous, gap_s=f.gap_s)
    return 1e6 * (time.perf_counter() - t0) / (repeats * len(frames))


def _session_metadata() -> tuple[float, float]:
    """Hand length and breadth of the golden session's subject (the goldens' hand)."""
    with tempfile.TemporaryDirectory() as tmp:
        _, session = short_session(Path(tmp) / "g.mcap", ErrorModel(), 0.1, GOLDEN_SEED)
    return session.metadata.hand_length_mm, session.metadata.hand_breadth_mm


def end_to_end(seconds: float) -> dict[str, float]:
    """One simulated session through the reference's stages and through fh_replay."""
    glove = load_glove()
    tables = build_tunnel_tables(glove, 3)
    with tempfile.TemporaryDirectory() as tmp:
        _, session = short_session(Path(tmp) / "bench.mcap", ErrorModel(), seconds, 23)
    meta = session.metadata
    shape = scale_hand(meta.hand_length_mm, meta.hand_breadth_mm)
    placement = glove.hub.placement
    registered = register_session(session, glove.fiber, tables)
    posed = solve_session(registered, shape, placement)
    fw = replay_session(session, tables, shape, placement)
    n = registered.t_ns.size
    return {"frames": n,
            "reference_register_us_per_frame": 1e6 * registered.seconds / n,
            "reference_ik_us_per_frame": 1e6 * posed.seconds / n,
            "reference_us_per_frame": 1e6 * (registered.seconds + posed.seconds) / n,
            "firmware_x86_us_per_frame": 1e6 * fw.pipeline_seconds / n,
            "firmware_x86_replay_wall_us_per_frame": 1e6 * fw.seconds / n}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="passes over the goldens (3)")
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="length of the end-to-end session (10 s, ~550 glove frames)")
    args = parser.parse_args(argv)
    if not FW_BENCH.exists():
        print(f"bench: {FW_BENCH} is missing; run `make firmware` first", file=sys.stderr)
        return 2
    print(f"bench: end to end on a {args.seconds:g} s simulated session ...", file=sys.stderr)
    e2e = end_to_end(args.seconds)
    print("bench: stages on the golden vectors ...", file=sys.stderr)
    fw_run = subprocess.run([str(FW_BENCH), str(GOLDEN), str(20 * args.repeats)], check=True,
                            capture_output=True, text=True)
    fw = json.loads(fw_run.stdout)
    ref = reference_us(args.repeats)
    ref["ik_us_per_frame"] = reference_ik_us(args.repeats)
    keys = ("shape_us_per_fiber", "registration_us_per_fiber",
            "registration_windowed_us_per_fiber", "ik_us_per_frame")
    report = {
        "firmware_x86_us_per_frame": e2e["firmware_x86_us_per_frame"],
        "reference_us_per_frame": e2e["reference_us_per_frame"],
        "ratio": e2e["reference_us_per_frame"] / e2e["firmware_x86_us_per_frame"],
        "per_frame_means": "one glove frame: 5 fibers x (shape + tracked registration, x3) "
                           "+ IK (bound 10 iterations); a simulated session, same frames",
        "end_to_end": e2e,
        "stages": {"firmware_x86": {k: fw[k] for k in keys},
                   "reference": {k: ref[k] for k in keys},
                   "ratio": {k: ref[k] / fw[k] for k in keys},
                   "firmware_ik_iterations_mean": fw["ik_iterations_mean"]},
        "goal": {"firmware_x86_us_per_frame_below": 50.0, "ratio_at_least": 100.0},
    }
    print("bench: the MCU image on QEMU ...", file=sys.stderr)
    mcu_report = mcu.measure(args.seconds)
    report.update(mcu_report)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    print(f"{'stage':<36} {'firmware us':>12} {'reference us':>13} {'ratio':>7}")
    for k in keys:
        print(f"{k:<36} {fw[k]:12.1f} {ref[k]:13.1f} {ref[k] / fw[k]:7.0f}")
    print(f"per frame, end to end ({e2e['frames']:.0f} frames, shape + tracked registration "
          f"+ IK): firmware x86 {report['firmware_x86_us_per_frame']:.0f} us, reference "
          f"{report['reference_us_per_frame']:.0f} us, ratio {report['ratio']:.0f} "
          "(goal: under 50 us and 100x)")
    mcu.print_report(mcu_report)
    print(f"wrote {OUT.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
