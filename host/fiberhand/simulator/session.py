"""One simulated session, frame by frame: true hand -> fibers -> wavelengths, and the mocap lab.

Per frame at time t of a `Motion` (world frame, the subject's true bones):

1. the hand in the world, ``forward(true_shape, theta)``, and in the hub
   frame, with its palm where this don's hub seat (`SessionState.placement`)
   puts it; their palms give ``world_from_hub``;
2. the fibers in the hub frame: `route_fiber` through the loops (moved by
   this don's loop offsets) into the glove's *true* tunnels;
3. the interrogator reads them (`Interrogator.read`), unless the frame falls
   in a gap of the glove stream (error source ``frame_gaps``);
4. the mocap lab captures the 26 markers (`MocapSystem.capture`), the loop
   markers where the fiber's tube pushed their loops (`loop_markers`: the
   rod route's ``loops_mm``; the spline leaves them on the locators), unless
   the error source ``loop_marker_motion`` is off;
5. all of it, with the truth, goes to the recording (`SessionWriter`).

`simulate_session` writes one MCAP file (and optionally the markers as C3D)
and returns the session's statistics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fiberhand.fiberpath import FiberRoute, RouteModel, root_for_placement, route_fiber
from fiberhand.glove import DIGITS, Glove
from fiberhand.handmodel import LOCATOR_INDEX, HandPose, forward
from fiberhand.parallel import report
from fiberhand.recording import ErrorSource as RecordedSource
from fiberhand.recording import SessionMetadata, SessionWriter, write_c3d
from fiberhand.simulator.mocap import MocapLab, MocapSystem
from fiberhand.simulator.motion import Motion
from fiberhand.simulator.sensor import (
    ErrorModel,
    GloveInstance,
    Interrogator,
    SessionState,
    shifted_loops,
)
from fiberhand.simulator.subjects import Subject

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
ProgressFn = Callable[[int], None]

#: Length of a glove-stream gap, frames (uniform): a dropped USB transfer or
#: a radio retry burst, 33-500 ms at 60 Hz.
GAP_FRAMES = (2, 30)


def world_from_hub(pose_world: HandPose, pose_hub: HandPose) -> FloatArray:
    """4x4 transform hub -> world from the same palm seen in both frames."""
    r = pose_world.palm_rotation @ pose_hub.palm_rotation.T
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = pose_world.palm_origin - r @ pose_hub.palm_origin
    return out


def loop_markers(pose_hub: HandPose, looped: HandPose, digit: str,
                 route: FiberRoute) -> dict[str, FloatArray]:
    """The loop markers of ``digit`` that the fiber's tube moved (hub frame; by marker name).

    A marker glued on a fabric loop goes where the tube pushed the loop: its
    model position (the locator of ``pose_hub``) plus the loop's displacement
    from its rest position in ``looped`` (the locators moved by this don's
    loop offsets, where the route's loops rest). Empty for a route that
    reports no loop displacement (the spline passes through the loops).
    """
    if route.loops_mm is None:
        return {}
    out = {}
    for role, centre in route.loops_mm.items():
        j = LOCATOR_INDEX[f"{digit}_{role}"]
        out[f"{digit}_{role}"] = pose_hub.locators[j] + (centre - looped.locators[j])
    return out


def gap_mask(n_frames: int, rate_hz: float, gaps_per_minute: float,
             rng: np.random.Generator) -> BoolArray:
    """Frames (n,) the glove stream drops: gaps start as a Poisson process, `GAP_FRAMES` long."""
    dropped = np.zeros(n_frames, dtype=bool)
    if gaps_per_minute <= 0.0:
        return dropped
    p_start = gaps_per_minute / (60.0 * rate_hz)
    k = 1  # the first frame is always there: a session starts with data
    while k < n_frames:
        if rng.random() < p_start:
            length = int(rng.integers(GAP_FRAMES[0], GAP_FRAMES[1] + 1))
            dropped[k : k + length] = True
            k += length
        k += 1
    return dropped


def recorded_sources(model: ErrorModel) -> tuple[RecordedSource, ...]:
    """The error model as the recording's metadata keeps it (name, switch, magnitude)."""
    return tuple(
        RecordedSource(name, s.enabled, {"magnitude": s.magnitude})
        for name, s in model.sources.items())


@dataclass(frozen=True)
class RecordedGeometry:
    """What a recording's glove saw geometrically, per frame (T): the true fibers (T, 5, n, 3),
    their tunnel start (T, 5), the bend at each grating (T, 5, n_gratings, 2) 1/mm and
    the loop markers the tube moved (hub frame, `loop_markers`).

    A world that differs only in the sensing (interrogator, core geometry) or the
    mocap shares it: `simulate_session` then skips the routes and the forward
    curvature, the costliest half of a frame, with the same result."""

    fibers_mm: FloatArray
    tunnel_start_index: FloatArray
    grating_k1k2: FloatArray
    moved_markers_hub: tuple[dict[str, FloatArray], ...] = ()  # per frame; () = none moved


@dataclass(frozen=True)
class SessionStats:
    """What one simulated session holds (for the manifest)."""

    path: Path
    c3d_path: Path | None
    frames: int
    duration_s: float
    glove_frames: int
    gaps: int
    lost_peak_fraction: float
    incomplete_fiber_fraction: float  # fiber end inside its tunnel (registration must fail)
    unconverged_route_fraction: float  # rod solves stopped at their iteration bound
    frames_with_occlusion: float  # fraction of frames missing >= 1 hand marker
    marker_occlusion_fraction: float  # fraction of hand-marker samples missing
    grating_k1k2: FloatArray | None = None  # (T, 5, n_gratings, 2) with keep_curvature
    moved_markers_hub: tuple[dict[str, FloatArray], ...] = ()  # per frame, keep_curvature

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path.name,
            "c3d": None if self.c3d_path is None else self.c3d_path.name,
            "frames": self.frames, "duration_s": self.duration_s,
            "glove_frames": self.glove_frames, "gaps": self.gaps,
            "lost_peak_fraction": self.lost_peak_fraction,
            "incomplete_fiber_fraction": self.incomplete_fiber_fraction,
            "unconverged_route_fraction": self.unconverged_route_fraction,
            "frames_with_occlusion": self.frames_with_occlusion,
            "marker_occlusion_fraction": self.marker_occlusion_fraction,
        }


def simulate_session(
    path: str | Path,
    glove: Glove,
    instance: GloveInstance,
    subject: Subject,
    session_index: int,
    state: SessionState,
    motion: Motion,
    model: ErrorModel,
    seed: int,
    *,
    lab: MocapLab | None = None,
    c3d: bool = True,
    progress: ProgressFn | None = None,
    geometry: RecordedGeometry | None = None,
    keep_curvature: bool = False,
    route_model: RouteModel = "rod",
) -> SessionStats:
    """Simulate ``motion`` worn by ``subject`` and write it to ``path`` (MCAP).

    ``seed`` drives the interrogator, the mocap noise and the gaps of this
    recording. With ``c3d`` the markers are also written next to it as
    ``<stem>.c3d``. ``progress`` is called with the number of frames done
    every `REPORT_EVERY` frames and at the end. Cost: about 15 ms per frame
    with the spline route, 18 with the rod (the five fiber routes about 6 of
    them; they and the forward models dominate), measured on the first 10 s of
    the ROM protocol on a 2-core machine with another job on it. ``geometry``:
    this recording's fibers, grating curvature and moved loop markers from a
    world with the same geometry (`RecordedGeometry`), which
    skips the routes and the forward curvature; ``keep_curvature``: return the
    grating curvature and moved loop markers of every frame in the stats, for such
    a world (with ``geometry`` there is nothing new to keep). ``route_model``:
    the fiber route (`route_fiber`); "spline" only for tests that need the
    estimators' own model of the world.
    """
    out = Path(path)
    shape = subject.true_shape
    rate = motion.rate_hz
    rng = np.random.default_rng([seed, 0x6A])
    dropped = gap_mask(motion.n_frames, rate, model.magnitude("frame_gaps"), rng)
    interrogator = Interrogator(instance, model, seed)
    loop_motion = model.magnitude("loop_marker_motion") > 0.0
    poses = [forward(shape, th) for th in motion.theta[:: max(1, motion.n_frames // 50)]]
    centre = np.mean([p.palm_origin for p in poses], axis=0)
    forearm = -np.mean([p.palm_rotation[:, 0] for p in poses], axis=0)
    mocap = MocapSystem(shape, glove.hub.markers_mm, glove.hub.marker_names, centre, forearm,
                        seed, model, lab)
    metadata = SessionMetadata.for_glove(
        glove, subject_id=f"S{subject.index:02d}", hand_length_mm=subject.hand_length_mm,
        hand_breadth_mm=subject.hand_breadth_mm, session_index=session_index,
        phase=motion.phase, seed=seed, rate_hz=rate, marker_names=mocap.marker_names,
        mocap_rate_hz=rate, error_sources=recorded_sources(model))
    n_hand = len(mocap.marker_names) - len(glove.hub.marker_names)
    n_points = glove.fiber.n_points
    t_ns = np.round(motion.t * 1e9).astype(np.int64)
    markers_all = np.empty((motion.n_frames, len(mocap.marker_names), 3))
    lost = total_peaks = incomplete = unconverged = 0
    previous: dict[str, FiberRoute | None] = dict.fromkeys(DIGITS)  # warm starts of the rod
    kept = (np.empty((motion.n_frames, len(DIGITS), glove.fiber.n_gratings, 2))
            if keep_curvature and geometry is None else None)
    kept_moved: list[dict[str, FloatArray]] = []
    with SessionWriter(out, metadata) as writer:
        for k in range(motion.n_frames):
            theta = motion.theta[k]
            pose_w = forward(shape, theta)
            pose_h = forward(shape, root_for_placement(state.placement, theta))
            w_from_h = world_from_hub(pose_w, pose_h)
            if geometry is None:
                looped = shifted_loops(pose_h, state)
                fibers = np.empty((len(DIGITS), n_points, 3))
                start = np.empty(len(DIGITS))
                moved: dict[str, FloatArray] = {}
                for d, digit in enumerate(DIGITS):
                    route = route_fiber(looped, digit, instance.tunnels[digit],
                                        instance.fibers[digit], previous[digit],
                                        model=route_model)
                    previous[digit] = route
                    unconverged += not route.converged
                    fibers[d], start[d] = route.points_mm, route.tunnel_start_mm
                    incomplete += not route.complete
                    moved |= loop_markers(pose_h, looped, digit, route)
                if kept is not None:
                    kept_moved.append(moved)
            else:
                fibers, start = geometry.fibers_mm[k], geometry.tunnel_start_index[k]
                moved = geometry.moved_markers_hub[k] if geometry.moved_markers_hub else {}
                incomplete += int(np.count_nonzero(start < 0.0))
            frame = mocap.capture(pose_w, w_from_h, with_object=motion.phase == "manipulation",
                                  moved_hub_mm=moved if loop_motion else {})
            markers_all[k] = frame.markers_mm
            by_digit = dict(zip(DIGITS, fibers, strict=True))
            bend = None
            if geometry is not None:
                bend = dict(zip(DIGITS, geometry.grating_k1k2[k], strict=True))
            elif kept is not None:
                bend = {d: interrogator.grating_curvature(d, f) for d, f in by_digit.items()}
                kept[k] = np.stack(list(bend.values()))
            glove_args: dict[str, Any] = {}
            if not dropped[k]:
                wl, valid = interrogator.read(by_digit, motion.t[k], curvature=bend)
                glove_args = {"wavelengths_pm": wl, "valid": valid}
                lost += int(np.count_nonzero(~valid))
                total_peaks += valid.size
            writer.write_frame(
                int(t_ns[k]), **glove_args, fibers_mm=fibers, tunnel_start_index=start,
                theta=theta, landmarks_mm=pose_w.landmarks, world_from_hub=w_from_h,
                markers_mm=frame.markers_mm, occluded=frame.occluded)
            report(progress, k + 1, motion.n_frames)
    c3d_path = None
    if c3d:
        c3d_path = out.with_suffix(".c3d")
        write_c3d(c3d_path, t_ns, mocap.marker_names, markers_all, rate_hz=rate)
    hand_missing = np.isnan(markers_all[:, :n_hand, 0])
    starts = np.flatnonzero(np.diff(dropped.astype(np.int8)) == 1)
    return SessionStats(
        path=out, c3d_path=c3d_path, frames=motion.n_frames, duration_s=motion.duration_s,
        glove_frames=int(np.count_nonzero(~dropped)), gaps=int(starts.size),
        lost_peak_fraction=lost / total_peaks if total_peaks else 0.0,
        incomplete_fiber_fraction=incomplete / (len(DIGITS) * motion.n_frames),
        unconverged_route_fraction=unconverged / (len(DIGITS) * motion.n_frames),
        frames_with_occlusion=float(np.mean(hand_missing.any(axis=1))),
        marker_occlusion_fraction=float(np.mean(hand_missing)),
        grating_k1k2=kept, moved_markers_hub=tuple(kept_moved))
