"""`fiberhand demo`: the whole story on a simulated dataset, from factory to device.

Both registration methods run side by side (`reference.METHODS`): ours
("fiberhand", registration in the gratings' own domain: the ``reference``
rows and keys) and the paper's Algorithm 1 ("paper": ``paper_method``),
on the same recordings, tables and mocap references. The factory station
and the transfer use ours; the firmware implements the paper's, so its
rows and its fidelity are held against the paper method's reference.

1. Simulate (`simulate_dataset`): subjects x sessions x both phases, MCAP +
   C3D + manifest in ``<out>/sessions``.
2. The factory station (`fiberhand.demo.factory`): ``fiberhand calibrate
   factory --method fiberhand`` on the factory session's range-of-motion
   MCAP and its C3D export, in a subprocess beside step 3; its calibration
   record holds the aligned tunnel tables every later stage uses. When it
   says FAIL the demo goes on with the record it rejected (its tables: the
   corrections within the tunnel limits, CAD for the others) and reports
   the verdict.
3. Base pass, one task per session (a don): for its range-of-motion and
   manipulation recordings and each method, `register_session` on the
   glove's nominal tunnel tables (as stored), `calibrate_placement` on the
   range-of-motion recording (applied to both), `solve_session`; the mocap
   reference (`session_reference`) of both recordings once, fitted with the
   wearer's skeleton calibrated from the range-of-motion markers
   (`session_skeleton`), scores both methods (`score_session`). Every other
   session also estimates its own tunnel alignment from its range of motion
   registered with our method (as the station does), for the transfer figure.
4. Aligned pass on the record's tables: the same as 3 for both methods,
   against the same mocap references; every recording replayed through the
   x86 firmware (`replay_session`, ``fh_replay``) with the same tables, hand
   and the paper method's placement, scored the same way and compared frame
   by frame with the paper method's reference of this pass, whose arrays it
   shares (`fiberhand.firmware.fidelity`); and each other session's range of
   motion once more on its own alignment with our method (the transfer:
   F.MKPE with the factory session's alignment minus with its own).
   Then, for the evaluation only, our method once more on the simulator's
   true tunnel tables ("oracle": what a perfect alignment would give), the
   yardstick of the station's gain (``calibration.gain_mm`` against
   ``calibration.oracle_gain_mm``).
5. The device (`fiberhand.demo.device_link`): the station's record written
   to the x86 device process with ``fiberhand device write-calib`` (a
   factory write) and verified, then per don its wearer (a user-level
   write) and every recording replayed through the device over the link,
   held bit for bit against ``fh_replay``.
6. Tables I and II (both methods' base and aligned rows, the firmware's),
   the errors against the simulator's true pose, ``summary.json`` and the
   plots (our method's rows and the firmware's pose).

Only the recordings cross between stages: the glove side reads wavelength
frames, the evaluation reads mocap frames (the station reads the C3D); the
simulator's truth is used for the evaluation against the true pose
(``truth``) and diagnostics (``tunnel_vs_truth_mm``, the oracle pass on the
true tunnels, the self-calibration against the true hub seat), never by the
pipeline.
"""

from __future__ import annotations

import json
import os
import textwrap
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from fiberhand.alignment import TunnelAlignment, estimate_tunnel_alignment
from fiberhand.demo.device_link import DeviceDon, run_device_stage
from fiberhand.demo.factory import FactoryStation, TransferScore, calibration_summary
from fiberhand.demo.plots import PoseSnapshot
from fiberhand.evaluation import (
    EvaluationTable,
    SessionReference,
    SessionScores,
    TruthScores,
    score_against_truth,
    score_session,
    session_reference,
)
from fiberhand.evaluation.session import session_skeleton
from fiberhand.evaluation.skeleton import SkeletonCalibration, skeleton_lengths
from fiberhand.firmware import FrameComparison, compare_frames, replay_session, summarize
from fiberhand.firmware.replay import FirmwarePoses
from fiberhand.glove import DIGITS, Glove, HubPlacement, load_glove
from fiberhand.handmodel import N_LANDMARKS, scale_hand
from fiberhand.parallel import ProgressFn, advancer, run_tasks
from fiberhand.recording import read_session
from fiberhand.reference import calibrate_placement, register_session, solve_session
from fiberhand.reference.session import METHODS, RegistrationMethod
from fiberhand.registration import TunnelTable, build_tunnel_tables
from fiberhand.simulator.dataset import DatasetConfig, simulate_dataset, subjects
from fiberhand.simulator.motion import PHASES
from fiberhand.simulator.sensor import ErrorModel, glove_instance, session_state
from fiberhand.station.workflow import (
    StationLimits,
    aligned_tables,
    alignment_frames,
    as_stored,
    condition_run,
    judge_alignment,
)

FloatArray = NDArray[np.float64]
StageProgress = Callable[[str], ProgressFn | None]

#: Progress units per mocap frame of the marker fit, which costs about three
#: times a frame's registration or IK.
REFERENCE_WEIGHT = 3
#: Ours: the ``reference`` rows, the station, the transfer. The firmware's: the paper's.
OURS: RegistrationMethod = "fiberhand"
FIRMWARE_METHOD: RegistrationMethod = "paper"


@dataclass(frozen=True)
class DemoConfig:
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    multiplier: int = 3
    factory_session: tuple[int, int] = (0, 0)  # (subject, session) the station calibrates on
    #: What the station accepts (its tunnel limits also judge each session's own
    #: alignment in the transfer).
    station_limits: StationLimits = field(default_factory=StationLimits)
    workers: int | None = None


@dataclass(frozen=True)
class _FirmwareRun:
    """One recording through the x86 firmware, scored and held against the reference."""

    scores: SessionScores
    comparison: FrameComparison
    solved_disagreements: int
    not_converged: int
    seconds: float
    frames: int
    theta: FloatArray  # (G, 28), for the device stage's bit-for-bit check


@dataclass(frozen=True)
class _Recorded:
    """One recording's outcome in one condition (what a pass returns per recording)."""

    stem: str
    subject: int
    session: int
    phase: str
    method: RegistrationMethod
    scores: SessionScores
    registered_fraction: list[float]  # per digit, of glove frames
    shape_failed_fraction: list[float]
    ik_iterations_mean: float
    ik_converged_fraction: float
    register_ms_per_frame: float
    ik_ms_per_frame: float
    glove_frames: int
    firmware: _FirmwareRun | None  # on the paper method's recording (what it implements)
    #: source -> scores: the condition (prefixed "paper_" for the paper method), and on
    #: the paper method's recording "firmware", on ours "mocap_reference" (base pass)
    truth: dict[str, TruthScores]


@dataclass(frozen=True)
class _SessionPass:
    recordings: list[_Recorded]  # per phase and method
    references: dict[str, SessionReference]
    #: per method, self-calibrated on the range-of-motion recording
    placements: dict[RegistrationMethod, HubPlacement]
    hand_mm: tuple[float, float]  # the wearer's measured hand length and breadth
    own_alignment: TunnelAlignment | None = None  # base pass, sessions other than the factory's
    own_scores: SessionScores | None = None  # aligned pass: RoM on the session's own alignment
    snapshot: PoseSnapshot | None = None  # aligned pass, factory session: a manipulation frame
    skeleton: SkeletonCalibration | None = None  # base pass: the reference's hand
    skeleton_seconds: float = 0.0


def _paths(folder: Path, subject: int, session: int) -> dict[str, Path]:
    return {p: folder / f"S{subject:02d}_session{session}_{p}.mcap" for p in PHASES}


def _name(subject: int, session: int) -> str:
    return f"S{subject:02d}_session{session}"


@dataclass(frozen=True)
class _Task:
    """What one session's task does in a pass (module docstring, steps 3 and 4)."""

    subject: int
    session: int
    condition: str  # "base", "aligned" or "oracle"
    methods: tuple[RegistrationMethod, ...] = METHODS
    own_alignment: bool = False  # estimate the session's own alignment (base pass)
    own_tables: Mapping[str, TunnelTable] | None = None  # re-run RoM on them (aligned pass)
    firmware: bool = False
    snapshot: bool = False


def _session_pass(folder: Path, task: _Task, glove: Glove, tables: Mapping[str, TunnelTable],
                  references: Mapping[str, SessionReference] | None) -> _SessionPass:
    """Task: both recordings of one don in one condition, with each method."""
    recs = {p: read_session(path) for p, path in _paths(folder, task.subject,
                                                         task.session).items()}
    meta = recs["range_of_motion"].metadata
    shape = scale_hand(meta.hand_length_mm, meta.hand_breadth_mm)
    registered = {(m, p): register_session(data, glove.fiber, tables, method=m,
                                           progress=advancer())
                  for m in task.methods for p, data in recs.items()}
    placements = {m: calibrate_placement(registered[(m, "range_of_motion")], shape,
                                         glove.hub.placement) for m in task.methods}
    out: list[_Recorded] = []
    refs: dict[str, SessionReference] = {}
    own_alignment = own_scores = snapshot = None
    skeleton, skeleton_s = None, 0.0
    if references is None:  # the references are fitted with the wearer's own bones
        t0 = time.perf_counter()
        skeleton = session_skeleton(recs["range_of_motion"], glove, shape)
        skeleton_s = time.perf_counter() - t0
    for phase, session_data in recs.items():
        stem = f"{_name(task.subject, task.session)}_{phase}"
        if references is not None:
            ref = references[stem]
        else:  # once per recording, for both methods
            assert skeleton is not None
            ref = session_reference(session_data, glove, skeleton.shape,
                                    progress=advancer(REFERENCE_WEIGHT))
        refs[stem] = ref
        for method in task.methods:
            reg = registered[(method, phase)]
            posed = solve_session(reg, shape, placements[method], progress=advancer())
            scores = score_session(ref, reg.t_ns, reg.fibers_mm, reg.ok, posed.landmarks_mm)
            fw = None
            source = task.condition if method == OURS else f"paper_{task.condition}"
            truth = {source: score_against_truth(session_data, reg.t_ns, posed.landmarks_mm)}
            if references is None and method == OURS:  # the mocap's distance from the hand
                truth.update(_mocap_truth(session_data, ref))
            if task.firmware and method == FIRMWARE_METHOD:
                poses = replay_session(session_data, tables, shape, placements[method],
                                       fibers=True)
                fw = _firmware_run(poses, reg, posed, ref,
                                   next(iter(tables.values())).multiplier)
                truth["firmware"] = score_against_truth(session_data, poses.t_ns,
                                                        poses.solved_landmarks_mm)
                if task.snapshot and phase == "manipulation":
                    snapshot = _snapshot(stem, poses, fw.scores, ref)
            n_g = max(reg.t_ns.size, 1)
            out.append(_Recorded(
                stem, task.subject, task.session, phase, method, scores,
                [float(x) for x in reg.ok.mean(axis=0)],
                [float(x) for x in reg.shape_failed.mean(axis=0)],
                float(posed.iterations[np.isfinite(posed.theta[:, 0])].mean()),
                float(posed.converged.mean()), 1e3 * reg.seconds / n_g,
                1e3 * posed.seconds / n_g, int(reg.t_ns.size), fw, truth))
            if phase != "range_of_motion" or method != OURS:
                continue
            if task.own_alignment:  # as the station does: our method's registration
                try:
                    own_alignment = estimate_tunnel_alignment(alignment_frames(reg, ref),
                                                              DIGITS)
                except ValueError:  # too few markers: no transfer figure from this session
                    own_alignment = None
            if task.own_tables is not None:
                own_scores = condition_run(session_data, glove, shape, task.own_tables, ref,
                                           method=OURS, register_progress=advancer(),
                                           ik_progress=advancer()).scores
    return _SessionPass(out, refs, placements, (meta.hand_length_mm, meta.hand_breadth_mm),
                        own_alignment, own_scores, snapshot, skeleton, skeleton_s)


def _mocap_truth(session_data: Any, ref: SessionReference) -> dict[str, TruthScores]:
    """The mocap reference against the simulator's true pose: on the digits it scores (all
    markers seen), and on every digit."""
    ref_landmarks = np.array(
        [r.fit.landmarks if r.status == "ok" and r.fit is not None
         else np.full((N_LANDMARKS, 3), np.nan) for r in ref.references]
    ).reshape(-1, N_LANDMARKS, 3)
    valid = np.array([r.digit_valid if r.digit_valid.size else np.zeros(5, bool)
                      for r in ref.references], dtype=bool).reshape(-1, len(DIGITS))
    return {"mocap_reference": score_against_truth(session_data, ref.t_ns, ref_landmarks,
                                                   valid),
            "mocap_reference_all_digits": score_against_truth(session_data, ref.t_ns,
                                                              ref_landmarks)}


def _firmware_run(fw: FirmwarePoses, reg: Any, posed: Any, ref: SessionReference,
                  multiplier: int) -> _FirmwareRun:
    assert fw.fibers_mm is not None
    scores = score_session(ref, fw.t_ns, fw.fibers_mm, fw.fibers_ok, fw.solved_landmarks_mm)
    ref_solved = np.all(np.isfinite(posed.theta), axis=1)
    return _FirmwareRun(scores, compare_frames(reg, posed, fw, multiplier),
                        int(np.count_nonzero(ref_solved != fw.solved)),
                        int(np.count_nonzero(fw.solved & ~fw.converged)), fw.seconds,
                        int(fw.t_ns.size), fw.theta)


def _snapshot(stem: str, fw: FirmwarePoses, scores: SessionScores,
              ref: SessionReference) -> PoseSnapshot | None:
    """The firmware's pose and fibers at the manipulation frame of median F.MKPE among those
    with all five fibers and a fitted mocap reference (typical, not the best)."""
    assert fw.fibers_mm is not None
    where = {int(t): j for j, t in enumerate(ref.t_ns)}
    candidates = [g for g in np.flatnonzero(np.isfinite(scores.fmkpe_mm)
                                            & fw.fibers_ok.all(axis=1))
                  if (j := where.get(int(fw.t_ns[g]))) is not None
                  and ref.references[j].fit is not None]
    if not candidates:
        return None
    order = sorted(candidates, key=lambda g: scores.fmkpe_mm[g])
    g = int(order[len(order) // 2])
    r = ref.references[where[int(fw.t_ns[g])]]
    assert r.fit is not None
    return PoseSnapshot(stem, float(fw.t_ns[g] - fw.t_ns[0]) / 1e9, float(scores.fmkpe_mm[g]),
                        fw.landmarks_mm[g].copy(), fw.fibers_mm[g].copy(),
                        np.asarray(r.fit.landmarks, dtype=float).copy(),
                        np.array(list(r.markers_hub.values()), dtype=float).reshape(-1, 3))


def _rom(sp: _SessionPass) -> _Recorded:
    """Our method's range-of-motion recording."""
    return next(r for r in sp.recordings if r.phase == "range_of_motion" and r.method == OURS)


def _ours(sp: _SessionPass) -> list[_Recorded]:
    return [r for r in sp.recordings if r.method == OURS]


def _device_dons(sessions: Path, passes: Sequence[_SessionPass]) -> list[DeviceDon]:
    dons = []
    for sp in passes:
        runs = [(r, r.firmware) for r in sp.recordings if r.firmware is not None]
        if runs:
            first = runs[0][0]
            dons.append(DeviceDon(_name(first.subject, first.session),
                                  [sessions / f"{r.stem}.mcap" for r, _ in runs],
                                  sp.placements[FIRMWARE_METHOD], *sp.hand_mm,
                                  [fw.theta for _, fw in runs]))
    return dons


def _fidelity_summary(passes: Sequence[_SessionPass]) -> dict[str, Any]:
    runs = [r.firmware for sp in passes for r in sp.recordings if r.firmware is not None]
    fid = summarize([r.comparison for r in runs], sum(r.solved_disagreements for r in runs))
    return {"against": "the float reference with the paper method (what the firmware "
                       "implements) on the aligned tables, the same hand and placement",
            "method": FIRMWARE_METHOD, **fid.as_dict()}


def _firmware_timing(passes: Sequence[_SessionPass]) -> dict[str, Any]:
    runs = [r.firmware for sp in passes for r in sp.recordings if r.firmware is not None]
    frames = sum(r.frames for r in runs)
    return {"glove_frames": frames,
            "x86_replay_us_per_frame": 1e6 * sum(r.seconds for r in runs) / max(frames, 1),
            "not_converged_fraction": sum(r.not_converged for r in runs) / max(frames, 1)}


def _pass(folder: Path, config: DemoConfig, glove: Glove, tables: Mapping[str, TunnelTable],
          references: Mapping[str, SessionReference] | None, tasks: Sequence[_Task],
          total: int, progress: ProgressFn | None) -> list[_SessionPass]:
    return run_tasks(_session_pass, [(folder, t, glove, tables, references) for t in tasks],
                     total=total, workers=config.workers, progress=progress)


def _truth_summary(passes: Mapping[str, Sequence[_SessionPass]]) -> dict[str, Any]:
    """Per source and phase: MKPE and F.MKPE against the simulator's true pose, pooled over
    frames (the mocap reference's own row says how far the evaluation's "truth" is); the
    paper method's conditions under ``paper_method``."""
    pooled: dict[str, dict[str, list[TruthScores]]] = {}
    for results in passes.values():
        for sp in results:
            for rec in sp.recordings:
                for source, scores in rec.truth.items():
                    pooled.setdefault(source, {}).setdefault(rec.phase, []).append(scores)
    out: dict[str, Any] = {}
    for source, phases in pooled.items():
        out[source] = {}
        for phase, parts in phases.items():
            mkpe = np.concatenate([p.mkpe_mm for p in parts])
            fmkpe = np.concatenate([p.fmkpe_mm for p in parts])
            ok = np.isfinite(fmkpe)
            out[source][phase] = {"mkpe_mm": float(mkpe[ok].mean()) if ok.any() else None,
                                  "fmkpe_mm": float(fmkpe[ok].mean()) if ok.any() else None,
                                  "n_frames": int(ok.sum())}
    paper = {k.removeprefix("paper_"): out.pop(k) for k in list(out) if k.startswith("paper_")}
    return {**out, "paper_method": paper}


def _skeleton_summary(config: DatasetConfig, base: Sequence[_SessionPass]) -> dict[str, Any]:
    """Per don: the calibrated skeleton (fit, frames, time) and, as a diagnostic, its 19
    lengths against the simulated subject's true bones, beside the scaled model's."""
    true = {s.index: s.true_shape for s in subjects(config)}
    out: dict[str, Any] = {}
    for sp in base:
        cal = sp.skeleton
        if cal is None:
            continue
        first = _rom(sp)
        truth = skeleton_lengths(true[first.subject])
        err = skeleton_lengths(cal.shape) - truth
        err_model = skeleton_lengths(cal.model) - truth
        out[_name(first.subject, first.session)] = {
            "status": cal.status, "evaluations": cal.evaluations, "rms_mm": cal.rms_mm,
            "frames_per_digit": dict(zip(DIGITS, cal.digit_frames.tolist(), strict=True)),
            "lengths_calibrated": int(cal.calibrated.sum()), "seconds": sp.skeleton_seconds,
            "length_error_mm": {"max": float(np.abs(err).max()),
                                "rms": float(np.sqrt(np.mean(err**2)))},
            "model_length_error_mm": {"max": float(np.abs(err_model).max()),
                                      "rms": float(np.sqrt(np.mean(err_model**2)))},
        }
    return out


def _placement_difference(a: HubPlacement, b: HubPlacement) -> dict[str, float]:
    return {"rotation_deg": float(np.degrees(Rotation.from_matrix(
                a.rotation @ b.rotation.T).magnitude())),
            "translation_mm": float(np.linalg.norm(a.translation_mm - b.translation_mm))}


def _self_calibration_summary(glove: Glove, model: ErrorModel, manifest: Mapping[str, Any],
                              base: Sequence[_SessionPass]) -> dict[str, Any]:
    """Per don: the self-calibrated hub seat against the nominal one and the simulated truth."""
    seeds = {(r["subject"], r["session"]): r["session_seed"] for r in manifest["recordings"]}
    out = {}
    for sp in base:
        first = _rom(sp)
        key = f"S{first.subject:02d}"
        truth = session_state(glove, int(seeds[(key, first.session)]), model).placement
        ours, paper = sp.placements[OURS], sp.placements["paper"]
        out[f"{key}_session{first.session}"] = {
            "vs_nominal": _placement_difference(ours, glove.hub.placement),
            "vs_truth": _placement_difference(ours, truth),
            "truth_vs_nominal": _placement_difference(truth, glove.hub.placement),
            "paper_method": {"vs_nominal": _placement_difference(paper, glove.hub.placement),
                             "vs_truth": _placement_difference(paper, truth)},
        }
    return out


def _table(passes: Mapping[str, list[_SessionPass]]) -> EvaluationTable:
    """Ours as ``base`` / ``aligned``, the paper method's as ``paper_*``, the firmware's."""
    table = EvaluationTable()
    for condition, results in passes.items():
        for sp in results:
            for rec in sp.recordings:
                s = rec.scores
                scored = [(condition if rec.method == OURS else f"paper_{condition}", s)]
                if condition == "aligned" and rec.firmware is not None:
                    scored.append(("firmware", rec.firmware.scores))
                for cond, sc in scored:
                    for g in range(sc.t_ns.size):
                        table.add(cond, rec.phase, sc.fiber_to_marker_mm[g], sc.mkpe_mm[g],
                                  sc.fmkpe_mm[g], sc.per_finger_tip_mm[g])
    return table


def _alignment_gains(cells: Mapping[str, Any]) -> dict[str, Any]:
    """Our method's F.MKPE gain (base minus aligned, against the mocap reference) per phase,
    and the gain the true tunnels give (base minus oracle), with their ratio, from the
    table's ``to_dict()`` cells."""

    def gain(condition: str, phase: str) -> float | None:
        a, b = cells["base"][phase]["fmkpe_mm"], cells[condition][phase]["fmkpe_mm"]
        return None if a is None or b is None else a - b

    gains = {p: gain("aligned", p) for p in PHASES}
    oracle = {p: gain("oracle", p) for p in PHASES}
    fraction = {p: (g / o if g is not None and o is not None and o > 0 else None)
                for p, g, o in zip(PHASES, gains.values(), oracle.values(), strict=True)}
    return {"gain_mm": gains, "oracle_gain_mm": oracle, "gain_fraction_of_oracle": fraction}


def _recording_summary(rec: _Recorded) -> dict[str, Any]:
    s = rec.scores

    def mean(a: FloatArray) -> float | None:
        return float(np.nanmean(a)) if np.isfinite(a).any() else None

    return {
        "glove_frames": rec.glove_frames,
        "scored_frames": int(np.isfinite(s.fmkpe_mm).sum()),
        "fiber_to_marker_mm": mean(s.fiber_to_marker_mm), "mkpe_mm": mean(s.mkpe_mm),
        "fmkpe_mm": mean(s.fmkpe_mm),
        "registered_fraction": dict(zip(DIGITS, rec.registered_fraction, strict=True)),
        "shape_failed_fraction": dict(zip(DIGITS, rec.shape_failed_fraction, strict=True)),
        "ik_iterations_mean": rec.ik_iterations_mean,
        "ik_converged_fraction": rec.ik_converged_fraction,
        "register_ms_per_frame": rec.register_ms_per_frame,
        "ik_ms_per_frame": rec.ik_ms_per_frame,
        **({"firmware": _firmware_recording(rec.firmware)} if rec.firmware is not None else {}),
    }


def _firmware_recording(fw: _FirmwareRun) -> dict[str, Any]:
    s = fw.scores
    fmkpe = float(np.nanmean(s.fmkpe_mm)) if np.isfinite(s.fmkpe_mm).any() else None
    fid = summarize([fw.comparison], fw.solved_disagreements)
    return {"fmkpe_mm": fmkpe,
            "fingertip_diff_mm_max": _finite_or_none(fid.fingertip_diff_mm_max),
            "registration_flips": fid.registration_flips,
            "x86_replay_us_per_frame": 1e6 * fw.seconds / max(fw.frames, 1)}


def _finite_or_none(v: float) -> float | None:
    return v if np.isfinite(v) else None


@dataclass(frozen=True)
class DemoResult:
    summary: dict[str, Any]
    tables: str
    out_dir: Path
    files: list[Path]


def run_demo(out_dir: str | os.PathLike[str], config: DemoConfig | None = None, *,
             glove: Glove | None = None, stage_progress: StageProgress | None = None,
             ) -> DemoResult:
    """Run the demo (module docstring) into ``out_dir``; returns the summary and tables.

    ``stage_progress(label)`` gives the progress callback of each stage (or None).
    """
    cfg = config or DemoConfig()
    g = glove or load_glove()
    out = Path(out_dir)
    sessions = out / "sessions"
    started = time.perf_counter()
    ds = cfg.dataset
    sessions_all = [(i, k) for i in range(ds.n_subjects) for k in range(ds.n_sessions)]
    if cfg.factory_session not in sessions_all:
        raise ValueError(f"factory session {cfg.factory_session} is not in the dataset")

    def progress(label: str) -> ProgressFn | None:
        return stage_progress(label) if stage_progress is not None else None

    manifest = simulate_dataset(sessions, cfg.dataset, glove=g, workers=cfg.workers,
                                progress=progress("simulate"))
    frames = sum(r["frames"] for r in manifest["recordings"])
    glove_frames = sum(r["glove_frames"] for r in manifest["recordings"])
    t_sim = time.perf_counter() - started

    factory_paths = _paths(sessions, *cfg.factory_session)
    factory_rom = factory_paths["range_of_motion"]
    with FactoryStation(out, factory_rom, factory_rom.with_suffix(".c3d"),
                        cfg.station_limits, method=OURS) as station:
        station_progress = progress(f"factory station: fiberhand calibrate factory "
                                    f"{factory_rom.with_suffix('.c3d').name} (beside the base "
                                    f"pass; {station.files['output']})")
        if station_progress is not None:
            station_progress(0, 1)
        base_tables = as_stored(build_tunnel_tables(g, cfg.multiplier))
        t0 = time.perf_counter()
        base = _pass(sessions, cfg, g, base_tables, None,
                     [_Task(i, k, "base", own_alignment=(i, k) != cfg.factory_session)
                      for i, k in sessions_all],
                     2 * len(METHODS) * glove_frames + REFERENCE_WEIGHT * frames,
                     progress("reference (both methods), base tunnels"))
        t_base = time.perf_counter() - t0
        factory = station.wait()
        if station_progress is not None:
            station_progress(1, 1)
    refs = {k: v for sp in base for k, v in sp.references.items()}
    multiplier = next(iter(factory.tables.values())).multiplier
    own = {(i, k): (sp.own_alignment, judge_alignment(g, sp.own_alignment, cfg.station_limits))
           for (i, k), sp in zip(sessions_all, base, strict=True) if sp.own_alignment is not None}
    own_tables = {key: aligned_tables(g, alignment, verdicts, multiplier)
                  for key, (alignment, verdicts) in own.items()}
    rom_frames = {(r["subject"], r["session"]): r["glove_frames"] for r in manifest["recordings"]
                  if r["phase"] == "range_of_motion"}
    t0 = time.perf_counter()
    aligned = _pass(sessions, cfg, g, factory.tables, refs,
                    [_Task(i, k, "aligned", own_tables=own_tables.get((i, k)), firmware=True,
                           snapshot=(i, k) == cfg.factory_session) for i, k in sessions_all],
                    2 * len(METHODS) * glove_frames
                    + 2 * sum(rom_frames[(f"S{i:02d}", k)] for i, k in own_tables),
                    progress("reference (both methods) and firmware on the factory tables; "
                             "transfer"))
    t_aligned = time.perf_counter() - t0
    # Evaluation only: what a perfect tunnel alignment would give (the simulator's true
    # tunnels), the yardstick of the station's gain.
    truth_bias = glove_instance(g, int(manifest["glove"]["glove_seed"]), ds.model).tunnel_bias
    t0 = time.perf_counter()
    oracle = _pass(sessions, cfg, g,
                   as_stored(build_tunnel_tables(g, multiplier, alignment=dict(truth_bias))),
                   refs, [_Task(i, k, "oracle", methods=(OURS,)) for i, k in sessions_all],
                   2 * glove_frames, progress("reference (our method) on the true tunnels "
                                              "(evaluation only)"))
    t_oracle = time.perf_counter() - t0
    passes = {"base": base, "aligned": aligned, "oracle": oracle}
    table = _table(passes)
    cells, pooled = table.to_dict(), table.pooled()  # each an O(frames) summary: once
    transfers = [TransferScore(_name(i, k), _rom(sp).scores.fmkpe_mm, sp.own_scores.fmkpe_mm,
                               {d: v["applied"] for d, v in own[(i, k)][1].items()})
                 for (i, k), sp in zip(sessions_all, aligned, strict=True)
                 if sp.own_scores is not None]
    calibration = {**calibration_summary(factory, g, truth_bias, transfers),
                   **_alignment_gains(cells)}
    t0 = time.perf_counter()
    device = run_device_stage(out, _device_dons(sessions, aligned), factory,
                              progress("device: flash the calibration, replay over the link"))
    t_device = time.perf_counter() - t0

    summary: dict[str, Any] = {
        "dataset": {
            "description": "simulated: ANSUR II subjects wearing one simulated glove, the "
                           "paper's range-of-motion protocol and Leap recordings retargeted "
                           "to each subject (manipulation), interrogator and mocap lab "
                           "simulated with the error sources listed",
            "sessions_dir": str(sessions),
            "subjects": manifest["subjects"],
            "n_sessions": cfg.dataset.n_sessions,
            "motion_files": manifest["motion_files"],
            "seed": cfg.dataset.seed,
            "frames": frames,
            "glove_frames": glove_frames,
            "duration_s": sum(r["duration_s"] for r in manifest["recordings"]),
            "frames_with_occlusion": {
                p: float(np.mean([r["frames_with_occlusion"] for r in manifest["recordings"]
                                  if r["phase"] == p])) for p in PHASES},
            "lost_peak_fraction": float(np.mean([r["lost_peak_fraction"]
                                                 for r in manifest["recordings"]])),
            "error_sources": manifest["error_sources"],
            "glove": manifest["glove"],
        },
        "methods": {"reference": OURS, "paper_method": "paper", "firmware": FIRMWARE_METHOD,
                    "station": factory.method, "transfer": OURS,
                    "fidelity_against": f"paper_method.aligned ({FIRMWARE_METHOD})"},
        "reference": {c: cells[c] for c in ("base", "aligned", "oracle")},
        "reference_pooled": {c: pooled[c] for c in ("base", "aligned", "oracle")},
        "paper_method": {c: cells[f"paper_{c}"] for c in ("base", "aligned")},
        "paper_method_pooled": {c: pooled[f"paper_{c}"] for c in ("base", "aligned")},
        "firmware": {**cells["firmware"], "pooled": pooled["firmware"],
                     "tables": "aligned", "method": FIRMWARE_METHOD,
                     **_firmware_timing(aligned)},
        "fidelity": _fidelity_summary(aligned),
        "truth": _truth_summary(passes),
        "calibration": calibration,
        "device": device,
        "self_calibration": _self_calibration_summary(g, cfg.dataset.model, manifest, base),
        "skeleton": _skeleton_summary(cfg.dataset, base),
        "recordings": {c: {r.stem: _recording_summary(r) for sp in res for r in _ours(sp)}
                       for c, res in passes.items()},
        "paper_method_recordings": {
            c: {r.stem: _recording_summary(r) for sp in res for r in sp.recordings
                if r.method != OURS} for c, res in passes.items() if c != "oracle"},
        "timing_s": {"simulate": t_sim, "base_pass_beside_station": t_base,
                     "station": factory.report["seconds"], "aligned_pass": t_aligned,
                     "oracle_pass": t_oracle, "device": t_device},
    }
    from fiberhand.demo.plots import write_plots

    snapshot = next((sp.snapshot for sp in aligned if sp.snapshot is not None), None)
    files = write_plots(out, passes_scores(passes), snapshot, g, factory.tables)
    tables = render_tables(table, calibration)
    summary["plots"] = [f.name for f in files]
    summary["timing_s"]["total"] = time.perf_counter() - started
    path = out / "summary.json"
    tmp = out / ".summary.json.partial"
    tmp.write_text(json.dumps(summary, indent=1, allow_nan=False, default=_json_default) + "\n",
                   encoding="utf-8")
    os.replace(tmp, path)
    (out / "tables.txt").write_text(tables + "\n", encoding="utf-8")
    return DemoResult(summary, tables, out, [path, out / "tables.txt", *files])


def render_tables(table: EvaluationTable, calibration: Mapping[str, Any]) -> str:
    """Tables I and II, each with the note that says which row is which method."""
    went_on = "" if calibration["passed"] else ": the demo goes on with the record it rejected"
    note1 = (
        "Base / Tunnel Aligned: our method (registration in the gratings' own domain, "
        "--method fiberhand). Paper: Base / Paper: Aligned: the paper's Algorithm 1 on the "
        "reconstructed, upsampled shape (--method paper). Aligned rows: the factory "
        f"station's tables (its alignment registered with our method; it said "
        f"{calibration['verdict']}{went_on}). Firmware (x86): fh_replay on the same aligned "
        "tables, hand and the paper method's placement; the firmware implements the paper "
        "method, so its fidelity (summary.json fidelity) is checked against the Paper: "
        "Aligned row, frame by frame. True Tunnels: our method on the simulator's true tunnel "
        "tables, what a perfect alignment would give (evaluation only).")
    note2 = "Rows as in Table I; both phases pooled."
    return "\n\n".join([table.render_table1() + "\n" + textwrap.fill(note1, 100),
                        table.render_table2() + "\n" + note2])


def _json_default(value: object) -> object:
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def passes_scores(passes: Mapping[str, Sequence[_SessionPass]]
                  ) -> dict[str, dict[str, tuple[str, SessionScores]]]:
    """base / aligned -> recording stem -> (phase, scores) of our method, for the plots."""
    return {c: {r.stem: (r.phase, r.scores) for sp in res for r in _ours(sp)}
            for c, res in passes.items() if c in ("base", "aligned")}
