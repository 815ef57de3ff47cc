"""`fiberhand calibrate factory / transfer` end to end on simulated captures, the error
cases (nothing written), and the record on the x86 device (fiberhand-fw-sim)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from pathlib import Path

import pytest

from fiberhand.cli import main
from fiberhand.device.simdevice import SimDevice
from fiberhand.glove import DIGITS, load_glove
from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb
from fiberhand.registration import build_tunnel_tables
from fiberhand.station.conftest import rewrite_phase
from fiberhand.station.markerset import DEFAULT_MARKER_SET
from fiberhand.station.workflow import read_calibration_tables

GLOVE_ID = "FH-L1-0007"
STATION_KEY = bytes(range(7, 39))


@pytest.fixture(scope="module")
def factory(captures: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
            ) -> tuple[Path, int, str, str]:
    """`calibrate factory` from don A's C3D: (out dir, status, stdout, stderr); run once
    for the module (capsys is per test, so the output is captured here)."""
    out = tmp_path_factory.mktemp("factory")
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        status = main(["calibrate", "factory", "--glove", str(captures["a"]), "--mocap",
                       str(captures["a_c3d"]), "--glove-id", GLOVE_ID, "--station-id", "ST-7",
                       "--out", str(out / "calib.pb"), "--report", str(out / "report.json")])
    return out, status, so.getvalue(), se.getvalue()


def _log(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_factory_writes_a_record_a_log_line_and_the_tables(factory: tuple[Path, int, str, str],
                                                           captures: dict[str, Path]) -> None:
    out, status, stdout, stderr = factory
    assert status == 0, stderr
    assert "Table I" in stdout and "Table II" in stdout and "PASS" in stdout
    assert "register (nominal tunnels)" in stderr  # progress
    record = (out / "calib.pb").read_bytes()
    rec = pb.CalibrationRecord.FromString(record)
    assert rec.glove_id.rstrip(b"\x00") == GLOVE_ID.encode()
    assert rec.alignment.source == "a.c3d" and rec.alignment.station_id == "ST-7"
    assert rec.alignment.unix_time_s > 0
    report = json.loads((out / "report.json").read_text())
    (entry,) = _log(out / "station_log.jsonl")
    assert entry["calibration_id"] == hashlib.sha256(record).hexdigest() == \
        report["calibration_id"]
    assert entry["glove_id"] == GLOVE_ID and entry["station_id"] == "ST-7"
    assert entry["passed"] is True and entry["mocap_file"] == str(captures["a_c3d"])
    for side in ("before", "after"):
        assert set(entry[side]) >= {"fiber_to_marker_mm", "mkpe_mm", "fmkpe_mm"}
        assert entry[side]["scored_frames"] > 100
    # The record's tables are the nominal ones moved by exactly the applied corrections.
    glove = load_glove()
    tables, info = read_calibration_tables(record)
    applied = {d: v for d, v in report["alignment"]["per_digit"].items() if v["applied"]}
    nominal = build_tunnel_tables(glove, 3)
    for d in DIGITS:
        if d not in applied:
            assert tables[d].to_bytes() == nominal[d].to_bytes()
    assert info["glove_id"] == GLOVE_ID
    # Provenance: the largest applied correction (0 when none applied).
    rot = max((v["rotation_deg"] for v in applied.values()), default=0.0)
    assert rec.alignment.rotation_udeg == round(rot * 1e6)
    # Table I / II figures in the report are the table's RoM cells.
    cell = report["table"]["aligned"]["range_of_motion"]
    assert cell["fmkpe_mm"] == pytest.approx(report["after"]["fmkpe_mm"])


def test_factory_from_motive_with_a_clock_offset_and_failing_limits(
        captures: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    set_file = tmp_path / "set.json"
    set_file.write_text(DEFAULT_MARKER_SET.read_text().replace('"asset": ""',
                                                               '"asset": "Glove"'))
    out = tmp_path / "calib.pb"
    status = main(["calibrate", "factory", "--glove", str(captures["a"]), "--mocap",
                   str(captures["a_offset_csv"]), "--marker-set", str(set_file), "--glove-id",
                   GLOVE_ID, "--out", str(out), "--limits", "max_fmkpe_mm=0.1", "--quiet"])
    stdout, stderr = capsys.readouterr()
    assert status == 1
    assert "FAIL: fmkpe_mm after alignment" in stderr and "max_fmkpe_mm 0.1 mm" in stderr
    assert "clock: xcorr, offset +3" in stdout  # ~350 ms (21 frames late)
    assert not out.exists()
    (entry,) = _log(tmp_path / "station_log.jsonl")
    assert entry["passed"] is False and entry["calibration_id"] is None
    assert any("max_fmkpe_mm" in f for f in entry["failures"])
    assert 330 < entry["time_offset_ms"] < 370


def test_transfer_reports_the_difference(factory: tuple[Path, int, str, str],
                                         captures: dict[str, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = factory[0]
    report = tmp_path / "transfer.json"
    log = tmp_path / "log.jsonl"
    status = main(["calibrate", "transfer", "--calibration", str(out / "calib.pb"), "--glove",
                   str(captures["b"]), "--mocap", str(captures["b_c3d"]), "--log", str(log),
                   "--report", str(report), "--quiet"])
    stdout, _ = capsys.readouterr()
    assert status == 0
    assert "Transferred" in stdout and "against its own alignment" in stdout
    s = json.loads(report.read_text())
    assert s["paired_frames"] > 100
    diff = s["difference_fmkpe_mm"]
    assert diff == pytest.approx(s["transferred"]["fmkpe_mm"] - s["after"]["fmkpe_mm"],
                                 abs=0.05)
    (entry,) = _log(log)
    assert entry["kind"] == "transfer" and entry["difference_fmkpe_mm"] == diff
    assert entry["glove_id"] == GLOVE_ID


def _no_outputs(tmp_path: Path) -> None:
    assert not (tmp_path / "calib.pb").exists()
    assert not (tmp_path / "station_log.jsonl").exists()


def _factory(captures: dict[str, Path], tmp_path: Path, glove: Path, mocap: Path,
             *extra: str) -> int:
    return main(["calibrate", "factory", "--glove", str(glove), "--mocap", str(mocap),
                 "--glove-id", GLOVE_ID, "--out", str(tmp_path / "calib.pb"), "--quiet",
                 *extra])


def test_markers_that_do_not_match_the_set(captures: dict[str, Path], tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    text = captures["a_csv"].read_text().replace("ring_distal", "RRING3")
    bad = tmp_path / "bad.csv"
    bad.write_text(text)
    assert _factory(captures, tmp_path, captures["a"], bad) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fiberhand: error: bad.csv does not match")
    assert "missing 1 label(s) of the marker set: ring_distal" in err
    assert "1 label(s) not in the marker set: RRING3" in err
    _no_outputs(tmp_path)


def test_a_session_without_a_range_of_motion(captures: dict[str, Path], tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    manip = rewrite_phase(captures["a"], tmp_path / "manip.mcap", "manipulation")
    assert _factory(captures, tmp_path, manip, captures["a_c3d"]) == 2
    assert "'manipulation' recording" in capsys.readouterr().err
    _no_outputs(tmp_path)


def test_wrong_axes_and_bad_arguments(captures: dict[str, Path], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    assert _factory(captures, tmp_path, captures["a"], captures["a_csv"], "--up", "z") == 2
    assert "pass --up y" in capsys.readouterr().err
    assert _factory(captures, tmp_path, captures["a"], captures["a_c3d"], "--limits",
                    "no_such=1") == 2
    assert "limit 'no_such=1'" in capsys.readouterr().err
    assert _factory(captures, tmp_path, captures["a"], tmp_path / "none.c3d") == 2
    assert "none.c3d does not exist" in capsys.readouterr().err
    _no_outputs(tmp_path)


def test_the_device_takes_its_own_glove_and_refuses_another(
        factory: tuple[Path, int, str, str], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    record = factory[0] / "calib.pb"
    key = tmp_path / "station.key"
    key.write_text(STATION_KEY.hex() + "\n")
    own = SimDevice(tmp_path / "own.bin", GLOVE_ID, STATION_KEY)
    try:
        port = ["device", "--port", own.url, "--quiet"]
        assert main([*port, "write-calib", str(record), "--station-key", str(key)]) == 0
        assert main([*port, "verify", str(record)]) == 0
        assert "verified" in capsys.readouterr().out
    finally:
        own.stop()
    other = SimDevice(tmp_path / "other.bin", "FH-L1-0099", STATION_KEY)
    try:
        port = ["device", "--port", other.url, "--quiet"]
        assert main([*port, "write-calib", str(record), "--station-key", str(key)]) == 2
        assert "another glove" in capsys.readouterr().err
        assert main([*port, "read-calib", str(tmp_path / "back.pb")]) == 2
        assert "no calibration" in capsys.readouterr().err
    finally:
        other.stop()
