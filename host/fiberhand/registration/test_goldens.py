"""The firmware's registration goldens are current: regenerated, they match the checked-in file."""

from __future__ import annotations

import hashlib
import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
GENERATOR = REPO / "tools" / "goldens" / "make_registration_goldens.py"
GOLDEN = REPO / "firmware" / "tests" / "golden"


def _records(blob: bytes) -> list[tuple[tuple[int, ...], np.ndarray, np.ndarray]]:
    assert blob[:4] == b"FHGR"
    version, n = struct.unpack_from("<HH", blob, 4)
    assert version == 1
    pos, out = 8, []
    for _ in range(n):
        head = struct.unpack_from("<BBHi", blob, pos)
        pos += 8
        floats = np.frombuffer(blob, "<f8", 13, pos)
        pos += 13 * 8
        pts = np.frombuffer(blob, "<i4", 3 * head[2], pos)
        pos += 12 * head[2]
        out.append((head, floats, pts))
    assert pos == len(blob)
    return out


def test_checked_in_goldens_match_their_index() -> None:
    index = json.loads((GOLDEN / "registration.json").read_text())
    blob = (GOLDEN / index["file"]).read_bytes()
    assert hashlib.sha256(blob).hexdigest() == index["sha256"], (
        "registration.bin was edited without its generator")
    assert len(_records(blob)) == index["records"]


def test_regenerated_goldens_agree(tmp_path: Path) -> None:
    subprocess.run([sys.executable, str(GENERATOR), "--out", str(tmp_path)], check=True,
                   capture_output=True)
    new = _records((tmp_path / "registration.bin").read_bytes())
    old = _records((GOLDEN / "registration.bin").read_bytes())
    assert len(new) == len(old), "regenerate: tools/goldens/make_registration_goldens.py"
    for (h1, f1, p1), (h2, f2, p2) in zip(new, old, strict=True):
        # Inputs and decisions exactly; the reference's floats to rounding (BLAS may differ).
        assert h1 == h2 and np.array_equal(p1, p2), "regenerate the registration goldens"
        np.testing.assert_allclose(f1, f2, rtol=1e-9, atol=1e-9)
