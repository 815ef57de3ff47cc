"""Evaluation over a recording: the mocap reference of every frame, then the glove's scores.

`session_reference` runs `mocap_reference` on every mocap frame of a
recording (hub alignment from the hub markers, hand-model fit to the hand
markers), warm-starting each fit from the previous one; a cold start (the
first frame, or after a frame with no fit) begins at the glove's nominal hub
seat with the extra digit starts of `DIGIT_STARTS`. It depends only on the mocap
side, so one reference scores every condition (base, aligned, firmware).

`score_session` scores a glove output (per glove frame: registered fibers
and IK landmarks, hub frame) against it, frame by frame at equal timestamps.

`score_against_truth` scores landmarks against a simulated recording's true
pose instead (its ``/truth/pose``: the subject's true bones, moved into the
hub frame by the true hub pose): how far the output is from the hand, not
from the mocap's estimate of it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fiberhand.evaluation.fit import DIGIT_STARTS, with_digit_angles
from fiberhand.evaluation.frame import MocapReference, mocap_reference, score_frame
from fiberhand.evaluation.markers import MARKER_SET, MarkerSet
from fiberhand.evaluation.metrics import keypoint_errors
from fiberhand.fiberpath import root_for_placement
from fiberhand.glove import DIGITS, Glove
from fiberhand.handmodel import N_LANDMARKS, HandShape
from fiberhand.parallel import report
from fiberhand.recording import Session

FloatArray = NDArray[np.float64]
ProgressFn = Callable[[int], None]

#: Relative cost decrease that ends a frame's marker fit. Warm-started fits
#: then stop within 0.01 mm (median) of fits run to 1e-12, at about a quarter
#: of the iterations; landmark errors are reported to 0.01 mm.
SESSION_FIT_TOL = 1e-5


@dataclass(frozen=True)
class SessionReference:
    """``references[k]``: the `MocapReference` at ``t_ns[k]`` (mocap frames only)."""

    t_ns: NDArray[np.int64]
    references: tuple[MocapReference, ...]

    def fit_ok_fraction(self) -> float:
        return float(np.mean([r.status == "ok" for r in self.references])) if self.references \
            else float("nan")


def session_reference(session: Session, glove: Glove, shape: HandShape,
                      marker_set: MarkerSet = MARKER_SET,
                      progress: ProgressFn | None = None) -> SessionReference:
    """The mocap reference of every mocap frame of ``session`` (hand markers by label).

    Raises ValueError when the recording lacks a hand or hub marker label.
    """
    names = session.marker_names
    missing = [n for n in (*marker_set, *glove.hub.marker_names) if n not in names]
    if missing:
        raise ValueError(f"{session.path.name}: the recording has no marker(s) "
                         f"{', '.join(missing)}")
    hand_idx = [names.index(n) for n in marker_set]
    hub_idx = [names.index(n) for n in glove.hub.marker_names]
    cold = root_for_placement(glove.hub.placement)
    frames = np.flatnonzero(session.has_markers)
    refs: list[MocapReference] = []
    previous: FloatArray | None = None
    for j, k in enumerate(frames):
        markers = session.markers_mm[k]
        hand = {n: markers[i] for n, i in zip(marker_set, hand_idx, strict=True)}
        if previous is None:
            start, extra = cold, [with_digit_angles(cold, a) for a in DIGIT_STARTS.values()]
        else:
            start, extra = previous, []
        ref = mocap_reference(glove.hub.markers_mm, markers[hub_idx], hand, shape, start,
                              marker_set, extra_starts=extra, fit_tol=SESSION_FIT_TOL)
        refs.append(ref)
        # A fit that hit its bound is still near the hand: the next frame starts
        # there; only a frame without a fit (no alignment, too few markers) resets.
        usable = ref.fit is not None and ref.fit.status != "too_few_markers"
        previous = ref.fit.theta if usable and ref.fit is not None else None
        report(progress, j + 1, frames.size)
    return SessionReference(session.t_ns[frames], tuple(refs))


@dataclass(frozen=True)
class SessionScores:
    """Per glove frame (G): the metrics, NaN where undefined.

    ``landmark_mm`` (G, 21): each landmark's error where it entered MKPE.
    """

    t_ns: NDArray[np.int64]
    fiber_to_marker_mm: FloatArray
    mkpe_mm: FloatArray
    fmkpe_mm: FloatArray
    per_finger_tip_mm: FloatArray
    landmark_mm: FloatArray


def score_session(reference: SessionReference, t_ns: NDArray[np.int64], fibers_mm: FloatArray,
                  fibers_ok: NDArray[np.bool_], landmarks_mm: FloatArray) -> SessionScores:
    """Score glove outputs (G frames at ``t_ns``) against ``reference`` at equal timestamps.

    ``fibers_mm`` (G, 5, n, 3) with ``fibers_ok`` (G, 5); ``landmarks_mm``
    (G, 21, 3), NaN where the IK had no fiber. Frames without a mocap frame
    at the same time stay NaN.
    """
    n_g = t_ns.size
    f2m, mkpe, fmkpe = (np.full(n_g, np.nan) for _ in range(3))
    tips = np.full((n_g, len(DIGITS)), np.nan)
    per_landmark = np.full((n_g, N_LANDMARKS), np.nan)
    where = np.searchsorted(reference.t_ns, t_ns)
    for g in range(n_g):
        j = int(where[g])
        if j >= reference.t_ns.size or reference.t_ns[j] != t_ns[g]:
            continue
        fibers = [fibers_mm[g, d] if fibers_ok[g, d] else None for d in range(len(DIGITS))]
        landmarks = landmarks_mm[g]
        fiber, kp = score_frame(reference.references[j], fibers, landmarks)
        if fiber is not None:
            f2m[g] = fiber.mean_mm
        if kp is not None and np.all(np.isfinite(landmarks)):
            mkpe[g], fmkpe[g], tips[g] = kp.mkpe_mm, kp.fmkpe_mm, kp.per_finger_tip_mm
            per_landmark[g] = np.where(kp.used, kp.landmark_mm, np.nan)
    return SessionScores(t_ns, f2m, mkpe, fmkpe, tips, per_landmark)


@dataclass(frozen=True)
class TruthScores:
    """Per frame (G): MKPE and F.MKPE against the true pose, NaN where either side has none."""

    t_ns: NDArray[np.int64]
    mkpe_mm: FloatArray
    fmkpe_mm: FloatArray


def true_landmarks_hub(session: Session) -> FloatArray:
    """The true landmarks (T, 21, 3) in the hub frame (NaN where the recording has no pose)."""
    r = session.world_from_hub[:, :3, :3]
    t = session.world_from_hub[:, :3, 3]
    # p_hub = R^T (p_world - t), per frame.
    return np.einsum("tji,tkj->tki", r, session.landmarks_mm - t[:, None, :])


def score_against_truth(session: Session, t_ns: NDArray[np.int64],
                        landmarks_mm: FloatArray) -> TruthScores:
    """Landmarks (G, 21, 3, hub frame, at ``t_ns``) against ``session``'s true pose at equal
    timestamps; every landmark counts (the truth has no occlusion)."""
    truth = true_landmarks_hub(session)
    where = np.searchsorted(session.t_ns, t_ns)
    n_g = t_ns.size
    mkpe, fmkpe = np.full(n_g, np.nan), np.full(n_g, np.nan)
    for g in range(n_g):
        k = int(where[g])
        if (k >= session.t_ns.size or session.t_ns[k] != t_ns[g] or not session.has_pose[k]
                or not np.all(np.isfinite(landmarks_mm[g]))):
            continue
        kp = keypoint_errors(landmarks_mm[g], truth[k])
        mkpe[g], fmkpe[g] = kp.mkpe_mm, kp.fmkpe_mm
    return TruthScores(t_ns, mkpe, fmkpe)
