"""Tests of the fiberhand command (in-process) and of the host README's example."""

from __future__ import annotations

import json
import re
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fiberhand.cli import main
from fiberhand.glove import DIGITS, load_glove
from fiberhand.glove.description import canonical_checksum, default_glove_path
from fiberhand.registration import TunnelTable, build_tunnel_tables

README = Path(__file__).resolve().parents[1] / "README.md"


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("fiberhand: error: ")
    assert "Traceback" not in err
    return lines[0]


def test_glove_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["glove"]) == 0
    out = capsys.readouterr().out
    glove = load_glove()
    assert glove.checksum in out and glove.version in out
    for digit in DIGITS:
        assert re.search(rf"^{digit}\s+\d+", out, re.M)
    assert "hub_outlet_proximal" in out


@pytest.mark.parametrize("hand", ["right", "left"])
def test_glove_json(capsys: pytest.CaptureFixture[str], hand: str) -> None:
    assert main(["glove", "--json", "--handedness", hand]) == 0
    doc = json.loads(capsys.readouterr().out)
    glove = load_glove(handedness=hand)
    assert doc["handedness"] == hand and doc["checksum"] == glove.checksum
    assert doc["fiber"]["n_gratings"] == glove.fiber.n_gratings
    for digit in DIGITS:
        t = doc["tunnels"][digit]
        assert t["search_range"] == list(glove.tunnel(digit).search_range)
        assert 0.0 <= t["curvature_per_mm"]["min"] <= t["curvature_per_mm"]["max"] < 0.1
    assert len(doc["markers"]) == 7


@pytest.mark.parametrize("hand,multiplier", [("right", 3), ("left", 2)])
def test_tables_round_trip(tmp_path: Path, hand: str, multiplier: int) -> None:
    assert main(["tables", "--out", str(tmp_path), "--multiplier", str(multiplier),
                 "--handedness", hand]) == 0
    index = json.loads((tmp_path / "tables.json").read_text())
    glove = load_glove(handedness=hand)
    expected = build_tunnel_tables(glove, multiplier)
    assert index["multiplier"] == multiplier and index["glove_checksum"] == glove.checksum
    assert [e["digit"] for e in index["tables"]] == list(DIGITS)
    for entry in index["tables"]:
        blob = (tmp_path / entry["file"]).read_bytes()
        assert entry["bytes"] == len(blob)
        assert entry["crc32"] == f"{zlib.crc32(blob[:-4]):08x}"
        table = TunnelTable.from_bytes(blob)
        ref = expected[entry["digit"]]
        assert blob == ref.to_bytes()
        assert table.digit == entry["digit"] and table.handedness == hand
        assert table.n_points == entry["L"] == ref.n_points
        assert list(table.search_range) == entry["search_range"] == list(ref.search_range)
        assert table.source_sha256 == entry["glove_checksum"] == glove.checksum
        assert np.max(np.abs(table.points_mm - ref.points_mm)) <= 2.0**-17
        assert np.max(np.abs(table.curvature_per_mm - ref.curvature_per_mm)) <= 2.0**-31


def _write_glove(tmp_path: Path, edit: Callable[[dict[str, Any]], None], rehash: bool) -> Path:
    doc = json.loads(default_glove_path().read_text())
    edit(doc)
    if rehash:
        doc["checksum"] = canonical_checksum(doc)
    path = tmp_path / "glove.json"
    path.write_text(json.dumps(doc))
    return path


def test_corrupted_field_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["fiber"]["spacing_mm"] = "one"
    path = _write_glove(tmp_path, edit, rehash=True)
    for cmd in (["glove"], ["tables", "--out", str(tmp_path / "t")]):
        assert main([*cmd, "--file", str(path)]) == 2
        line = _error_line(capsys)
        assert "fiber.spacing_mm" in line and str(path) in line
    assert not (tmp_path / "t").exists()


def test_edited_file_fails_its_checksum(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["hub"]["tunnels"]["ring"]["search_range"] = [38, 300]
    assert main(["glove", "--file", str(_write_glove(tmp_path, edit, rehash=False))]) == 2
    assert "checksum" in _error_line(capsys)
    assert main(["glove", "--file", str(_write_glove(tmp_path, edit, rehash=True))]) == 2
    assert "hub.tunnels.ring.search_range" in _error_line(capsys)


def test_bad_files_and_dirs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["glove", "--file", str(tmp_path / "missing.json")]) == 2
    assert "no such glove description file" in _error_line(capsys)
    (tmp_path / "bad.json").write_text("{not json")
    assert main(["glove", "--file", str(tmp_path / "bad.json")]) == 2
    assert "not valid JSON" in _error_line(capsys)
    (tmp_path / "file").write_text("")
    assert main(["tables", "--out", str(tmp_path / "file" / "sub")]) == 2
    assert "cannot write tables" in _error_line(capsys)
    assert main(["tables", "--out", str(tmp_path / "t"), "--multiplier", "300"]) == 2
    assert "multiplier" in _error_line(capsys)


def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["glove", "--handedness", "both"], ["demo", "--subjects", "0"], []):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    capsys.readouterr()


def test_simulate_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    wave = Path(__file__).resolve().parents[2] / "data/motion/leap/wave_hand11_right.npz"
    argv = ["simulate", "--out", str(tmp_path), "--motion", str(wave), "--subjects", "1",
            "--sessions", "1", "--max-seconds", "0.1", "--seed", "3", "--clean",
            "--set", "wavelength_noise_pm=4", "--workers", "1", "--quiet"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert re.search(r"^S00_session0_range_of_motion\s+6\s+6\s+0", out, re.M)
    doc = json.loads((tmp_path / "manifest.json").read_text())
    assert doc["seed"] == 3 and len(doc["recordings"]) == 2
    sources = doc["error_sources"]
    assert sources["wavelength_noise_pm"] == {**sources["wavelength_noise_pm"], "enabled": True,
                                              "magnitude": 4.0}
    assert not any(v["enabled"] for k, v in sources.items() if k != "wavelength_noise_pm")


def test_readme_example_runs(capsys: pytest.CaptureFixture[str]) -> None:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert blocks, "host/README.md has no python example"
    for code in blocks:
        exec(compile(code, str(README), "exec"), {"__name__": "readme_example"})
    assert "tunnel start" in capsys.readouterr().out
