"""Golden vectors for the firmware's registration: inputs and the float reference's answers.

    build/venv/bin/python tools/goldens/make_registration_goldens.py [--out DIR]

Inputs are real reconstructions: a short simulated session (seeded, default
error sources) is reconstructed by the float reference (`reconstruct_shape`),
each fiber rounded to Q15.16 mm, and `register_fiber` (full range, nominal
x3 tables) run on the *rounded* points, so firmware and reference see the
same bytes. Writes ``DIR/registration.bin`` (layout below) and
``DIR/registration.json`` (its sha256, counts, provenance, tolerances).

Layout, little-endian: "FHGR", u16 version 1, u16 records; per record u8
digit, u8 ok, u16 n_points, i32 start_index (upsampled, -1 if failed),
f64 R[9] (row-major, local -> hub), f64 t[3] mm, f64 ssr_mm2, then
i32 points[n_points][3] (Q15.16 mm, fiber-local).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import struct
import sys
import tempfile
from pathlib import Path

import numpy as np
from fiberhand.glove import DIGITS, load_glove
from fiberhand.registration import build_tunnel_tables, register_fiber
from fiberhand.shape import reconstruct_shape
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

REPO = Path(__file__).resolve().parents[2]
DEFAULT_OUT = REPO / "firmware" / "tests" / "golden"
SECONDS = 1.0  # 60 frames x 5 fibers
SEED = 17
Q16 = 65536.0
#: What the firmware test demands of its answers (firmware/tests/test_register_golden.cpp).
TOLERANCES = {"start_index_agreement": 0.99, "fiber_mm_when_index_agrees": 0.01}


def records() -> list[bytes]:
    glove = load_glove()
    tables = build_tunnel_tables(glove, 3)
    with tempfile.TemporaryDirectory() as tmp:
        _, session = short_session(Path(tmp) / "golden.mcap", ErrorModel(), SECONDS, SEED)
    out = []
    for k in np.flatnonzero(session.has_wavelengths):
        for d, digit in enumerate(DIGITS):
            wl = np.where(session.valid[k, d], session.wavelengths_pm[k, d], np.nan)
            shape = reconstruct_shape(wl.T, glove.fiber)
            if not shape.ok or shape.points is None:
                continue
            raw = np.round(shape.points * Q16).astype(np.int32)
            result = register_fiber(raw / Q16, tables[digit])
            ok = result.ok
            r = result.rotation if ok else np.full((3, 3), np.nan)
            t = result.translation_mm if ok else np.full(3, np.nan)
            head = struct.pack("<BBHi", d, int(ok), raw.shape[0],
                               result.start_index if ok else -1)
            out.append(head + struct.pack("<13d", *r.reshape(-1), *t, result.ssr_mm2)
                       + raw.astype("<i4").tobytes())
    return out


def write(out_dir: Path) -> dict[str, object]:
    recs = records()
    blob = b"FHGR" + struct.pack("<HH", 1, len(recs)) + b"".join(recs)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "registration.bin").write_bytes(blob)
    index = {
        "file": "registration.bin",
        "sha256": hashlib.sha256(blob).hexdigest(),
        "records": len(recs),
        "generator": "tools/goldens/make_registration_goldens.py",
        "source": f"simulator short_session, default error sources, {SECONDS} s, seed {SEED}; "
                  "reconstruct_shape, points rounded to Q15.16, register_fiber x3 full range",
        "tolerances": TOLERANCES,
    }
    (out_dir / "registration.json").write_text(json.dumps(index, indent=1) + "\n",
                                               encoding="utf-8")
    return index


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    index = write(args.out)
    print(f"wrote {index['records']} registration records to {args.out / 'registration.bin'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
