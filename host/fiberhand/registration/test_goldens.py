"""The firmware's goldens and generated constants are current: regenerated, they match."""

from __future__ import annotations

import hashlib
import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
GENERATOR = REPO / "tools" / "goldens" / "make_goldens.py"
CONSTANTS = REPO / "tools" / "firmware_tables" / "make_fiber_constants.py"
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
    index = json.loads((GOLDEN / "goldens.json").read_text())
    for name, info in index["files"].items():
        blob = (GOLDEN / name).read_bytes()
        assert hashlib.sha256(blob).hexdigest() == info["sha256"], (
            f"{name} was edited without its generator")
        assert struct.unpack_from("<H", blob, 6)[0] == info["records"]
    assert len(_records((GOLDEN / "registration.bin").read_bytes())) == (
        index["files"]["registration.bin"]["records"])


def test_regenerated_goldens_agree(tmp_path: Path) -> None:
    subprocess.run([sys.executable, str(GENERATOR), "--out", str(tmp_path)], check=True,
                   capture_output=True)
    new = _records((tmp_path / "registration.bin").read_bytes())
    old = _records((GOLDEN / "registration.bin").read_bytes())
    assert len(new) == len(old), "regenerate: tools/goldens/make_goldens.py"
    for (h1, f1, p1), (h2, f2, p2) in zip(new, old, strict=True):
        # Inputs and decisions exactly; the reference's floats to rounding (BLAS may differ).
        assert h1 == h2 and np.array_equal(p1, p2), "regenerate the goldens"
        np.testing.assert_allclose(f1, f2, rtol=1e-9, atol=1e-9)
    shape_new = (tmp_path / "shape.bin").read_bytes()
    shape_old = (GOLDEN / "shape.bin").read_bytes()
    assert len(shape_new) == len(shape_old), "regenerate: tools/goldens/make_goldens.py"
    record = 1 + 78 * 4 + 78 + 3 * 26 * 8 + 26
    for k in range(8, len(shape_old), record):
        a, b = shape_new[k : k + record], shape_old[k : k + record]
        assert a[: 1 + 78 * 5] == b[: 1 + 78 * 5] and a[-26:] == b[-26:], "regenerate"
        np.testing.assert_allclose(np.frombuffer(a, "<f8", 78, 1 + 78 * 5),
                                   np.frombuffer(b, "<f8", 78, 1 + 78 * 5), rtol=1e-9, atol=1e-15)


def test_regenerated_bishop_goldens_agree(tmp_path: Path) -> None:
    subprocess.run([sys.executable, str(GENERATOR), "--out", str(tmp_path)], check=True,
                   capture_output=True)
    new, old = (d.read_bytes() for d in (tmp_path / "bishop.bin", GOLDEN / "bishop.bin"))
    assert len(new) == len(old), "regenerate: tools/goldens/make_goldens.py"
    pos = 8
    while pos < len(old):
        n = struct.unpack_from("<H", old, pos + 1)[0]
        ints = 3 + 8 * n
        assert new[pos : pos + ints] == old[pos : pos + ints], "regenerate the goldens"
        np.testing.assert_allclose(np.frombuffer(new, "<f8", 3 * n, pos + ints),
                                   np.frombuffer(old, "<f8", 3 * n, pos + ints), atol=1e-9)
        pos += ints + 24 * n
    assert pos == len(old)


def test_generated_fiber_constants_are_current(tmp_path: Path) -> None:
    out = tmp_path / "fiber_constants.hpp"
    subprocess.run([sys.executable, str(CONSTANTS), "--out", str(out)], check=True,
                   capture_output=True)
    checked_in = REPO / "firmware" / "generated" / "fiber_constants.hpp"
    assert out.read_text() == checked_in.read_text(), (
        "regenerate: tools/firmware_tables/make_fiber_constants.py")
