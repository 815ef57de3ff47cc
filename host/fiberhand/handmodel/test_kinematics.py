"""Tests of `forward`: rest pose, closed-form planar chains, frames, mirroring."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fiberhand.handmodel import (
    LANDMARK_INDEX,
    LOCATOR_INDEX,
    PARAMETER_INDEX,
    forward,
    mirror_points,
    mirror_rotation,
    neutral_pose,
    root_rotation,
    scale_hand,
)

FINGERS = ("index", "middle", "ring", "pinky")
SHAPE = scale_hand(190.0)


def _theta(**values: float) -> np.ndarray:
    theta = np.zeros(28)
    for name, value in values.items():
        theta[PARAMETER_INDEX[name]] = value
    return theta


def test_rest_pose_fingers_straight_along_x() -> None:
    pose = forward(SHAPE, np.zeros(28))
    lm = pose.landmarks
    np.testing.assert_array_equal(lm[LANDMARK_INDEX["wrist"]], 0.0)
    for d, finger in enumerate(FINGERS, start=1):
        pts = np.array([lm[LANDMARK_INDEX[f"{finger}_{j}"]] for j in ("mcp", "pip", "dip", "tip")])
        np.testing.assert_allclose(pts[:, 1:], np.tile(SHAPE.base_mm[d, 1:], (4, 1)), atol=1e-12)
        np.testing.assert_allclose(np.diff(pts[:, 0]), SHAPE.bone_mm[d], rtol=1e-12)
        expected = np.linalg.norm(SHAPE.base_mm[d] + [SHAPE.bone_mm[d].sum(), 0.0, 0.0])
        assert np.linalg.norm(pts[3]) == pytest.approx(expected)
        np.testing.assert_allclose(pose.distal_axis[d], [1.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(pose.segment_rotation[d], np.tile(np.eye(3), (3, 1, 1)))
    np.testing.assert_allclose(lm[LANDMARK_INDEX["middle_tip"]], [190.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.palm_rotation, np.eye(3))
    np.testing.assert_allclose(pose.dorsum_position, SHAPE.dorsum_mm)
    # Locators sit above their bone on the dorsal side at rest.
    for d, finger in enumerate(FINGERS, start=1):
        loc = pose.locators[LOCATOR_INDEX[f"{finger}_distal"]]
        assert loc[2] == pytest.approx(SHAPE.locator_height_mm[LOCATOR_INDEX[f"{finger}_distal"]])
        assert pose.landmarks[LANDMARK_INDEX[f"{finger}_dip"]][0] < loc[0] < pose.tips[d][0]


def test_palm_centre_is_centroid_of_wrist_and_mcps() -> None:
    pose = forward(SHAPE, neutral_pose())
    names = ["wrist"] + [f"{f}_mcp" for f in FINGERS]
    centroid = np.mean([pose.landmarks[LANDMARK_INDEX[n]] for n in names], axis=0)
    np.testing.assert_allclose(pose.landmarks[LANDMARK_INDEX["palm_centre"]], centroid, atol=1e-12)


@pytest.mark.parametrize("finger", FINGERS)
def test_mcp_90_points_finger_palmward(finger: str) -> None:
    pose = forward(SHAPE, _theta(**{f"{finger}_mcp_flex": math.pi / 2}))
    mcp = pose.landmarks[LANDMARK_INDEX[f"{finger}_mcp"]]
    tip = pose.landmarks[LANDMARK_INDEX[f"{finger}_tip"]]
    d = FINGERS.index(finger) + 1
    np.testing.assert_allclose(tip, mcp + [0.0, 0.0, -SHAPE.bone_mm[d].sum()], atol=1e-9)


def test_planar_chain_closed_form() -> None:
    rng = np.random.default_rng(11)
    for _ in range(50):
        d = int(rng.integers(1, 5))
        finger = FINGERS[d - 1]
        a, b, c = rng.uniform([-0.5, 0.0, -0.17], [1.57, 1.9, 1.4])
        pose = forward(SHAPE, _theta(**{f"{finger}_mcp_flex": a, f"{finger}_pip": b,
                                         f"{finger}_dip": c}))
        p, m, dd = SHAPE.bone_mm[d]
        x = p * math.cos(a) + m * math.cos(a + b) + dd * math.cos(a + b + c)
        z = -(p * math.sin(a) + m * math.sin(a + b) + dd * math.sin(a + b + c))
        expected = SHAPE.base_mm[d] + [x, 0.0, z]
        np.testing.assert_allclose(pose.landmarks[LANDMARK_INDEX[f"{finger}_tip"]], expected,
                                   atol=1e-9)
        np.testing.assert_allclose(pose.distal_axis[d],
                                   [math.cos(a + b + c), 0.0, -math.sin(a + b + c)], atol=1e-12)


def test_abduction_is_radial() -> None:
    pose = forward(SHAPE, _theta(index_mcp_abd=0.3))
    tip = pose.landmarks[LANDMARK_INDEX["index_tip"]]
    length = SHAPE.bone_mm[1].sum()
    np.testing.assert_allclose(
        tip, SHAPE.base_mm[1] + length * np.array([math.cos(0.3), math.sin(0.3), 0.0]), atol=1e-9)


def test_thumb_flexion_crosses_palm_and_abduction_is_palmar() -> None:
    rest = forward(SHAPE, np.zeros(28)).landmarks[LANDMARK_INDEX["thumb_tip"]]
    flexed = forward(SHAPE, _theta(thumb_cmc_flex=0.6, thumb_mcp=0.8, thumb_ip=1.2))
    tip = flexed.landmarks[LANDMARK_INDEX["thumb_tip"]]
    pinky_mcp = flexed.landmarks[LANDMARK_INDEX["pinky_mcp"]]
    assert tip[1] < rest[1] - 40.0  # moved ulnarly, across the palm
    assert np.linalg.norm(tip - pinky_mcp) < np.linalg.norm(rest - pinky_mcp) - 40.0
    abducted = forward(SHAPE, _theta(thumb_cmc_abd=0.8)).landmarks[LANDMARK_INDEX["thumb_tip"]]
    assert abducted[2] < rest[2] - 20.0  # palmar


def test_wrist_and_root_compose() -> None:
    rng = np.random.default_rng(5)
    theta = neutral_pose()
    base = forward(SHAPE, theta)
    theta[PARAMETER_INDEX["wrist_flex"]] = 0.4
    theta[PARAMETER_INDEX["wrist_dev"]] = -0.2
    rot = rng.uniform(-2.0, 2.0, 3)
    theta[0:3] = rot
    theta[3:6] = [10.0, -20.0, 30.0]
    moved = forward(SHAPE, theta)
    r_palm = root_rotation(*rot) @ _ry(0.4) @ _rz(-0.2)
    np.testing.assert_allclose(moved.palm_rotation, r_palm, atol=1e-12)
    np.testing.assert_allclose(moved.landmarks, base.landmarks @ r_palm.T + theta[3:6], atol=1e-9)
    np.testing.assert_allclose(moved.locators, base.locators @ r_palm.T + theta[3:6], atol=1e-9)
    np.testing.assert_allclose(moved.landmarks[0], theta[3:6])
    # Positive wrist flexion turns the hand towards the palm (-z).
    flexed = forward(SHAPE, _theta(wrist_flex=0.5)).landmarks[LANDMARK_INDEX["middle_tip"]]
    assert flexed[2] < 0.0


def test_rotations_are_proper() -> None:
    rng = np.random.default_rng(8)
    pose = forward(SHAPE, rng.uniform(-1.0, 1.0, 28))
    rots = pose.segment_rotation.reshape(-1, 3, 3)
    np.testing.assert_allclose(rots @ rots.transpose(0, 2, 1), np.tile(np.eye(3), (15, 1, 1)),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rots), 1.0)


def test_mirroring_is_an_involution() -> None:
    pose = forward(SHAPE, neutral_pose())
    np.testing.assert_array_equal(mirror_points(mirror_points(pose.landmarks)), pose.landmarks)
    m = mirror_rotation(pose.segment_rotation)
    np.testing.assert_allclose(np.linalg.det(m.reshape(-1, 3, 3)), 1.0)
    assert mirror_points(pose.landmarks)[LANDMARK_INDEX["thumb_tip"], 1] < 0.0


def test_rejects_wrong_length() -> None:
    with pytest.raises(ValueError):
        forward(SHAPE, np.zeros(22))


def _ry(a: float) -> np.ndarray:
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _rz(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
