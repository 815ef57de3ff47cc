"""Range-of-motion protocol: contacts happen (checked by FK), trajectories are smooth and legal."""

from __future__ import annotations

import numpy as np
import pytest

from fiberhand.handmodel import (
    FINGERS,
    LANDMARK_INDEX,
    HandShape,
    forward,
    scale_hand,
    within_limits,
)
from fiberhand.simulator.rom import (
    RUB_STROKE,
    RUB_SURFACE_TO_L,
    min_jerk,
    pinch_pose,
    rom_motion,
    side_rub_pose,
)

SIZES = (195.0, 207.0, 220.0)


def _tip_distance(shape: HandShape, theta: np.ndarray, finger: str) -> float:
    lm = forward(shape, theta).landmarks
    thumb, tip = LANDMARK_INDEX["thumb_tip"], LANDMARK_INDEX[f"{finger}_tip"]
    return float(np.linalg.norm(lm[thumb] - lm[tip]))


@pytest.mark.parametrize("length", SIZES)
def test_pinch_brings_the_tips_together(length: float) -> None:
    shape = scale_hand(length)
    motion = rom_motion(shape)
    steps = {s.name: s for s in motion.steps}
    for finger in FINGERS:
        solve = pinch_pose(shape, finger)
        assert solve.converged and within_limits(solve.theta)
        step = steps[f"pinch_{finger}"]
        d = [_tip_distance(shape, motion.theta[i], finger) for i in range(step.start, step.stop)]
        assert min(d) < 5.0  # measured < 0.01 mm
        assert max(d) > 30.0  # and the step starts / ends apart


@pytest.mark.parametrize("length", SIZES)
def test_side_rub_keeps_the_thumb_on_the_index_side(length: float) -> None:
    shape = scale_hand(length)
    offset = RUB_SURFACE_TO_L * length
    for fraction in np.linspace(RUB_STROKE[0], RUB_STROKE[1], 2):
        solve = side_rub_pose(shape, float(fraction))
        pose = forward(shape, solve.theta)
        tip = pose.landmarks[LANDMARK_INDEX["thumb_tip"]]
        # Oracle: distance of the thumb tip from the index's middle-phalanx axis
        # (a segment) equals the surface offset, on the radial (+y local) side.
        a = pose.landmarks[LANDMARK_INDEX["index_pip"]]
        b = pose.landmarks[LANDMARK_INDEX["index_dip"]]
        s = np.clip(np.dot(tip - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        assert np.linalg.norm(tip - (a + s * (b - a))) == pytest.approx(offset, abs=0.5)
        assert np.dot(tip - a, pose.segment_rotation[1, 1][:, 1]) > 0.9 * offset


def test_protocol_shape_smoothness_and_labels() -> None:
    shape = scale_hand(205.0)
    m = rom_motion(shape)
    assert m.phase == "range_of_motion" and m.rate_hz == 60.0
    np.testing.assert_allclose(np.diff(m.t), 1 / 60)
    names = [s.name for s in m.steps]
    assert names == ["rest", "pinch_index", "pinch_middle", "pinch_ring", "pinch_pinky",
                     "palm_flat", "thumb_side_rub", "fist", "splay"]
    assert m.steps[0].start == 0 and m.steps[-1].stop == m.n_frames
    assert all(a.stop == b.start for a, b in zip(m.steps, m.steps[1:], strict=False))
    assert 20.0 < m.duration_s < 40.0
    assert all(within_limits(th) for th in m.theta)
    assert np.all(np.isnan(m.residual_mm)) and not np.any(m.flags)
    # Smooth: at most ~2.4 deg per frame (a 100 deg PIP move over 1 s with
    # minimum jerk peaks at 1.875 x the mean speed), no velocity jumps.
    vel = np.degrees(np.diff(m.theta, axis=0))
    assert np.abs(vel).max() < 3.5
    assert np.abs(np.diff(vel, axis=0)).max() < 0.2


def test_palm_flat_and_fist() -> None:
    shape = scale_hand(205.0)
    m = rom_motion(shape)
    steps = {s.name: s for s in m.steps}
    flat = forward(shape, m.theta[(steps["palm_flat"].start + steps["palm_flat"].stop) // 2])
    tips = flat.tips[1:]
    assert np.abs(tips[:, 2]).max() < 1e-9  # finger tips on the palm plane (the table)
    fist = forward(shape, m.theta[steps["fist"].start + 75])
    # Fist: every finger tip is palmar of the palm and closer to the wrist than its MCP.
    assert np.all(fist.tips[1:, 2] < -20.0)
    assert np.all(fist.tips[1:, 0] < fist.segment_origin[1:, 0, 0])


def test_min_jerk_profile() -> None:
    s = np.linspace(0.0, 1.0, 101)
    y = min_jerk(s)
    assert y[0] == 0.0 and y[-1] == 1.0 and y[50] == pytest.approx(0.5)
    assert np.all(np.diff(y) >= 0.0)
