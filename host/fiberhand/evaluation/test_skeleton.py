"""Skeleton calibration against synthetic subjects with known bones (exact and noisy markers)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fiberhand.evaluation import (
    DIGIT_STARTS,
    MARKER_LABELS,
    MARKER_SET,
    fit_hand_to_markers,
    marker_positions,
    resolve_markers,
    with_digit_angles,
)
from fiberhand.evaluation._synthetic import markers_for_pose, random_pose
from fiberhand.evaluation.session import SkeletonError, session_skeleton
from fiberhand.evaluation.skeleton import (
    N_SKELETON,
    SKELETON_PARAMETERS,
    _metacarpal_unit,
    _shape_structure,
    apply_skeleton,
    calibrate_skeleton,
    select_calibration_frames,
    shape_jacobian,
    skeleton_lengths,
)
from fiberhand.glove import load_glove
from fiberhand.handmodel import DIGITS, HandShape, forward, neutral_pose, scale_hand
from fiberhand.simulator.subjects import perturb_bones

MODEL = scale_hand(205.0, 92.0)


def _subject(seed: int) -> tuple[np.ndarray, HandShape]:
    """Bones off the model by N(0, (7 % of each)^2), as the simulator draws them."""
    rng = np.random.default_rng(seed)
    delta = rng.normal(0.0, 1.0, N_SKELETON) * 0.07 * skeleton_lengths(MODEL)
    return delta, apply_skeleton(MODEL, delta)


def _capture(true_shape: HandShape, n: int, noise_mm: float, seed: int
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n random in-limit poses, their markers (+ noise) and model fits as starting poses."""
    rng = np.random.default_rng(seed)
    poses, markers, starts = [], [], []
    for _ in range(n):
        theta = random_pose(rng, wrist=False, root_mm=100.0)
        m = markers_for_pose(true_shape, theta)
        noisy = np.array([m[k] for k in MARKER_LABELS]) + rng.normal(0.0, noise_mm, (19, 3))
        init = neutral_pose()
        init[0:3] = theta[0:3] + rng.normal(0.0, 0.05, 3)
        init[3:6] = theta[3:6] + rng.normal(0.0, 5.0, 3)
        fit = fit_hand_to_markers(MODEL, dict(zip(MARKER_LABELS, noisy, strict=True)), init,
                                  extra_starts=[with_digit_angles(init, a)
                                                for a in DIGIT_STARTS.values()])
        poses.append(theta)
        markers.append(noisy)
        starts.append(fit.theta)
    return np.array(poses), np.array(markers), np.array(starts)


def test_apply_skeleton_is_the_simulators_perturbation() -> None:
    delta, shape = _subject(1)
    sim = perturb_bones(MODEL, delta[:15].reshape(5, 3), delta[15:])
    np.testing.assert_allclose(shape.bone_mm, sim.bone_mm, atol=1e-12)
    np.testing.assert_allclose(shape.base_mm, sim.base_mm, atol=1e-12)
    np.testing.assert_allclose(skeleton_lengths(shape) - skeleton_lengths(MODEL), delta,
                               atol=1e-9)
    assert len(SKELETON_PARAMETERS) == N_SKELETON == 19


def test_shape_jacobian_matches_central_differences() -> None:
    structure = _shape_structure(MODEL, MARKER_SET)
    unit = _metacarpal_unit(MODEL)
    rng = np.random.default_rng(2)
    h = 1e-5
    for _ in range(10):
        theta = random_pose(rng)
        pose = forward(MODEL, theta)
        jac = shape_jacobian(pose.segment_rotation, pose.palm_rotation, structure, unit)
        fd = np.empty_like(jac)
        for j in range(N_SKELETON):
            step = np.zeros(N_SKELETON)
            step[j] = h
            plus, minus = apply_skeleton(MODEL, step), apply_skeleton(MODEL, -step)
            fd[:, :, j] = (marker_positions(forward(plus, theta), resolve_markers(plus))
                           - marker_positions(forward(minus, theta), resolve_markers(minus))
                           ) / (2.0 * h)
        np.testing.assert_allclose(jac, fd, atol=1e-6)


@pytest.fixture(scope="module")
def exact():
    delta, true = _subject(3)
    poses, markers, starts = _capture(true, 40, 0.0, 4)
    return delta, true, poses, markers, starts


def test_exact_markers_recover_the_bones(exact) -> None:
    delta, true, poses, markers, starts = exact
    # Without the prior the adjustment is exact; with it (40 frames) biased by < 0.05 mm.
    free = calibrate_skeleton(MODEL, markers, starts, prior_sd_fraction=1e6)
    assert free.status == "converged" and free.calibrated.all()
    np.testing.assert_allclose(free.delta_mm, delta, atol=1e-6)
    cal = calibrate_skeleton(MODEL, markers, starts)
    assert cal.status == "converged"
    assert np.max(np.abs(cal.delta_mm - delta)) < 0.05
    assert np.max(np.abs(skeleton_lengths(MODEL) - skeleton_lengths(true))) > 3.0
    # Each frame refitted with the calibrated hand: landmarks within 0.1 mm of the truth.
    worst = 0.0
    for f in range(poses.shape[0]):
        fit = fit_hand_to_markers(cal.shape, dict(zip(MARKER_LABELS, markers[f], strict=True)),
                                  cal.theta[f])
        worst = max(worst, float(np.abs(fit.landmarks - forward(true, poses[f]).landmarks).max()))
    assert worst < 0.1


def test_noisy_markers_stay_within_the_stated_spread() -> None:
    delta, true = _subject(5)
    poses, markers, starts = _capture(true, 60, 0.15, 6)
    cal = calibrate_skeleton(MODEL, markers, starts)
    err = cal.delta_mm - delta
    # 0.15 mm marker noise, 60 frames: lengths within 0.5 mm (worst 0.17-0.26 mm on six
    # seeds, |err| / sd <= 2.3), the reported SD consistent (|err| < 4 sd), rms the noise's.
    assert np.max(np.abs(err)) < 0.5
    assert np.all(np.abs(err) < 4.0 * cal.sd_mm)
    assert 0.15 < cal.rms_mm < 0.30  # sqrt(3) x 0.15 = 0.26 less the fit's dof
    tips = []
    for f in range(poses.shape[0]):
        tips.append(np.linalg.norm(forward(cal.shape, cal.theta[f]).tips
                                   - forward(true, poses[f]).tips, axis=1).mean())
    assert np.median(tips) < 1.0


def test_a_digit_never_fully_seen_keeps_the_models_bones(exact) -> None:
    delta, _, _, markers, starts = exact
    hidden = markers.copy()
    hidden[:, MARKER_LABELS.index("ring_intermediate")] = np.nan
    cal = calibrate_skeleton(MODEL, hidden, starts)
    ring = [i for i, n in enumerate(SKELETON_PARAMETERS) if n.startswith("ring_")]
    assert not cal.calibrated[ring].any() and cal.calibrated.sum() == N_SKELETON - 4
    assert np.all(cal.delta_mm[ring] == 0.0)
    assert cal.digit_frames[DIGITS.index("ring")] == 0
    others = [i for i in range(N_SKELETON) if i not in ring]
    assert np.max(np.abs(cal.delta_mm[others] - delta[others])) < 0.05


def test_frame_selection_spreads_and_skips_occluded_frames(exact) -> None:
    _, _, _, markers, _ = exact
    mk = markers.copy()
    mk[::2, MARKER_LABELS.index("pinky_distal")] = np.nan  # pinky seen in odd frames only
    chosen = select_calibration_frames(mk, MODEL, per_digit=5)
    assert np.all(np.diff(chosen) > 0) and chosen.size <= 25
    only_pinky = select_calibration_frames(
        np.where(np.isin(np.arange(19), [MARKER_LABELS.index(n) for n in MARKER_LABELS
                                         if n.startswith("pinky") or "dorsum" in n
                                         or n == "thumb_cmc"])[None, :, None], mk, np.nan),
        MODEL, per_digit=5)
    assert only_pinky.size == 5 and np.all(only_pinky % 2 == 1)
    every = select_calibration_frames(markers, MODEL, per_digit=1000)
    assert every.size == markers.shape[0]


def test_a_session_without_a_range_of_motion_is_refused(tmp_path) -> None:
    from fiberhand.simulator._synthetic import short_session
    from fiberhand.simulator.sensor import ErrorModel

    # 0.1 s: 6 frames, fewer than the skeleton needs for any digit.
    _, s = short_session(tmp_path / "short.mcap", ErrorModel.clean(), seconds=0.1)
    with pytest.raises(SkeletonError, match="range-of-motion frames"):
        session_skeleton(s, load_glove(), MODEL)
    none = dataclasses.replace(s, has_markers=np.zeros_like(s.has_markers))
    with pytest.raises(SkeletonError):
        session_skeleton(none, load_glove(), MODEL)
