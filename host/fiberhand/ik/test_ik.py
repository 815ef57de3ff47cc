"""IK tests: fibers routed from known poses through the same hand model and glove, solved back."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.fiberpath import root_for_placement, route_fiber
from fiberhand.glove import load_glove
from fiberhand.handmodel import (
    DIGITS,
    LOWER_LIMITS,
    UPPER_LIMITS,
    forward,
    neutral_pose,
    scale_hand,
)
from fiberhand.ik import (
    IkWeights,
    WorldTransform,
    build_residuals,
    dorsum_target,
    solve_frame,
    to_world,
)
from fiberhand.ik.solver import free_parameters

GLOVE = load_glove()
PLACEMENT = GLOVE.hub.placement
SHAPE = scale_hand(PLACEMENT.reference_hand_length_mm, PLACEMENT.reference_hand_breadth_mm)
DIGIT_ANGLES = slice(6, 26)


def random_pose(rng: np.random.Generator) -> np.ndarray:
    theta = np.zeros(28)
    theta[DIGIT_ANGLES] = rng.uniform(LOWER_LIMITS[DIGIT_ANGLES], UPPER_LIMITS[DIGIT_ANGLES])
    return root_for_placement(PLACEMENT, theta)


def fibers_for(theta: np.ndarray) -> dict[str, np.ndarray]:
    """The fibers as the IK's model has them: through the loop locators (the spline route)."""
    pose = forward(SHAPE, theta)
    return {d: route_fiber(pose, d, GLOVE.tunnel(d), GLOVE.fiber, model="spline").points_mm
            for d in DIGITS}


def test_random_poses_are_recovered() -> None:
    rng = np.random.default_rng(2026)
    tip_err, angle_err = [], []
    for _ in range(200):
        truth = random_pose(rng)
        result = solve_frame(SHAPE, fibers_for(truth), placement=PLACEMENT, iterations=30)
        assert result.converged and set(result.digit_status) == {"ok"}
        tips = forward(SHAPE, result.theta).tips
        tip_err.append(np.max(np.linalg.norm(tips - forward(SHAPE, truth).tips, axis=1)))
        angle_err.append(
            np.degrees(np.max(np.abs(result.theta[DIGIT_ANGLES] - truth[DIGIT_ANGLES])))
        )
    assert max(tip_err) < 0.1, f"worst fingertip error {max(tip_err):.4f} mm"
    assert max(angle_err) < 0.5, f"worst joint angle error {max(angle_err):.4f} deg"


@pytest.mark.parametrize("with_previous", [False, True])
def test_jacobian_of_every_residual_matches_finite_differences(with_previous: bool) -> None:
    rng = np.random.default_rng(7)
    truth = random_pose(rng)
    fibers = fibers_for(truth)
    theta = truth + rng.normal(0.0, 0.05, 28)  # off the solution so every residual is non-zero
    theta[26:28] = 0.0
    free = free_parameters({d: True for d in DIGITS})
    previous = truth + 0.01 if with_previous else None
    target = dorsum_target(SHAPE, PLACEMENT)
    theta[6] = UPPER_LIMITS[6] + 0.05  # one limit active
    res = build_residuals(SHAPE, theta, fibers, target, previous, free, IkWeights())
    r0, j = res.stacked()
    eps = 1e-6
    for i in np.flatnonzero(free):
        dp, dm = theta.copy(), theta.copy()
        dp[i] += eps
        dm[i] -= eps
        rp, _ = build_residuals(SHAPE, dp, fibers, target, previous, free, IkWeights()).stacked()
        rm, _ = build_residuals(SHAPE, dm, fibers, target, previous, free, IkWeights()).stacked()
        fd = (rp - rm) / (2 * eps)
        scale = max(1.0, float(np.max(np.abs(fd))))
        assert np.max(np.abs(fd - j[:, i])) < 1e-5 * scale, f"parameter {i}"
    assert set(res.terms) >= {
        "distal_position",
        "distal_axis",
        "spline",
        "dorsum_orientation",
        "dorsum_position",
        "dorsum_plane",
        "limits",
    }
    assert ("previous" in res.terms) == with_previous


def test_missing_fiber_solves_the_others_and_marks_the_digit() -> None:
    rng = np.random.default_rng(3)
    truth = random_pose(rng)
    fibers: dict[str, np.ndarray | None] = dict(fibers_for(truth))
    fibers["ring"] = None
    result = solve_frame(SHAPE, fibers, placement=PLACEMENT, iterations=30)
    assert result.digit_status[DIGITS.index("ring")] == "fiber_missing"
    assert np.isnan(result.digit_rms_mm[DIGITS.index("ring")])
    ring = slice(6 + 4 * 3, 6 + 4 * 4)
    assert np.allclose(result.theta[ring], neutral_pose()[ring])  # held, not solved
    tips_err = np.linalg.norm(
        forward(SHAPE, result.theta).tips - forward(SHAPE, truth).tips, axis=1
    )
    for d, digit in enumerate(DIGITS):
        if digit != "ring":
            assert tips_err[d] < 0.1


def test_iteration_bound_is_reported_honestly() -> None:
    truth = random_pose(np.random.default_rng(4))
    result = solve_frame(SHAPE, fibers_for(truth), placement=PLACEMENT, iterations=1)
    assert result.iterations == 1 and not result.converged
    assert set(result.digit_status) == {"not_converged"}


def test_previous_frame_term_and_gap() -> None:
    truth = random_pose(np.random.default_rng(5))
    fibers = fibers_for(truth)
    first = solve_frame(SHAPE, fibers, placement=PLACEMENT, iterations=30)
    # A recent previous solution: the term is on and (being consistent) costs ~nothing.
    again = solve_frame(SHAPE, fibers, placement=PLACEMENT, previous=first.theta, gap_s=1 / 60)
    assert "previous" in again.cost_by_term and again.cost_by_term["previous"] < 1e-10
    stale = solve_frame(SHAPE, fibers, placement=PLACEMENT, previous=first.theta, gap_s=2.0)
    assert "previous" not in stale.cost_by_term


def test_world_transform_poses_the_hand_rigidly() -> None:
    truth = random_pose(np.random.default_rng(6))
    world = WorldTransform(
        Rotation.from_rotvec([0.3, -0.5, 1.1]).as_matrix(), np.array([100.0, -20.0, 500.0])
    )
    in_world = forward(SHAPE, to_world(truth, world)).landmarks
    expected = forward(SHAPE, truth).landmarks @ world.rotation.T + world.translation_mm
    assert np.allclose(in_world, expected, atol=1e-9)


def test_bad_fiber_input_is_refused() -> None:
    fibers: dict[str, np.ndarray | None] = dict(fibers_for(random_pose(np.random.default_rng(8))))
    fibers["index"] = np.full((251, 3), np.nan)
    with pytest.raises(ValueError, match="index"):
        solve_frame(SHAPE, fibers, placement=PLACEMENT)
