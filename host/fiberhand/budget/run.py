"""The error budget's run: simulate every world, run the pipeline on it, measure each stage.

Two passes over worker processes, each with one progress count:

1. simulate: every world with recordings of its own (`World.simulated`) x
   subjects x the two phases, one don each, into ``<out>/sessions/<world>/``;
2. analyse: per world and subject, both phases: the float reference's
   stages (shape -> registration -> hub self-calibration -> IK) exactly as
   the demo runs them, with what each stage produced kept, then every
   stage's error against the simulator's truth (`stages.py`), the IK fed
   the true fibers, the end-to-end MKPE / F.MKPE against the truth and the
   mocap reference, and on the clean world the tracker on true fibers.

Every figure is kept per glove frame (and digit) in `PhaseErrors`;
`report.py` turns them into statistics, ``budget.json``, ``budget.txt`` and
the plot. Truth is read only here, never by the pipeline.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fiberhand.budget.stages import (
    registration_errors,
    shape_fit,
    tunnel_samples,
    tunnel_segment_fit,
)
from fiberhand.budget.worlds import World, budget_worlds
from fiberhand.evaluation.metrics import TIP_INDEX, keypoint_errors
from fiberhand.evaluation.session import (
    SessionReference,
    score_session,
    session_reference,
    session_skeleton,
    true_landmarks_hub,
)
from fiberhand.glove import DIGITS, Glove, load_glove
from fiberhand.handmodel import HandShape, scale_hand
from fiberhand.parallel import advancer, run_tasks
from fiberhand.recording import Session, read_session
from fiberhand.reference import calibrate_placement, register_session, solve_session
from fiberhand.reference.session import RegisteredSession, RegistrationMethod, ShapeSource
from fiberhand.registration import FiberRegistrar, TunnelTable, build_tunnel_tables
from fiberhand.shape.bishop import integrate_bishop
from fiberhand.shape.forward import curvature_from_curve
from fiberhand.simulator.dataset import (
    DatasetConfig,
    default_motion_files,
    plan,
    recording_motion,
    simulate_recording,
    subjects,
)
from fiberhand.simulator.motion import PHASES, Motion
from fiberhand.simulator.session import RecordedGeometry

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
ProgressFn = Callable[[int, int], None]

#: A registration on true fibers further than this from the true start index
#: sits on another relative minimum of the curvature misfit (true fibers
#: register within a fraction of a millimetre otherwise; README).
WRONG_MINIMUM_MM = 3.0
#: Transport step of the sensing floor's true curvature: the 1 mm samples'
#: spline is the curvature; this step only sets the quadrature (error ~ h^4).
TRUE_CURVATURE_STEP_MM = 0.25


@dataclass(frozen=True)
class BudgetConfig:
    """What the budget simulates: ``n_subjects`` subjects (ANSUR, seeded), one don each,
    the range of motion and the manipulation phase (``motion_files``), every recording
    cut to ``max_seconds`` if given. ``relock``: the registration's wrong-minimum check;
    ``method``: stage 1's (`reference.register_session`), ours by default. The sensing
    floor keeps the paper method: it integrates the true curvature into a local shape,
    which only Algorithm 1 takes."""

    motion_files: tuple[Path, ...] = field(default_factory=lambda: tuple(default_motion_files()))
    n_subjects: int = 1
    seed: int = 0
    max_seconds: float | None = None
    multiplier: int = 3
    relock: bool = True
    method: RegistrationMethod = "fiberhand"

    def dataset(self, world: World) -> DatasetConfig:
        return DatasetConfig(self.motion_files, self.n_subjects, 1, self.seed, world.model,
                             self.max_seconds)


@dataclass(frozen=True)
class PhaseErrors:
    """One recording's figures: ``digit`` arrays (G, 5) and ``frame`` arrays (G,) over glove
    frames, NaN where undefined; ``mocap`` arrays over mocap frames (the reference against
    the truth); ``counts`` event totals; ``tracker`` the true-fiber tracker check (clean)."""

    digit: dict[str, FloatArray]
    frame: dict[str, FloatArray]
    mocap: dict[str, FloatArray]
    counts: dict[str, int]
    tracker: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    rate_hz: float = 60.0


def _world_dir(out: Path, name: str) -> Path:
    return out / "sessions" / name


def simulate_worlds(out: Path, config: BudgetConfig, glove: Glove, worlds: tuple[World, ...],
                    workers: int | None, progress: Callable[[str], ProgressFn | None],
                    ) -> dict[str, int]:
    """Pass 1; returns frames per recording (``<world>/<stem>``).

    The motions are computed once per subject and bone spread (the retargeting
    of the manipulation phase takes seconds) and shared by the worlds. The
    clean world and those with a geometry of their own go first; the others
    reuse the clean recordings' fibers and grating curvature."""
    motions: dict[tuple[float, int, str], Motion] = {}
    own: list[tuple[World, tuple[Any, ...]]] = []
    shared: list[tuple[World, tuple[Any, ...]]] = []
    for w in worlds:
        if not w.simulated:
            continue
        ds = config.dataset(w)
        folder = _world_dir(out, w.name)
        folder.mkdir(parents=True, exist_ok=True)
        people = subjects(ds)
        for rec in plan(ds):
            key = (ds.model.magnitude("bone_spread"), rec.subject, rec.phase)
            if key not in motions:
                motions[key] = recording_motion(ds, people[rec.subject], rec.phase)
            task = (folder, ds, glove, rec, motions[key])
            (shared if w.clean_geometry else own).append((w, task))
    clean_first = any(w.name == "clean" for w, _ in own)
    if not clean_first:  # no clean recordings to share: every world routes its own fibers
        own, shared = own + shared, []
    stats = run_tasks(simulate_recording,
                      [(*t, None, w.name == "clean" and bool(shared)) for w, t in own],
                      total=sum(t[4].n_frames for _, t in own), workers=workers,
                      progress=progress("simulate"))
    done = {f"{w.name}/{s.path.stem}": s for (w, _), s in zip(own, stats, strict=True)}
    if shared:
        def clean_geometry(stem: str) -> RecordedGeometry:
            s = read_session(_world_dir(out, "clean") / f"{stem}.mcap")
            stats = done[f"clean/{stem}"]
            assert stats.grating_k1k2 is not None
            return RecordedGeometry(s.fibers_mm, s.tunnel_start_index, stats.grating_k1k2,
                                    stats.moved_markers_hub)

        geometry = {t[3].stem: clean_geometry(t[3].stem) for _, t in shared}
        more = run_tasks(simulate_recording,
                         [(*t, geometry[t[3].stem]) for _, t in shared],
                         total=sum(t[4].n_frames for _, t in shared), workers=workers,
                         progress=progress("simulate, on the clean world's geometry"))
        done.update({f"{w.name}/{s.path.stem}": s for (w, _), s in zip(shared, more,
                                                                        strict=True)})
    return {k: s.frames for k, s in done.items()}


def true_curvature_shapes(session: Session, n_points: int, spacing_mm: float) -> ShapeSource:
    """Shapes from each fiber's true curvature at every sample (the sensing floor), through
    the same Bishop integration the gratings' curvature goes through."""

    def shape_of(k: int, i: int) -> FloatArray | None:
        truth = session.fibers_mm[k, i]
        if not session.fibers_present[k, i] or not np.all(np.isfinite(truth)):
            return None
        t0 = truth[1] - truth[0]
        n1 = np.cross(t0, [0.0, 0.0, 1.0] if abs(t0[2]) < 0.9 * np.linalg.norm(t0)
                      else [1.0, 0.0, 0.0])
        curve = curvature_from_curve(truth, n1, max_step_mm=TRUE_CURVATURE_STEP_MM)
        points, _ = integrate_bishop(curve.k1k2[curve.input_index], spacing_mm)
        return points if points.shape[0] == n_points else None

    return shape_of


def true_registered(session: Session, registered: RegisteredSession) -> RegisteredSession:
    """The true fibers at the glove frames, as if registration were perfect."""
    frames = np.searchsorted(session.t_ns, registered.t_ns)
    fibers = session.fibers_mm[frames]
    ok = session.fibers_present[frames] & np.all(np.isfinite(fibers), axis=(2, 3))
    return RegisteredSession(registered.t_ns, fibers, ok, session.tunnel_start_index[frames],
                             np.zeros_like(ok), 0.0)


def _tunnel_lengths(tables: Mapping[str, TunnelTable]) -> list[float]:
    return [(tables[d].n_points - 1) / tables[d].multiplier for d in DIGITS]


def stage_errors(session: Session, registered: RegisteredSession,
                 tables: Mapping[str, TunnelTable], spacing_mm: float) -> dict[str, FloatArray]:
    """Shape and registration figures per glove frame and digit (`stages.py`)."""
    stages = registered.stages
    assert stages is not None
    frames = np.searchsorted(session.t_ns, registered.t_ns)
    n_g = frames.size
    names = ("shape_rms_mm", "shape_tip_mm", "slide_mm", "hub_rotation_deg",
             "registered_tip_mm")
    out = {n: np.full((n_g, len(DIGITS)), np.nan) for n in names}
    lengths = _tunnel_lengths(tables)
    for g, k in enumerate(frames):
        for i in range(len(DIGITS)):
            shape = stages.shapes_mm[g, i]
            truth = session.fibers_mm[k, i]
            if not np.isfinite(shape[0, 0]) or not np.all(np.isfinite(truth)):
                continue
            out["shape_rms_mm"][g, i] = shape_fit(shape, truth)
            start = float(session.tunnel_start_index[k, i])
            ideal = tunnel_segment_fit(
                shape, truth, tunnel_samples(start, lengths[i], spacing_mm, shape.shape[0]))
            if ideal is not None:
                out["shape_tip_mm"][g, i] = ideal.tip_error_mm
            if registered.ok[g, i]:
                e = registration_errors(float(registered.start_index_mm[g, i]), start,
                                        spacing_mm, stages.rotation[g, i], ideal,
                                        registered.fibers_mm[g, i], truth)
                out["slide_mm"][g, i] = abs(e.slide_mm)
                out["hub_rotation_deg"][g, i] = e.rotation_deg
                out["registered_tip_mm"][g, i] = e.tip_mm
    return out


def tip_errors(truth_hub: FloatArray, session: Session, t_ns: NDArray[np.int64],
               landmarks_mm: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per glove frame: fingertip errors (G, 5), MKPE and F.MKPE (G,) against the truth."""
    frames = np.searchsorted(session.t_ns, t_ns)
    err = np.linalg.norm(landmarks_mm - truth_hub[frames], axis=2)  # (G, 21)
    tips = err[:, list(TIP_INDEX)]
    return tips, err.mean(axis=1), tips.mean(axis=1)


def tracker_on_true_fibers(session: Session, tables: Mapping[str, TunnelTable],
                           relock: bool) -> dict[str, FloatArray]:
    """Register the true fibers of every frame with the tracker: per frame and digit the
    slide error (mm) and whether it sits on a wrong minimum; the relocks per digit."""
    n = session.n_frames
    slide = np.full((n, len(DIGITS)), np.nan)
    relocks = np.zeros(len(DIGITS))
    for i, d in enumerate(DIGITS):
        reg = FiberRegistrar(tables[d], relock=relock)
        for k in range(n):
            if not session.fibers_present[k, i]:
                reg.reset()
                continue
            res = reg.register(session.fibers_mm[k, i], float(session.t_ns[k]) / 1e9)
            if res.ok:
                slide[k, i] = res.start_index_mm - session.tunnel_start_index[k, i]
        relocks[i] = reg.counters.relocks
    return {"slide_mm": slide, "relocks": relocks}


def _mocap_figures(session: Session, glove: Glove, skeleton: HandShape,
                   truth_hub: FloatArray, progress: Callable[[int], None],
                   ) -> tuple[SessionReference, dict[str, FloatArray]]:
    """The mocap reference (fitted with the wearer's calibrated ``skeleton``, as the demo's)
    and its landmarks against the truth on each fully seen digit."""
    ref = session_reference(session, glove, skeleton, progress=progress)
    frames = np.searchsorted(session.t_ns, ref.t_ns)
    m = ref.t_ns.size
    mkpe, fmkpe = np.full(m, np.nan), np.full(m, np.nan)
    tips = np.full((m, len(DIGITS)), np.nan)
    for j, r in enumerate(ref.references):
        if r.status != "ok" or r.fit is None:
            continue
        kp = keypoint_errors(r.fit.landmarks, truth_hub[frames[j]], r.digit_valid)
        mkpe[j], fmkpe[j], tips[j] = kp.mkpe_mm, kp.fmkpe_mm, kp.per_finger_tip_mm
    return ref, {"mkpe_mm": mkpe, "fmkpe_mm": fmkpe, "tip_mm": tips}


def analyse_world(out: Path, config: BudgetConfig, glove: Glove, world: World,
                  subject: int) -> dict[str, PhaseErrors]:
    """Pass 2 for one world and subject: both phases (the RoM's self-calibration serves
    both, as in the demo)."""
    tables = build_tunnel_tables(glove, config.multiplier)
    folder = _world_dir(out, world.recordings)
    sessions: dict[str, Session] = {
        p: read_session(folder / f"S{subject:02d}_session0_{p}.mcap") for p in PHASES}
    meta = sessions["range_of_motion"].metadata
    model_shape = scale_hand(meta.hand_length_mm, meta.hand_breadth_mm)
    spacing = glove.fiber.spacing_mm
    results: dict[str, PhaseErrors] = {}
    registered: dict[str, RegisteredSession] = {}
    skeleton = (session_skeleton(sessions["range_of_motion"], glove, model_shape).shape
                if world.mocap else model_shape)
    if world.glove:
        for p, s in sessions.items():
            shapes = (true_curvature_shapes(s, glove.fiber.n_points, spacing)
                      if world.dense_truth else None)
            registered[p] = register_session(
                s, glove.fiber, tables, advancer(), shapes=shapes, keep_stages=True,
                relock=config.relock, method="paper" if world.dense_truth else config.method)
        placement = calibrate_placement(registered["range_of_motion"], model_shape,
                                        glove.hub.placement)
        # The true fibers' IK only where the geometry differs from clean's (World).
        true_reg = ({p: true_registered(sessions[p], r) for p, r in registered.items()}
                    if world.true_fiber_ik else {})
        true_placement = (calibrate_placement(true_reg["range_of_motion"], model_shape,
                                              glove.hub.placement) if true_reg else None)
    for p, s in sessions.items():
        truth_hub = true_landmarks_hub(s)
        digit: dict[str, FloatArray] = {}
        frame: dict[str, FloatArray] = {}
        mocap: dict[str, FloatArray] = {}
        counts: dict[str, int] = {}
        tracker: dict[str, dict[str, FloatArray]] = {}
        if world.glove:
            reg = registered[p]
            digit.update(stage_errors(s, reg, tables, spacing))
            digit["registered"] = reg.ok.astype(np.float64)
            digit["shape_failed"] = reg.shape_failed.astype(np.float64)
            assert reg.counters is not None
            counts["relocks"] = sum(c.relocks for c in reg.counters.values())
            counts["relock_checks"] = sum(c.relock_checks for c in reg.counters.values())
            posed = solve_session(reg, model_shape, placement, advancer())
            digit["ik_tip_mm"], frame["mkpe_truth_mm"], frame["fmkpe_truth_mm"] = tip_errors(
                truth_hub, s, reg.t_ns, posed.landmarks_mm)
            if true_placement is not None:
                posed_true = solve_session(true_reg[p], model_shape, true_placement, advancer())
                digit["ik_true_fiber_tip_mm"] = tip_errors(truth_hub, s, reg.t_ns,
                                                           posed_true.landmarks_mm)[0]
            if world.mocap:
                ref, mocap = _mocap_figures(s, glove, skeleton, truth_hub, advancer())
                scores = score_session(ref, reg.t_ns, reg.fibers_mm, reg.ok, posed.landmarks_mm)
                frame["mkpe_mocap_mm"], frame["fmkpe_mocap_mm"] = scores.mkpe_mm, scores.fmkpe_mm
            if world.name == "clean":
                for relock in (False, True):
                    tracker["relock" if relock else "no_relock"] = tracker_on_true_fibers(
                        s, tables, relock)
                    advancer()(s.n_frames)
        elif world.mocap:
            _, mocap = _mocap_figures(s, glove, skeleton, truth_hub, advancer())
        results[p] = PhaseErrors(digit, frame, mocap, counts, tracker, s.metadata.rate_hz)
    return results


def analysis_units(world: World, frames: int) -> int:
    """Progress units (frames through a stage) `analyse_world` reports for one recording."""
    units = 0
    if world.glove:
        units += 2 * frames + (frames if world.true_fiber_ik else 0)
        units += 2 * frames if world.name == "clean" else 0
    if world.mocap:
        units += frames
    return units


@dataclass(frozen=True)
class BudgetRun:
    """Every world's figures: ``errors[world][subject][phase]``; wall times per pass."""

    config: BudgetConfig
    worlds: tuple[World, ...]
    errors: dict[str, list[dict[str, PhaseErrors]]]
    seconds: dict[str, float]


def run_budget(out_dir: str | Path, config: BudgetConfig | None = None, *,
               glove: Glove | None = None, workers: int | None = None,
               worlds: tuple[World, ...] | None = None,
               stage_progress: Callable[[str], ProgressFn | None] | None = None) -> BudgetRun:
    """Simulate and analyse every world (module docstring) under ``out_dir``."""
    cfg = config or BudgetConfig()
    g = glove or load_glove()
    out = Path(out_dir)
    chosen = worlds or budget_worlds()

    def progress(label: str) -> ProgressFn | None:
        return stage_progress(label) if stage_progress is not None else None

    started = time.perf_counter()
    frames = simulate_worlds(out, cfg, g, chosen, workers, progress)
    t_sim = time.perf_counter() - started
    per_recording = max(frames.values()) if frames else 0
    tasks = [(out, cfg, g, w, s) for w in chosen for s in range(cfg.n_subjects)]
    total = sum(analysis_units(w, per_recording) * len(PHASES) for w, _ in
                ((t[3], t[4]) for t in tasks))
    t0 = time.perf_counter()
    # Longest tasks first: they decide when the pass ends.
    order = sorted(range(len(tasks)), key=lambda i: -analysis_units(tasks[i][3], 1))
    done = run_tasks(analyse_world, [tasks[i] for i in order], total=total, workers=workers,
                     progress=progress("analyse"))
    by_task = dict(zip(order, done, strict=True))
    errors: dict[str, list[dict[str, PhaseErrors]]] = {w.name: [] for w in chosen}
    for i, t in enumerate(tasks):
        errors[t[3].name].append(by_task[i])
    return BudgetRun(cfg, chosen, errors,
                     {"simulate": t_sim, "analyse": time.perf_counter() - t0,
                      "total": time.perf_counter() - started})


__all__ = ["BudgetConfig", "BudgetRun", "PhaseErrors", "WRONG_MINIMUM_MM", "analyse_world",
           "run_budget", "simulate_worlds"]
