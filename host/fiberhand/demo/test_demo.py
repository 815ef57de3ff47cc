"""The demo end to end on a small dataset: outputs, keys, plots, and the errors in words.

The small demo's station is made to fail (every tunnel correction beyond a zero rotation
limit): the demo is not a factory line, so it goes on with the record the station rejected
and reports the verdict; a passing station is run on its own below.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from fiberhand.cli import main
from fiberhand.demo import DemoConfig, DemoStageError, run_demo
from fiberhand.demo.factory import FactoryStation
from fiberhand.glove import DIGITS, load_glove
from fiberhand.registration import build_tunnel_tables
from fiberhand.simulator.data import data_file
from fiberhand.simulator.dataset import DatasetConfig
from fiberhand.station import StationLimits
from fiberhand.station.workflow import read_calibration_tables

WAVE = data_file("motion/leap/wave_hand11_right.npz")
#: 11 s: the range of motion up to the pinky's pinch, the least the station accepts
#: (every finger's loop markers must travel).
#: A zero rotation limit: no correction is applied, so the station says FAIL.
REJECT_ALL = StationLimits(tunnel_rotation_deg=0.0)
TINY = DemoConfig(dataset=DatasetConfig(motion_files=(WAVE,), n_subjects=1, n_sessions=2,
                                        seed=2, max_seconds=11.0), workers=2,
                  station_limits=REJECT_ALL)
CELL_KEYS = {"fiber_to_marker_mm", "mkpe_mm", "fmkpe_mm", "per_finger_fmkpe_mm"}


def _finite_cell(cell: dict) -> None:
    """A Table I cell with frames and finite figures (JSON null would be an undefined mean)."""
    assert set(cell) >= CELL_KEYS and cell["n_frames"] > 0
    for key in ("fiber_to_marker_mm", "mkpe_mm", "fmkpe_mm"):
        assert 0.0 < cell[key] < 100.0, key
    assert list(cell["per_finger_fmkpe_mm"]) == list(DIGITS)
    assert all(v is not None and 0.0 < v < 100.0 for v in cell["per_finger_fmkpe_mm"].values())


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("demo")
    return out, run_demo(out, TINY)


def test_summary_has_the_documented_keys(tiny) -> None:
    out, result = tiny
    summary = json.loads((out / "summary.json").read_text())
    assert summary == json.loads(json.dumps(result.summary))
    assert summary["methods"]["reference"] == "fiberhand"
    assert summary["methods"]["paper_method"] == summary["methods"]["firmware"] == "paper"
    assert summary["methods"]["station"] == "fiberhand"
    for section, conditions in (("reference", {"base", "aligned", "oracle"}),
                                ("paper_method", {"base", "aligned"})):
        for condition in conditions:
            for phase in ("range_of_motion", "manipulation"):
                _finite_cell(summary[section][condition][phase])
        assert set(summary[f"{section}_pooled"]) == conditions
    # The two methods register differently: the same frames, other figures.
    ours, paper = (summary[s]["base"]["range_of_motion"] for s in ("reference", "paper_method"))
    assert ours["n_frames"] == paper["n_frames"] and ours["fmkpe_mm"] != paper["fmkpe_mm"]
    assert set(summary["paper_method_recordings"]["base"]) == set(summary["recordings"]["base"])
    ds = summary["dataset"]
    assert len(ds["subjects"]) == 1 and ds["n_sessions"] == 2 and ds["motion_files"] == [
        WAVE.name]
    cal = summary["calibration"]
    assert Path(cal["c3d"]) == out / "sessions" / "S00_session0_range_of_motion.c3d"
    for key in ("rotation_deg", "translation_mm", "applied", "tunnel_vs_truth_mm"):
        assert list(cal[key]) == list(DIGITS)
    # The station failed (nothing applied), wrote no calibration, and the demo went on
    # with the record it rejected: the nominal tables, so the aligned rows are the base ones.
    assert cal["verdict"] == "FAIL" and cal["passed"] is False and cal["record"] == "rejected"
    assert cal["method"] == "fiberhand" and not any(cal["applied"].values())
    assert cal["reason"].startswith("no tunnel correction applied: all 5 beyond the tunnel "
                                    "limits (0 deg, 3 mm)") and "\n" not in cal["reason"]
    assert not Path(cal["files"]["calibration"]).exists()
    record = Path(cal["record_file"]).read_bytes()
    assert Path(cal["record_file"]) == Path(cal["files"]["rejected"])
    assert hashlib.sha256(record).hexdigest() == cal["calibration_id"]
    tables, _ = read_calibration_tables(record)
    nominal = build_tunnel_tables(load_glove(), 3)
    assert all(tables[d].to_bytes() == nominal[d].to_bytes() for d in DIGITS)
    for section in ("reference", "paper_method"):
        assert summary[section]["aligned"] == summary[section]["base"]
    # So the station gained nothing; the true tunnels (another table) give another figure.
    for phase in ("range_of_motion", "manipulation"):
        base_f = summary["reference"]["base"][phase]["fmkpe_mm"]
        oracle_f = summary["reference"]["oracle"][phase]["fmkpe_mm"]
        assert cal["gain_mm"][phase] == 0.0 and oracle_f != base_f
        assert cal["oracle_gain_mm"][phase] == pytest.approx(base_f - oracle_f)
        assert cal["gain_fraction_of_oracle"][phase] in (None, 0.0)
    report = json.loads(Path(cal["files"]["report"]).read_text())
    assert report["verdict"] == "FAIL" and report["reason"] == cal["reason"]
    assert report["method"] == "fiberhand" and report["inputs"]["mocap_format"] == "c3d"
    assert report["alignment"]["per_digit"]["index"]["rotation_deg"] == \
        cal["rotation_deg"]["index"]
    assert f"FAIL: {cal['reason']}" in Path(cal["files"]["output"]).read_text()
    # One other session, so the transfer figure is that session's paired difference.
    assert list(cal["transfer"]) == ["S00_session1"]
    moved = cal["transfer"]["S00_session1"]
    assert moved["paired_frames"] > 0
    assert cal["transfer_difference_mm"] == pytest.approx(
        moved["factory_alignment_fmkpe_mm"] - moved["own_alignment_fmkpe_mm"])
    assert len(summary["recordings"]["base"]) == 4
    fw = summary["firmware"]
    for phase in ("range_of_motion", "manipulation"):
        assert fw[phase]["n_frames"] == summary["reference"]["aligned"][phase]["n_frames"]
        assert fw[phase]["fmkpe_mm"] is not None
    assert fw["glove_frames"] == ds["glove_frames"] and fw["x86_replay_us_per_frame"] > 0
    assert fw["method"] == "paper"
    truth = summary["truth"]
    assert set(truth) == {"base", "aligned", "oracle", "firmware", "mocap_reference",
                          "mocap_reference_all_digits", "paper_method"}
    assert set(truth["paper_method"]) == {"base", "aligned"}
    for source in [*(v for k, v in truth.items() if k != "paper_method"),
                   *truth["paper_method"].values()]:
        for phase in ("range_of_motion", "manipulation"):
            assert source[phase]["n_frames"] > 0
            assert 0.0 < source[phase]["mkpe_mm"] < 100.0
            assert 0.0 < source[phase]["fmkpe_mm"] < 100.0
    # Each don's skeleton was calibrated from its range of motion, closer to the true bones
    # than the scaled model.
    assert len(summary["skeleton"]) == 2
    for sk in summary["skeleton"].values():
        assert sk["lengths_calibrated"] == 19
        assert sk["length_error_mm"]["rms"] < sk["model_length_error_mm"]["rms"]
    fid = summary["fidelity"]
    assert set(fid) >= {"fingertip_diff_mm_p99", "fingertip_diff_mm_max",
                        "registration_index_agreement"}
    assert fid["frames_compared"] > 0 and 0.0 <= fid["registration_index_agreement"] <= 1.0
    # The firmware implements the paper method: its fidelity is held against the paper
    # method's reference, and its rows sit at that reference, not at ours.
    assert fid["method"] == "paper" and fid["fingertip_diff_mm_p50"] < 0.01
    for phase in ("range_of_motion", "manipulation"):
        paper_f = summary["paper_method"]["aligned"][phase]["fmkpe_mm"]
        ours_f = summary["reference"]["aligned"][phase]["fmkpe_mm"]
        assert abs(fw[phase]["fmkpe_mm"] - paper_f) < 0.05 < abs(fw[phase]["fmkpe_mm"] - ours_f)
    # The station's record as a factory write, then each of the two dons as a user-level
    # write; every frame over the link equals fh_replay's.
    dv = summary["device"]
    assert dv["calibration_writes"] == 3 and dv["factory_writes"] == 1
    assert dv["frames_replayed"] == ds["glove_frames"] == dv["frames_identical_to_fh_replay"]
    assert dv["device_counters"]["frames_solved"] > 0
    assert dv["device_counters"]["commands_refused"] == 0
    log = Path(dv["log"]).read_text()
    assert log.count("write-calib") == 3 and log.count("--station-key") == 1
    assert f"verify {cal['record_file']}" in log


def test_tables_plots_and_recordings_are_written(tiny) -> None:
    out, result = tiny
    assert "Table I" in result.tables and "Table II" in result.tables
    lines = result.tables.splitlines()
    for title in ("Base", "Tunnel Aligned", "True Tunnels", "Paper: Base", "Paper: Aligned",
                  "Firmware (x86)"):
        rows = [ln for ln in lines if ln.startswith(f"{title}  ")]  # padded: a table row
        assert len(rows) == 2, title  # one in each table
    # The caption says which row is which method, and what the firmware is held against.
    assert "our method" in result.tables and "it said FAIL" in result.tables
    assert "checked against the Paper: Aligned row" in result.tables
    assert (out / "tables.txt").read_text().strip() == result.tables.strip()
    for name in ("landmark_error_histograms.png", "fingertip_error_traces.png",
                 "hand_pose.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(list((out / "sessions").glob("*.mcap"))) == 4
    assert (out / "sessions" / "manifest.json").is_file()


def test_a_passing_station_gives_the_demo_its_record(tiny) -> None:
    """Limits nothing exceeds: PASS, the record at --out (none rejected), our method."""
    out, _ = tiny
    rom = out / "sessions" / "S00_session0_range_of_motion.mcap"
    loose = StationLimits(tunnel_rotation_deg=180.0, tunnel_displacement_mm=1e3,
                          max_fmkpe_mm=1e3, max_fiber_to_marker_mm=1e3,
                          max_fmkpe_increase_mm=1e3, max_alignment_sigma_mm=1e3)
    with FactoryStation(out / "good", rom, rom.with_suffix(".c3d"), loose) as station:
        run = station.wait()
    assert run.passed and run.record_file == run.files["calibration"]
    assert not run.files["rejected"].exists()
    assert run.report["verdict"] == "PASS" and run.report["method"] == "fiberhand"
    assert run.report["reason"].startswith("5 of 5 tunnel corrections applied")
    assert hashlib.sha256(run.record).hexdigest() == run.report["calibration_id"]
    assert "--method fiberhand" in run.command


def test_a_station_that_writes_no_calibration_stops_the_demo_in_words(tiny) -> None:
    out, _ = tiny
    rom = out / "sessions" / "S00_session0_range_of_motion.mcap"
    with FactoryStation(out / "bad", rom, out / "none.c3d", StationLimits()) as station, \
            pytest.raises(DemoStageError, match="none.c3d does not exist"):
        station.wait()
    assert not (out / "bad" / "calibration" / "factory.calib.pb").exists()


def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--out", str(tmp_path), "--motion", str(tmp_path / "none.npz")]) == 2
    assert "none.npz does not exist" in capsys.readouterr().err
    assert main(["simulate", "--out", str(tmp_path), "--disable", "no_such_source"]) == 2
    assert "unknown error source 'no_such_source'" in capsys.readouterr().err
    assert main(["simulate", "--out", str(tmp_path), "--set", "wavelength_noise_pm"]) == 2
    assert "NAME=VALUE" in capsys.readouterr().err
