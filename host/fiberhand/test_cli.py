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
        assert main(argv) == 2
        assert "error: " in capsys.readouterr().err
    assert main(["--help"]) == 0
    assert "COMMAND" in capsys.readouterr().out
    assert main(["--version"]) == 0
    assert re.fullmatch(r"fiberhand \d+\.\d+\.\d+\n", capsys.readouterr().out)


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


def _refusal(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``argv``; it must exit 2 before any work, with no traceback. Returns stderr."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    return err


def _hostile_cases(tmp: Path) -> list[tuple[list[str], str]]:
    empty = tmp / "empty.npz"
    empty.write_bytes(b"")
    binary = tmp / "x.c3d"
    binary.write_bytes(b"abc\xff\xfe\x00")
    some_file = tmp / "some.mcap"
    some_file.write_bytes(b"")
    held = tmp / "held"
    held.mkdir()
    (held / "S00_session0_range_of_motion.mcap").write_bytes(b"")
    out = str(tmp / "out")
    factory = ["calibrate", "factory", "--glove", str(some_file), "--mocap", str(some_file),
               "--glove-id", "G"]
    return [
        (["simulate", "--out", out, "--max-seconds", "inf"], "finite number of seconds"),
        (["simulate", "--out", out, "--max-seconds", "nan"], "finite number of seconds"),
        (["budget", "--out", out, "--max-seconds", "0"], "finite number of seconds"),
        (["simulate", "--out", out, "--motion", str(empty)], "not a readable .npz archive"),
        (["simulate", "--out", out, "--subjects", "100000000000"], "hands in the glove's size"),
        (["simulate", "--out", out, "--sessions", "100000000000"], "must be in 1..1000"),
        (["simulate", "--out", str(held)], "pass --force"),
        (["glove", "--file", str(binary)], "x.c3d: not a JSON glove description"),
        (["glove", "--file", str(tmp)], "cannot read it"),
        (["device", "--port", "socket://127.0.0.1", "info"], "expected socket://HOST:PORT"),
        (["device", "--port", "socket://127.0.0.1:abc", "info"], "port must be a number"),
        (["device", "--port", "socket://127.0.0.1:99999", "info"], "port must be a number"),
        (["device", "--port", "/dev/null", "--timeout", "-1", "info"], "finite number"),
        (["device", "--port", "/dev/null", "read-calib", "/nonexistent/x.pb"],
         "directory /nonexistent does not exist"),
        (["device", "--port", "/dev/null", "write-calib", "/nonexistent.pb"], "does not exist"),
        (["device", "--port", "/dev/null", "replay", str(some_file), "--out", str(tmp)],
         "is a directory"),
        (["replay", str(some_file), "--multiplier", "8"], "must be in 1..4"),
        (["replay", "/nonexistent.mcap"], "does not exist"),
        (["replay", str(some_file), "--out", "/nonexistent/p.npz"], "does not exist"),
        ([*factory, "--out", str(tmp)], "is a directory"),
        ([*factory, "--out", out, "--limits", "max_fmkpe_mm=nan"], "finite number >= 0"),
        ([*factory, "--out", out, "--limits", "min_scored_frames=-5"], "finite number >= 0"),
        ([*factory, "--out", out, "--limits", "max_alignment_sigma_mm=inf"],
         "finite number >= 0"),
        ([*factory, "--out", out, "--method", "ours"], "invalid choice: 'ours'"),
        ([*factory, "--out", out, "--rejected-out", out], "--rejected-out must not be --out"),
        (["budget", "--out", out, "--method", "ours"], "invalid choice: 'ours'"),
        (["can-bridge", "--port", "socket://h"], "expected socket://HOST:PORT"),
        (["can-monitor", "--timeout", "inf"], "finite number of seconds"),
    ]


def test_hostile_arguments_are_refused_before_any_work(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for argv, message in _hostile_cases(tmp_path):
        err = _refusal(argv, capsys)
        assert message in err, (argv, err)
        assert not (tmp_path / "out").exists(), argv  # nothing was started


def test_a_closed_pipe_ends_quietly(tmp_path: Path) -> None:
    """``fiberhand glove | true``: the reader has gone before the first line (``true``
    exits while the interpreter starts); no BrokenPipeError, status 0."""
    import subprocess
    import sys

    proc = subprocess.run(
        f"{sys.executable} -m fiberhand glove | true; echo \"status ${{PIPESTATUS[0]}}\"",
        shell=True, executable="/bin/bash", capture_output=True, text=True, check=False)
    assert proc.stderr == "" and proc.stdout.strip() == "status 0"


def test_the_replay_multiplier_bound_is_the_firmwares() -> None:
    from fiberhand.cli import FIRMWARE_MAX_MULTIPLIER

    header = (Path(__file__).resolve().parents[2] / "firmware" / "registration"
              / "register.hpp").read_text()
    found = re.search(r"constexpr int kMaxRegisterMultiplier = (\d+);", header)
    assert found and int(found.group(1)) == FIRMWARE_MAX_MULTIPLIER


def test_our_method_is_the_default_and_the_papers_stays_selectable() -> None:
    """`calibrate factory` / `transfer` and `budget` register with ours unless told
    ``--method paper``."""
    from fiberhand.cli import build_parser

    parser = build_parser()
    factory = ["calibrate", "factory", "--glove", __file__, "--mocap", __file__,
               "--glove-id", "G", "--out", "x.pb"]
    transfer = ["calibrate", "transfer", "--calibration", __file__, "--glove", __file__,
                "--mocap", __file__]
    for argv in (factory, transfer, ["budget"]):
        assert parser.parse_args(argv).method == "fiberhand", argv
        assert parser.parse_args([*argv, "--method", "paper"]).method == "paper", argv
