"""`fiberhand demo`: simulate a dataset, run the float reference on it, align the tunnels, report.

1. Simulate (`simulate_dataset`): subjects x sessions x both phases, MCAP +
   C3D + manifest in ``<out>/sessions``.
2. Base pass, one task per session (a don): for its range-of-motion and
   manipulation recordings, `register_session` on the glove's nominal
   tunnel tables, `calibrate_placement` on the range-of-motion recording
   (applied to both), `solve_session`, and the mocap reference
   (`session_reference`) of both; scored with `score_session`.
3. Factory tunnel alignment (`estimate_tunnel_alignment`) from one
   session's range-of-motion recording (``alignment_session``): its
   registered fibers against the loop markers in the hub frame.
4. Aligned pass: the same as 2 on the aligned tables, against the same
   mocap references; and every recording replayed through the x86
   firmware (`replay_session`, ``fh_replay``) with the same tables, hand
   and placement, scored the same way and compared with the reference
   frame by frame (`fiberhand.firmware.fidelity`).
5. The device (`fiberhand.demo.device_link`): the calibration written to
   the x86 device process with ``fiberhand device write-calib`` and every
   recording replayed through it over the link, held bit for bit against
   ``fh_replay``.
6. Tables I and II (base, aligned, firmware), ``summary.json`` and the plots.

Only the recordings cross between stages: the glove side reads wavelength
frames, the evaluation reads mocap frames; the simulator's truth is used
for one diagnostic (``truth_tunnel_bias``: the injected tunnel bias against
the estimated alignment), never by the pipeline.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from fiberhand.alignment import AlignmentFrame, TunnelAlignment, estimate_tunnel_alignment
from fiberhand.demo.device_link import DeviceDon, run_device_stage
from fiberhand.device.calibration import Provenance
from fiberhand.evaluation import (
    EvaluationTable,
    SessionReference,
    SessionScores,
    score_session,
    session_reference,
)
from fiberhand.firmware import FrameComparison, compare_frames, replay_session, summarize
from fiberhand.glove import DIGITS, Glove, HubPlacement, load_glove
from fiberhand.handmodel import scale_hand
from fiberhand.parallel import ProgressFn, advancer, run_tasks
from fiberhand.recording import read_session
from fiberhand.reference import calibrate_placement, register_session, solve_session
from fiberhand.registration import TunnelTable, build_tunnel_tables
from fiberhand.simulator.dataset import DatasetConfig, simulate_dataset
from fiberhand.simulator.motion import PHASES
from fiberhand.simulator.sensor import ErrorModel, glove_instance, session_state

FloatArray = NDArray[np.float64]
StageProgress = Callable[[str], ProgressFn | None]

#: Every k-th range-of-motion frame enters the tunnel alignment (consecutive
#: frames at 60 Hz add little; 1 in 4 keeps ~400 frames per session).
ALIGNMENT_STRIDE = 4
#: Progress units per mocap frame of the marker fit, which costs about three
#: times a frame's registration or IK.
REFERENCE_WEIGHT = 3


@dataclass(frozen=True)
class DemoConfig:
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    multiplier: int = 3
    alignment_session: tuple[int, int] = (0, 0)  # (subject, session) whose RoM is used
    alignment_scope: Literal["digit", "glove"] = "digit"
    #: Largest correction a station accepts per tunnel (deg, mm at the tunnel's
    #: points): manufacturing bias is a fraction of this; beyond it the
    #: estimate reflects bad registrations, and the tunnel keeps its CAD shape.
    alignment_limits: tuple[float, float] = (3.0, 3.0)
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
    scores: SessionScores
    registered_fraction: list[float]  # per digit, of glove frames
    shape_failed_fraction: list[float]
    ik_iterations_mean: float
    ik_converged_fraction: float
    register_ms_per_frame: float
    ik_ms_per_frame: float
    glove_frames: int
    firmware: _FirmwareRun | None


@dataclass(frozen=True)
class _SessionPass:
    recordings: list[_Recorded]
    references: dict[str, SessionReference]
    placement: HubPlacement  # self-calibrated on the range-of-motion recording
    alignment_frames: list[AlignmentFrame]


def _paths(folder: Path, subject: int, session: int) -> dict[str, Path]:
    return {p: folder / f"S{subject:02d}_session{session}_{p}.mcap" for p in PHASES}


def _session_pass(folder: Path, subject: int, session: int, glove: Glove,
                  tables: Mapping[str, TunnelTable],
                  references: Mapping[str, SessionReference] | None,
                  want_alignment: bool, firmware: bool) -> _SessionPass:
    """Task: both recordings of one don in one condition (module docstring, step 2/4)."""
    recs = {p: read_session(path) for p, path in _paths(folder, subject, session).items()}
    meta = recs["range_of_motion"].metadata
    shape = scale_hand(meta.hand_length_mm, meta.hand_breadth_mm)
    registered = {p: register_session(data, glove.fiber, tables, progress=advancer())
                  for p, data in recs.items()}
    placement = calibrate_placement(registered["range_of_motion"], shape, glove.hub.placement)
    out: list[_Recorded] = []
    refs: dict[str, SessionReference] = {}
    frames: list[AlignmentFrame] = []
    for phase, session_data in recs.items():
        reg = registered[phase]
        posed = solve_session(reg, shape, placement, progress=advancer())
        stem = f"S{subject:02d}_session{session}_{phase}"
        if references is not None:
            ref = references[stem]
        else:
            ref = session_reference(session_data, glove, shape,
                                    progress=advancer(REFERENCE_WEIGHT))
        refs[stem] = ref
        scores = score_session(ref, reg.t_ns, reg.fibers_mm, reg.ok, posed.landmarks_mm)
        fw = _firmware_run(session_data, tables, shape, placement, reg, posed, ref,
                           multiplier=next(iter(tables.values())).multiplier) if firmware else None
        n_g = max(reg.t_ns.size, 1)
        out.append(_Recorded(
            stem, subject, session, phase, scores,
            [float(x) for x in reg.ok.mean(axis=0)],
            [float(x) for x in reg.shape_failed.mean(axis=0)],
            float(posed.iterations[np.isfinite(posed.theta[:, 0])].mean()),
            float(posed.converged.mean()), 1e3 * reg.seconds / n_g, 1e3 * posed.seconds / n_g,
            int(reg.t_ns.size), fw))
        if want_alignment and phase == "range_of_motion":
            frames = _alignment_frames(reg, ref)
    return _SessionPass(out, refs, placement, frames)


def _firmware_run(session: Any, tables: Mapping[str, TunnelTable], shape: Any,
                  placement: HubPlacement, reg: Any, posed: Any, ref: SessionReference,
                  multiplier: int) -> _FirmwareRun:
    fw = replay_session(session, tables, shape, placement, fibers=True)
    assert fw.fibers_mm is not None
    scores = score_session(ref, fw.t_ns, fw.fibers_mm, fw.fibers_ok, fw.solved_landmarks_mm)
    ref_solved = np.all(np.isfinite(posed.theta), axis=1)
    return _FirmwareRun(scores, compare_frames(reg, posed, fw, multiplier),
                        int(np.count_nonzero(ref_solved != fw.solved)),
                        int(np.count_nonzero(fw.solved & ~fw.converged)), fw.seconds,
                        int(fw.t_ns.size), fw.theta)


def _device_dons(sessions: Path, passes: Sequence[_SessionPass]) -> list[DeviceDon]:
    dons = []
    for sp in passes:
        recs = [r for r in sp.recordings if r.firmware is not None]
        if recs:
            dons.append(DeviceDon(f"S{recs[0].subject:02d}_session{recs[0].session}",
                                  [sessions / f"{r.stem}.mcap" for r in recs], sp.placement,
                                  [r.firmware.theta for r in recs if r.firmware is not None]))
    return dons


def _provenance(cfg: DemoConfig, alignment: Mapping[str, Any],
                accepted: Mapping[str, bool]) -> Provenance:
    applied = [v for d, v in alignment["per_digit"].items() if accepted.get(d)]
    return Provenance(
        source="S{:02d}_session{}_range_of_motion.mcap".format(*cfg.alignment_session),
        rotation_deg=max((v["rotation_deg"] for v in applied), default=0.0),
        translation_mm=max((v["displacement_mm"] for v in applied), default=0.0),
        unix_time_s=int(time.time()), station_id="demo")


def _fidelity_summary(passes: Sequence[_SessionPass]) -> dict[str, Any]:
    runs = [r.firmware for sp in passes for r in sp.recordings if r.firmware is not None]
    fid = summarize([r.comparison for r in runs], sum(r.solved_disagreements for r in runs))
    return {"against": "the float reference on the aligned tables, the same hand and placement",
            **fid.as_dict()}


def _firmware_timing(passes: Sequence[_SessionPass]) -> dict[str, Any]:
    runs = [r.firmware for sp in passes for r in sp.recordings if r.firmware is not None]
    frames = sum(r.frames for r in runs)
    return {"glove_frames": frames,
            "x86_replay_us_per_frame": 1e6 * sum(r.seconds for r in runs) / max(frames, 1),
            "not_converged_fraction": sum(r.not_converged for r in runs) / max(frames, 1)}


def _alignment_frames(reg: Any, ref: SessionReference) -> list[AlignmentFrame]:
    where = {int(t): j for j, t in enumerate(ref.t_ns)}
    frames = []
    for g in range(0, reg.t_ns.size, ALIGNMENT_STRIDE):
        j = where.get(int(reg.t_ns[g]))
        if j is None or ref.references[j].status == "no_alignment":
            continue
        r = ref.references[j]
        frames.append(AlignmentFrame(
            fibers=reg.frame(g), markers=dict(zip(DIGITS, r.on_fiber, strict=True))))
    return frames


def _pass(folder: Path, config: DemoConfig, glove: Glove, tables: Mapping[str, TunnelTable],
          references: Mapping[str, SessionReference] | None, total: int,
          progress: ProgressFn | None, firmware: bool = False) -> list[_SessionPass]:
    ds = config.dataset
    tasks = [(folder, s, k, glove, tables, references, (s, k) == config.alignment_session,
              firmware) for s in range(ds.n_subjects) for k in range(ds.n_sessions)]
    return run_tasks(_session_pass, tasks, total=total, workers=config.workers,
                     progress=progress)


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
        first = sp.recordings[0]
        key = f"S{first.subject:02d}"
        truth = session_state(glove, int(seeds[(key, first.session)]), model).placement
        out[f"{key}_session{first.session}"] = {
            "vs_nominal": _placement_difference(sp.placement, glove.hub.placement),
            "vs_truth": _placement_difference(sp.placement, truth),
            "truth_vs_nominal": _placement_difference(truth, glove.hub.placement),
        }
    return out


def _at_tunnel(glove: Glove, digit: str, a: Any, b: Any) -> tuple[float, float]:
    """Angle (deg) between two rigid transforms and their largest difference (mm) over the
    digit's tunnel points (a rotation about the hub origin moves a far tunnel a lot)."""
    (ra, ta), (rb, tb) = a, b
    pts = glove.tunnel(digit).points_mm
    moved = np.linalg.norm(pts @ (ra - rb).T + (ta - tb), axis=1)
    return float(np.degrees(Rotation.from_matrix(ra @ rb.T).magnitude())), float(moved.max())


def _within_limits(glove: Glove, alignment: TunnelAlignment,
                   limits: tuple[float, float]) -> dict[str, bool]:
    identity = (np.eye(3), np.zeros(3))
    return {d: all(v <= lim for v, lim in zip(_at_tunnel(glove, d, tr, identity), limits,
                                                strict=True))
            for d, tr in alignment.transforms.items()}


def _alignment_summary(glove: Glove, alignment: TunnelAlignment,
                       truth: Mapping[str, Any]) -> dict[str, Any]:
    identity = (np.eye(3), np.zeros(3))
    per_digit = {}
    for d, tr in alignment.transforms.items():
        # The alignment maps CAD tunnels onto the true ones: compare with the bias.
        rot, disp = _at_tunnel(glove, d, tr, identity)
        err_rot, err_disp = _at_tunnel(glove, d, tr, truth[d])
        bias_rot, bias_disp = _at_tunnel(glove, d, truth[d], identity)
        per_digit[d] = {
            "rotation_deg": rot, "displacement_mm": disp,
            "injected_bias_deg": bias_rot, "injected_bias_mm": bias_disp,
            "vs_injected_bias_deg": err_rot, "vs_injected_bias_mm": err_disp,
        }
    return {"rms_before_mm": alignment.rms_before_mm, "rms_after_mm": alignment.rms_after_mm,
            "n_pairs": alignment.n_pairs, "n_rejected": alignment.n_rejected,
            "iterations": alignment.iterations,
            "per_digit": per_digit}


def _table(passes: Mapping[str, list[_SessionPass]]) -> EvaluationTable:
    table = EvaluationTable()
    for condition, results in passes.items():
        for sp in results:
            for rec in sp.recordings:
                s = rec.scores
                scored = [(condition, s)]
                if condition == "aligned" and rec.firmware is not None:
                    scored.append(("firmware", rec.firmware.scores))
                for cond, sc in scored:
                    for g in range(sc.t_ns.size):
                        table.add(cond, rec.phase, sc.fiber_to_marker_mm[g], sc.mkpe_mm[g],
                                  sc.fmkpe_mm[g], sc.per_finger_tip_mm[g])
    return table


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

    def progress(label: str) -> ProgressFn | None:
        return stage_progress(label) if stage_progress is not None else None

    manifest = simulate_dataset(sessions, cfg.dataset, glove=g, workers=cfg.workers,
                                progress=progress("simulate"))
    frames = sum(r["frames"] for r in manifest["recordings"])
    glove_frames = sum(r["glove_frames"] for r in manifest["recordings"])
    t_sim = time.perf_counter() - started

    base_tables = build_tunnel_tables(g, cfg.multiplier)
    base = _pass(sessions, cfg, g, base_tables, None, 2 * glove_frames + REFERENCE_WEIGHT * frames,
                 progress("reference, base tunnels"))
    refs = {k: v for sp in base for k, v in sp.references.items()}
    align_frames = [f for sp in base for f in sp.alignment_frames]
    alignment = estimate_tunnel_alignment(align_frames, DIGITS, scope=cfg.alignment_scope)
    accepted = _within_limits(g, alignment, cfg.alignment_limits)
    aligned_tables = build_tunnel_tables(g, cfg.multiplier, alignment={
        d: tr for d, tr in alignment.transforms.items() if accepted[d]})
    aligned = _pass(sessions, cfg, g, aligned_tables, refs, 2 * glove_frames,
                    progress("reference and firmware, aligned tunnels"), firmware=True)
    passes = {"base": base, "aligned": aligned}
    table = _table(passes)
    alignment_summary = _alignment_summary(g, alignment, glove_instance(
        g, int(manifest["glove"]["glove_seed"]), cfg.dataset.model).tunnel_bias)
    device = run_device_stage(out, _device_dons(sessions, aligned), aligned_tables,
                              _provenance(cfg, alignment_summary, accepted),
                              progress("device: calibrate and replay over the link"))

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
        "reference": {c: table.to_dict()[c] for c in ("base", "aligned")},
        "reference_pooled": {c: table.pooled()[c] for c in ("base", "aligned")},
        "firmware": {**table.to_dict()["firmware"], "pooled": table.pooled()["firmware"],
                     "tables": "aligned", **_firmware_timing(aligned)},
        "fidelity": _fidelity_summary(aligned),
        "alignment": {
            "scope": cfg.alignment_scope,
            "from": "S{:02d}_session{}_range_of_motion".format(*cfg.alignment_session),
            "frames": len(align_frames),
            "limits": {"rotation_deg": cfg.alignment_limits[0],
                       "displacement_mm": cfg.alignment_limits[1]},
            "applied": accepted,
            **alignment_summary,
        },
        "device": device,
        "self_calibration": _self_calibration_summary(g, cfg.dataset.model, manifest, base),
        "recordings": {c: {r.stem: _recording_summary(r) for sp in res for r in sp.recordings}
                       for c, res in passes.items()},
        "timing_s": {"simulate": t_sim, "total": time.perf_counter() - started},
    }
    from fiberhand.demo.plots import write_plots

    files = write_plots(out, passes_scores(passes))
    tables = table.render()
    summary["plots"] = [f.name for f in files]
    summary["timing_s"]["total"] = time.perf_counter() - started
    path = out / "summary.json"
    tmp = out / ".summary.json.partial"
    tmp.write_text(json.dumps(summary, indent=1, allow_nan=False, default=_json_default) + "\n",
                   encoding="utf-8")
    os.replace(tmp, path)
    (out / "tables.txt").write_text(tables + "\n", encoding="utf-8")
    return DemoResult(summary, tables, out, [path, out / "tables.txt", *files])


def _json_default(value: object) -> object:
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def passes_scores(passes: Mapping[str, Sequence[_SessionPass]]
                  ) -> dict[str, dict[str, tuple[str, SessionScores]]]:
    """condition -> recording stem -> (phase, scores), for the plots."""
    return {c: {r.stem: (r.phase, r.scores) for sp in res for r in sp.recordings}
            for c, res in passes.items()}
