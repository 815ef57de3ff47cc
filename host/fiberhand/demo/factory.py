"""The demo's factory station: ``fiberhand calibrate factory`` on one simulated session's C3D.

The station runs as its command line, in a subprocess, beside the demo's
base pass (it needs nothing the pass computes; both are CPU-bound on
separate processes), with our registration method (``--method
fiberhand``). Its outputs land in ``<out>/calibration``: the calibration
record (``factory.calib.pb``), the station's report
(``factory_report.json``), its log line (``station_log.jsonl``) and what it
printed (``station.txt``). The demo then takes the record's tunnel tables
as the aligned tables of every later stage and flashes the record itself.
The demo is not a factory line: when the station says FAIL (exit status 1)
it goes on with the record the station rejected (``--rejected-out``,
``factory.rejected.calib.pb``: the corrections within the tunnel limits,
CAD for the others) and reports the verdict and its one-line reason.

`calibration_summary` is the ``calibration`` section of summary.json: the
alignment found, the C3D it came from, and the transfer of that alignment
to the other sessions (`TransferScore`: F.MKPE with the factory alignment
minus with the session's own, paired per frame, as ``fiberhand calibrate
transfer`` does).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shlex
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fiberhand.glove import Glove
from fiberhand.reference.session import RegistrationMethod
from fiberhand.registration import TunnelTable
from fiberhand.station.workflow import (
    IDENTITY,
    PairedDifference,
    StationLimits,
    Transform,
    read_calibration_tables,
    tunnel_move_mm,
)

FloatArray = NDArray[np.float64]
#: The glove id the demo's station writes and its x86 device is provisioned with.
GLOVE_ID = "FH-DEMO-0001"
STATION_ID = "demo-station"


class DemoStageError(RuntimeError):
    """A stage of the demo could not finish; the message says which and why."""


@dataclass(frozen=True)
class FactoryRun:
    """The station's outputs, read back: its record, or the one it rejected (FAIL)."""

    record: bytes
    tables: dict[str, TunnelTable]  # as stored in the record
    report: dict[str, Any]  # the station's summary (``--report``)
    files: dict[str, Path]  # calibration, rejected, report, log, output
    c3d: Path
    glove_recording: Path
    command: str
    passed: bool = True  # the station's verdict; False: ``record`` is the rejected one
    method: RegistrationMethod = "fiberhand"

    @property
    def record_file(self) -> Path:
        """Where ``record`` is: the calibration, or the rejected record when it failed."""
        return self.files["calibration" if self.passed else "rejected"]


class FactoryStation:
    """``fiberhand calibrate factory`` started in the background; `wait` for its record.

    Use as a context manager: leaving the block early (a later stage failed)
    stops the station.
    """

    def __init__(self, out: Path, glove_recording: Path, c3d: Path,
                 limits: StationLimits, method: RegistrationMethod = "fiberhand") -> None:
        folder = out / "calibration"
        folder.mkdir(parents=True, exist_ok=True)
        self.method = method
        self.files = {"calibration": folder / "factory.calib.pb",
                      "rejected": folder / "factory.rejected.calib.pb",
                      "report": folder / "factory_report.json",
                      "log": folder / "station_log.jsonl", "output": folder / "station.txt"}
        for path in self.files.values():
            path.unlink(missing_ok=True)  # nothing stale passes for this run's result
        self.c3d, self.glove_recording = c3d, glove_recording
        f = self.files
        self.args = ["calibrate", "factory", "--glove", str(glove_recording), "--mocap", str(c3d),
                     "--glove-id", GLOVE_ID, "--station-id", STATION_ID,
                     "--out", str(f["calibration"]), "--log", str(f["log"]),
                     "--report", str(f["report"]), "--method", method,
                     "--rejected-out", str(f["rejected"]),
                     "--limits", *(f"{k}={v}" for k, v in dataclasses.asdict(limits).items())]
        self._output = f["output"].open("w", encoding="utf-8")
        self.proc = subprocess.Popen([sys.executable, "-m", "fiberhand", *self.args],
                                     stdout=self._output, stderr=subprocess.STDOUT)

    def __enter__(self) -> FactoryStation:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._output.close()

    def wait(self) -> FactoryRun:
        """The station's record, or on FAIL the record it rejected (``passed`` False);
        `DemoStageError` in words when it wrote neither (bad input, a crash)."""
        code = self.proc.wait()
        self._output.close()
        text = self.files["output"].read_text(encoding="utf-8")
        lines = [ln for ln in text.splitlines() if ln.strip()]
        if code == 1 and not self.files["rejected"].is_file():
            fail = next((ln for ln in lines if ln.startswith("FAIL")), "FAIL")
            raise DemoStageError(f"the factory calibration of {self.glove_recording.name} did not "
                                 f"pass and left no rejected record ({fail}); see "
                                 f"{self.files['output']}")
        if code not in (0, 1):
            raise DemoStageError(f"fiberhand calibrate factory stopped with exit status {code}: "
                                 f"{lines[-1] if lines else 'no output'}")
        passed = code == 0
        path = self.files["calibration" if passed else "rejected"]
        record = path.read_bytes()
        tables, _ = read_calibration_tables(record, path.name)
        report = json.loads(self.files["report"].read_text(encoding="utf-8"))
        return FactoryRun(record, tables, report, dict(self.files), self.c3d,
                          self.glove_recording, "fiberhand " + shlex.join(self.args), passed,
                          self.method)


@dataclass(frozen=True)
class TransferScore:
    """One session's range of motion: F.MKPE with the factory alignment and with its own."""

    session: str
    factory_fmkpe_mm: FloatArray  # (G,) NaN where unscored
    own_fmkpe_mm: FloatArray
    own_applied: dict[str, bool]  # which of the session's own corrections were applied

    def as_dict(self) -> dict[str, Any]:
        d = PairedDifference.of(self.factory_fmkpe_mm, self.own_fmkpe_mm)
        some = d.frames > 0
        return {"difference_mm": d.mean_mm if some else None,
                "abs_difference_mm": d.mean_abs_mm if some else None,
                "paired_frames": d.frames,
                "factory_alignment_fmkpe_mm": d.a_mean_mm if some else None,
                "own_alignment_fmkpe_mm": d.b_mean_mm if some else None,
                "own_alignment_applied": self.own_applied}


def calibration_summary(run: FactoryRun, glove: Glove, truth_bias: Mapping[str, Transform],
                        transfers: list[TransferScore]) -> dict[str, Any]:
    """summary.json's ``calibration`` section (module docstring).

    ``truth_bias``: the simulator's tunnel bias per digit (CAD -> true), for one
    diagnostic only: how far the stored tunnels are from the true ones.
    """
    rep = run.report
    per_digit = rep["alignment"]["per_digit"]
    vs_truth = {}
    for d, table in run.tables.items():
        stored = table.alignment if table.alignment is not None else IDENTITY
        vs_truth[d] = {"cad_mm": tunnel_move_mm(glove, d, IDENTITY, truth_bias[d]),
                       "stored_mm": tunnel_move_mm(glove, d, stored, truth_bias[d])}
    scored = [t.as_dict() for t in transfers]
    diffs = [s["difference_mm"] for s in scored if s["difference_mm"] is not None]
    return {
        "c3d": str(run.c3d),
        "glove_recording": str(run.glove_recording),
        "command": run.command,
        "method": rep["method"],
        "verdict": rep["verdict"], "passed": rep["passed"], "reason": rep["reason"],
        "failures": rep["failures"],
        # What every later stage used and the device holds: the station's record, or on
        # FAIL the record it rejected (the demo goes on; a factory would not).
        "record": "calibration" if run.passed else "rejected",
        "record_file": str(run.record_file),
        "files": {k: str(v) for k, v in run.files.items()},
        "glove_id": rep["glove_id"], "station_id": rep["station_id"],
        "calibration_id": hashlib.sha256(run.record).hexdigest(),
        "seconds": rep["seconds"],  # the station's own run
        "time_sync": rep["inputs"]["time_sync"],
        "range_of_motion_frames": rep["inputs"]["range_of_motion"]["frames"],
        "scope": rep["alignment"]["scope"],
        "rotation_deg": {d: v["rotation_deg"] for d, v in per_digit.items()},
        "translation_mm": {d: v["translation_mm"] for d, v in per_digit.items()},
        "displacement_mm": {d: v["displacement_mm"] for d, v in per_digit.items()},
        "sigma_mm": {d: v["sigma_mm"] for d, v in per_digit.items()},
        "applied": {d: v["applied"] for d, v in per_digit.items()},
        "marker_rms_mm": {"before": rep["alignment"]["rms_before_mm"],
                          "after": rep["alignment"]["rms_after_mm"]},
        "markers_used": rep["alignment"]["n_pairs"],
        "markers_rejected": rep["alignment"]["n_rejected"],
        "station_figures": {"before": rep["before"], "after": rep["after"]},
        "limits": rep["limits"],
        "tunnel_vs_truth_mm": vs_truth,
        "transfer_difference_mm": float(np.mean(diffs)) if diffs else None,
        "transfer": {t.session: s for t, s in zip(transfers, scored, strict=True)},
    }
