"""`fiberhand calibrate factory / transfer` end to end on simulated captures, the verdict
(FAIL when nothing is applied or the estimate is ill-conditioned), the error cases (nothing
written), and the record on the x86 device (fiberhand-fw-sim)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.alignment import AlignmentFrame, TunnelAlignment
from fiberhand.cli import main
from fiberhand.device.simdevice import SimDevice
from fiberhand.glove import DIGITS, load_glove
from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb
from fiberhand.registration import build_tunnel_tables
from fiberhand.station.conftest import rewrite_phase
from fiberhand.station.markerset import DEFAULT_MARKER_SET
from fiberhand.station.workflow import alignment_uncertainty_mm, read_calibration_tables

GLOVE_ID = "FH-L1-0007"
STATION_KEY = bytes(range(7, 39))
#: The 4 s test capture (the fist alone) pins the tunnels down to 0.4-2.8 mm (1-sigma)
#: only, and its estimates move them 3.4-17 mm: the passing run allows 5 mm of sigma and
#: 4 mm of move (middle and ring then apply); the defaults (1 mm, 3 mm) fail it as
#: ill-conditioned with nothing applied (below). These tests are about the workflow on
#: a PASS, not the estimate (the demo measures that).
LOOSE = ("max_alignment_sigma_mm=5", "tunnel_displacement_mm=4")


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
                       "--out", str(out / "calib.pb"), "--report", str(out / "report.json"),
                       "--rejected-out", str(out / "rejected.pb"), "--limits", *LOOSE])
    return out, status, so.getvalue(), se.getvalue()


def _log(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_factory_writes_a_record_a_log_line_and_the_tables(factory: tuple[Path, int, str, str],
                                                           captures: dict[str, Path]) -> None:
    out, status, stdout, stderr = factory
    assert status == 0, stderr
    assert "Table I" in stdout and "Table II" in stdout
    assert re.search(r"^PASS: [1-5] of 5 tunnel corrections applied \(.+\), every limit met; "
                     r"calibration ", stdout, re.M)
    assert "registration method fiberhand" in stdout  # the default method, said
    assert "register (nominal tunnels, fiberhand method)" in stderr  # progress
    assert not (out / "rejected.pb").exists()  # only a failing calibration leaves one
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
    assert entry["verdict"] == report["verdict"] == "PASS"
    assert entry["method"] == report["method"] == report["alignment"]["method"] == "fiberhand"
    assert entry["reason"] == report["reason"] and report["reason"] in stdout
    assert report["rejected_calibration_id"] is None
    for v in report["alignment"]["per_digit"].values():
        assert 0.0 < v["sigma_mm"] <= 5.0  # within the limit this run was given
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
    # Provenance: the largest applied correction (0 when none applied: not a PASS).
    assert applied
    rot = max((v["rotation_deg"] for v in applied.values()), default=0.0)
    assert rec.alignment.rotation_udeg == round(rot * 1e6)
    # Table I / II figures in the report are the table's RoM cells.
    cell = report["table"]["aligned"]["range_of_motion"]
    assert cell["fmkpe_mm"] == pytest.approx(report["after"]["fmkpe_mm"])


def test_factory_from_motive_with_a_clock_offset_and_failing_limits(
        captures: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The paper's method, on the Motive export: the limits fail it, as the log says."""
    set_file = tmp_path / "set.json"
    set_file.write_text(DEFAULT_MARKER_SET.read_text().replace('"asset": ""',
                                                               '"asset": "Glove"'))
    out = tmp_path / "calib.pb"
    status = main(["calibrate", "factory", "--glove", str(captures["a"]), "--mocap",
                   str(captures["a_offset_csv"]), "--marker-set", str(set_file), "--glove-id",
                   GLOVE_ID, "--out", str(out), "--limits", "max_fmkpe_mm=0.1", "--quiet",
                   "--method", "paper"])
    stdout, stderr = capsys.readouterr()
    assert status == 1
    assert stderr.startswith("FAIL: ") and stderr.count("\n") == 1  # one line
    assert re.search(r"fmkpe_mm after alignment \d+\.\d\d mm > max_fmkpe_mm 0.1 mm", stderr)
    assert "clock: xcorr, offset +3" in stdout  # ~350 ms (21 frames late)
    assert "registration method paper" in stdout
    assert not out.exists()
    (entry,) = _log(tmp_path / "station_log.jsonl")
    assert entry["passed"] is False and entry["calibration_id"] is None
    assert entry["verdict"] == "FAIL" and entry["method"] == "paper"
    assert stderr == f"FAIL: {entry['reason']}\n"
    assert any("max_fmkpe_mm" in f for f in entry["failures"])
    assert 330 < entry["time_offset_ms"] < 370


def test_a_calibration_that_applies_nothing_fails_and_says_why(
        captures: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Every correction beyond a zero rotation limit: the figures pass, the calibration does
    not (it would change nothing); with the default conditioning limit the thumb's 4 s
    estimate fails too. One line says both; the rejected record holds the CAD tables."""
    out, rejected, report = tmp_path / "calib.pb", tmp_path / "rejected.pb", tmp_path / "r.json"
    status = main(["calibrate", "factory", "--glove", str(captures["a"]), "--mocap",
                   str(captures["a_c3d"]), "--glove-id", GLOVE_ID, "--out", str(out),
                   "--limits", "tunnel_rotation_deg=0", "--rejected-out", str(rejected),
                   "--report", str(report), "--quiet"])
    stdout, stderr = capsys.readouterr()
    assert status == 1 and not out.exists()
    (line,) = stderr.splitlines()
    assert line.startswith("FAIL: no tunnel correction applied: all 5 beyond the tunnel limits "
                           "(0 deg, 3 mm); ill-conditioned tunnel alignment (thumb ")
    assert line.endswith("1-sigma at the tunnel) > max_alignment_sigma_mm 1 mm")
    assert f"the rejected record in {rejected}" in stdout and "PASS" not in stdout
    s = json.loads(report.read_text())
    assert s["verdict"] == "FAIL" and line == f"FAIL: {s['reason']}"
    assert s["method"] == "fiberhand" and not any(
        v["applied"] for v in s["alignment"]["per_digit"].values())
    assert s["alignment"]["per_digit"]["thumb"]["sigma_mm"] > 1.0
    (entry,) = _log(tmp_path / "station_log.jsonl")
    assert entry["verdict"] == "FAIL" and entry["reason"] == s["reason"]
    assert s["before"] == s["after"]  # nothing applied: the same tables, the same figures
    record = rejected.read_bytes()
    assert hashlib.sha256(record).hexdigest() == s["rejected_calibration_id"]
    tables, _ = read_calibration_tables(record)
    nominal = build_tunnel_tables(load_glove(), 3)
    assert all(tables[d].to_bytes() == nominal[d].to_bytes() for d in DIGITS)


def _arc(radius_mm: float, rotation: Rotation, n: int = 60) -> np.ndarray:
    a = np.linspace(0.0, 1.5, n)
    return rotation.apply(np.stack([radius_mm * np.sin(a), radius_mm * (1 - np.cos(a)),
                                    np.zeros(n)], axis=1)) + [20.0, 0.0, 0.0]


def _frames(fibers: list[np.ndarray], noise_mm: float, seed: int) -> list[AlignmentFrame]:
    """Three markers on each fiber (its 15th, 30th and 45th points) with isotropic noise."""
    rng = np.random.default_rng(seed)
    return [AlignmentFrame({"index": f}, {"index": f[[15, 30, 45]]
                                          + rng.normal(0.0, noise_mm, (3, 3))})
            for f in fibers]


def test_the_alignment_uncertainty_sees_an_unobservable_motion() -> None:
    """Curved fibers in many poses pin the correction down (and twice the markers' noise
    doubles it); fibers all along one straight line cannot show a rotation about it:
    unbounded, so the station calls the estimate ill-conditioned."""
    glove = load_glove()
    ident = TunnelAlignment({"index": (np.eye(3), np.zeros(3))}, 1.0, 1.0, 0, 0)
    poses = Rotation.random(120, random_state=3)
    curved = [_arc(60.0, poses[k]) for k in range(120)]
    sigma = {noise: alignment_uncertainty_mm(glove, _frames(curved, noise, 5), ident,
                                             ["index"])["index"] for noise in (0.5, 1.0)}
    assert 0.0 < sigma[0.5] < 0.5
    assert sigma[1.0] / sigma[0.5] == pytest.approx(2.0, rel=0.15)
    line = np.stack([np.linspace(0.0, 150.0, 60), np.zeros(60), np.zeros(60)], axis=1)
    straight = alignment_uncertainty_mm(glove, _frames([line] * 120, 0.5, 5), ident,
                                        ["index"])
    assert math.isinf(straight["index"])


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
    assert s["method"] == "fiberhand" and "registration method fiberhand" in stdout
    (entry,) = _log(log)
    assert entry["kind"] == "transfer" and entry["difference_fmkpe_mm"] == diff
    assert entry["method"] == "fiberhand"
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
