"""The float reference over a recorded session: shape -> registration -> hub self-calibration -> IK.

This is what the glove computes, run on a recording's wavelength frames
only (no truth is read). Stages, each a function so a caller can swap one
(the firmware comparison replays the same stages):

1. `register_session`: per glove frame and digit, `reconstruct_shape` then a
   `FiberRegistrar` on the tunnel tables (its window narrows the search
   between frames and resets after gaps); a digit that is missing, fails
   reconstruction or fails registration has no fiber in that frame;
2. `calibrate_placement`: the hub's seat on this don from the first
   frames with at least three registered fibers (`self_calibrate`, paper
   "Self-calibration"), applied to every recording of the same don;
3. `solve_session`: per frame `solve_frame` with the dorsum terms at that
   placement, warm-started and tied to the previous frame when the gap
   allows; landmarks in the hub frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from fiberhand.fiberpath import root_for_placement
from fiberhand.glove import DIGITS, FiberSpec, HubPlacement
from fiberhand.handmodel import HandShape, forward
from fiberhand.ik import solve_frame
from fiberhand.ik.selfcal import self_calibrate
from fiberhand.parallel import report
from fiberhand.recording import Session
from fiberhand.registration import (
    FiberRegistrar,
    GratingRegistrar,
    RegistrarCounters,
    TunnelTable,
)
from fiberhand.shape import reconstruct_shape

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
ProgressFn = Callable[[int], None]

#: Frames the self-calibration uses (about 2 s at 60 Hz, as the paper's
#: sequence), taken from the start of the range-of-motion recording.
SELFCAL_FRAMES = 120
#: Fewest registered fibers a self-calibration frame needs (`self_calibrate`).
SELFCAL_MIN_FIBERS = 3


@dataclass(frozen=True)
class RegisteredSession:
    """Registered fibers of every glove frame (G frames).

    ``fibers_mm`` (G, 5, n, 3) hub frame, NaN where ``ok`` is False;
    ``start_index_mm`` (G, 5) the registered tunnel start along the fiber
    (NaN where failed); ``shape_failed`` (G, 5) reconstruction failures
    (too many lost peaks); ``seconds``: wall time of the stage; ``stages``
    what each stage produced (``keep_stages=True``), for the error budget;
    ``counters`` each digit's registrar counters at the end.
    """

    t_ns: NDArray[np.int64]
    fibers_mm: FloatArray
    ok: BoolArray
    start_index_mm: FloatArray
    shape_failed: BoolArray
    seconds: float
    stages: RegistrationStages | None = None
    counters: Mapping[str, RegistrarCounters] | None = None

    def frame(self, g: int) -> dict[str, FloatArray | None]:
        """Digit -> registered fiber (n, 3) or None, as the IK takes it."""
        return {d: (self.fibers_mm[g, i] if self.ok[g, i] else None)
                for i, d in enumerate(DIGITS)}


@dataclass(frozen=True)
class RegistrationStages:
    """Per glove frame and digit (G, 5): the shape and the transform that registered it.

    ``shapes_mm`` (G, 5, n, 3) in the fiber's local frame and ``rotation``
    (G, 5, 3, 3) / ``translation_mm`` (G, 5, 3) with ``p_hub = R p + t``;
    NaN where no shape was made or registration failed.
    """

    shapes_mm: FloatArray
    rotation: FloatArray
    translation_mm: FloatArray


#: What turns one digit of one frame into a shape: (frame index k in the
#: session, digit index) -> the fiber's shape in its local frame (n, 3), or
#: None when it cannot be made (the registrar then resets).
ShapeSource = Callable[[int, int], "FloatArray | None"]


def wavelength_shapes(session: Session, fiber: FiberSpec) -> ShapeSource:
    """The glove's own shape source: the frame's wavelengths through `reconstruct_shape`."""

    def shape_of(k: int, i: int) -> FloatArray | None:
        if not session.wavelengths_present[k, i]:
            return None
        wl = np.where(session.valid[k, i], session.wavelengths_pm[k, i], np.nan)
        shape = reconstruct_shape(wl.T, fiber)
        return shape.points if shape.ok else None

    return shape_of


#: How stage 1 places a fiber in the hub: "paper" (the shape reconstructed from the
#: gratings, then Algorithm 1, `FiberRegistrar`) or "fiberhand" (the slide found in the
#: gratings' own domain and the fiber built in the hub frame on the tunnel,
#: `GratingRegistrar`; registration/README.md).
RegistrationMethod = Literal["paper", "fiberhand"]
METHODS: tuple[RegistrationMethod, ...] = ("paper", "fiberhand")


def _stage_arrays(n_g: int, n: int, keep_stages: bool) -> tuple[
        FloatArray, NDArray[np.bool_], FloatArray, NDArray[np.bool_], RegistrationStages | None]:
    """Stage 1's outputs for ``n_g`` glove frames of ``n``-point fibers, before any frame:
    fibers, ok, start, shape_failed and the kept stages (NaN / False)."""
    d = len(DIGITS)
    stages = RegistrationStages(np.full((n_g, d, n, 3), np.nan), np.full((n_g, d, 3, 3), np.nan),
                                np.full((n_g, d, 3), np.nan)) if keep_stages else None
    return (np.full((n_g, d, n, 3), np.nan), np.zeros((n_g, d), dtype=bool),
            np.full((n_g, d), np.nan), np.zeros((n_g, d), dtype=bool), stages)


def register_session(session: Session, fiber: FiberSpec, tables: Mapping[str, TunnelTable],
                     progress: ProgressFn | None = None, *,
                     shapes: ShapeSource | None = None, keep_stages: bool = False,
                     relock: bool = False,
                     method: RegistrationMethod = "paper") -> RegisteredSession:
    """Stage 1 over every glove frame of ``session``. Cost: ~0.3 ms reconstruction and
    ~0.5 ms registration per fiber and frame (paper); ~0.7 ms (fiberhand).

    ``shapes``: where each fiber frame's shape comes from (default
    `wavelength_shapes`; the error budget swaps in the true curvature); the paper
    method's only, since the other never reconstructs a local shape.
    ``relock``: the registrars' wrong-minimum check (`FiberRegistrar`; the paper
    method's only). With ``keep_stages`` and "fiberhand" the kept shape is the
    hub-frame fiber itself, with an identity transform.
    """
    if method not in METHODS:
        raise ValueError(f"registration method {method!r}: expected one of {', '.join(METHODS)}")
    if method == "fiberhand" and shapes is not None:
        raise ValueError("a shape source replaces the paper method's reconstruction only")
    if method == "fiberhand":
        return _register_in_gratings(session, fiber, tables, progress, keep_stages)
    started = time.perf_counter()
    shape_of = shapes if shapes is not None else wavelength_shapes(session, fiber)
    frames = np.flatnonzero(session.has_wavelengths)
    n_g = frames.size
    fibers, ok, start, shape_failed, stages = _stage_arrays(n_g, fiber.n_points, keep_stages)
    registrars = {d: FiberRegistrar(tables[d], relock=relock) for d in DIGITS}
    for g, k in enumerate(frames):
        t_s = float(session.t_ns[k]) / 1e9
        for i, digit in enumerate(DIGITS):
            points = shape_of(int(k), i)
            if points is None:
                shape_failed[g, i] = bool(session.wavelengths_present[k, i])
                registrars[digit].reset()
                continue
            result = registrars[digit].register(points, t_s)
            if stages is not None:
                stages.shapes_mm[g, i] = points
            if result.ok:
                fibers[g, i], ok[g, i] = result.fiber_hub_mm, True
                start[g, i] = result.start_index_mm
                if stages is not None:
                    stages.rotation[g, i] = result.rotation
                    stages.translation_mm[g, i] = result.translation_mm
        report(progress, g + 1, n_g)
    return RegisteredSession(session.t_ns[frames], fibers, ok, start, shape_failed,
                             time.perf_counter() - started, stages,
                             {d: r.counters for d, r in registrars.items()})


def _register_in_gratings(session: Session, fiber: FiberSpec,
                          tables: Mapping[str, TunnelTable], progress: ProgressFn | None,
                          keep_stages: bool) -> RegisteredSession:
    """`register_session`'s "fiberhand" method: each digit's `GratingRegistrar`."""
    started = time.perf_counter()
    frames = np.flatnonzero(session.has_wavelengths)
    n_g = frames.size
    fibers, ok, start, shape_failed, stages = _stage_arrays(n_g, fiber.n_points, keep_stages)
    registrars = {d: GratingRegistrar(tables[d], fiber) for d in DIGITS}
    for g, k in enumerate(frames):
        t_s = float(session.t_ns[k]) / 1e9
        for i, digit in enumerate(DIGITS):
            if not session.wavelengths_present[k, i]:
                registrars[digit].reset()
                continue
            wl = np.where(session.valid[k, i], session.wavelengths_pm[k, i], np.nan)
            result = registrars[digit].register(wl.T, t_s)
            if result.ok:
                fibers[g, i], ok[g, i] = result.fiber_hub_mm, True
                start[g, i] = result.start_index_mm
                if stages is not None:
                    stages.shapes_mm[g, i] = result.fiber_hub_mm
                    stages.rotation[g, i] = np.eye(3)
                    stages.translation_mm[g, i] = 0.0
        report(progress, g + 1, n_g)
    return RegisteredSession(session.t_ns[frames], fibers, ok, start, shape_failed,
                             time.perf_counter() - started, stages,
                             {d: r.counters for d, r in registrars.items()})


def calibrate_placement(registered: RegisteredSession, shape: HandShape,
                        nominal: HubPlacement, n_frames: int = SELFCAL_FRAMES) -> HubPlacement:
    """Stage 2: the hub seat from the first ``n_frames`` usable frames.

    Raises ValueError when fewer than two frames have three registered fibers.
    """
    usable = np.flatnonzero(registered.ok.sum(axis=1) >= SELFCAL_MIN_FIBERS)[:n_frames]
    if usable.size < 2:
        raise ValueError("self-calibration needs at least 2 frames with 3 registered fibers; "
                         f"this recording has {usable.size}")
    frames = [{d: f for d, f in registered.frame(int(g)).items() if f is not None}
              for g in usable]
    return self_calibrate(shape, frames, nominal).placement


@dataclass(frozen=True)
class PosedSession:
    """IK result per glove frame: ``theta`` (G, 28) and ``landmarks_mm`` (G, 21, 3), hub frame.

    Frames with no registered fiber have NaN; ``converged`` (G,).
    """

    t_ns: NDArray[np.int64]
    theta: FloatArray
    landmarks_mm: FloatArray
    converged: BoolArray
    iterations: NDArray[np.int64]
    seconds: float


def solve_session(registered: RegisteredSession, shape: HandShape, placement: HubPlacement,
                  progress: ProgressFn | None = None) -> PosedSession:
    """Stage 3 over every frame. Cost: ~0.4 ms per IK iteration (bound 10)."""
    started = time.perf_counter()
    n_g = registered.t_ns.size
    theta = np.full((n_g, 28), np.nan)
    landmarks = np.full((n_g, 21, 3), np.nan)
    converged = np.zeros(n_g, dtype=bool)
    iterations = np.zeros(n_g, dtype=np.int64)
    previous: FloatArray | None = None
    previous_t: float | None = None
    for g in range(n_g):
        fibers = registered.frame(g)
        t_s = float(registered.t_ns[g]) / 1e9
        if any(f is not None for f in fibers.values()):
            gap = None if previous_t is None else t_s - previous_t
            # A cold start begins with the palm on the hub seat (the neutral root
            # would put the wrist at the hub origin, too far for the bounded solve).
            initial = previous if previous is not None else root_for_placement(placement)
            result = solve_frame(shape, fibers, placement=placement, initial=initial,
                                 previous=previous, gap_s=gap)
            theta[g], converged[g] = result.theta, result.converged
            iterations[g] = result.iterations
            landmarks[g] = forward(shape, result.theta).landmarks
            previous, previous_t = result.theta, t_s
        report(progress, g + 1, n_g)
    return PosedSession(registered.t_ns, theta, landmarks, converged, iterations,
                        time.perf_counter() - started)
