"""MARKER_SET layout, marker points on the model, and their Jacobians vs finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from fiberhand.evaluation import (
    MARKER_LABELS,
    MARKER_SET,
    digit_markers,
    marker_jacobians,
    marker_positions,
    resolve_markers,
)
from fiberhand.evaluation._synthetic import random_pose
from fiberhand.handmodel import DIGITS, LOCATOR_INDEX, N_PARAMETERS, forward, scale_hand


def test_marker_set_counts() -> None:
    assert len(MARKER_SET) == 19
    per_digit = {d: sum(s.digit == d for s in MARKER_SET.values()) for d in DIGITS}
    assert per_digit == {"thumb": 4, "index": 3, "middle": 3, "ring": 3, "pinky": 3}
    assert sum(s.digit is None for s in MARKER_SET.values()) == 3
    assert MARKER_LABELS == tuple(MARKER_SET)


def test_locator_markers_are_the_locators() -> None:
    shape = scale_hand(185.0)
    res = resolve_markers(shape)
    for seed in range(5):
        pose = forward(shape, random_pose(np.random.default_rng(seed)))
        pos = marker_positions(pose, res)
        for i, spec in enumerate(MARKER_SET.values()):
            if spec.body == "locator":
                np.testing.assert_allclose(pos[i], pose.locators[LOCATOR_INDEX[spec.locator]],
                                           atol=1e-12)


def test_palm_markers_are_fixed_in_the_palm_frame() -> None:
    shape = scale_hand(200.0)
    res = resolve_markers(shape)
    th = random_pose(np.random.default_rng(9))
    pose = forward(shape, th)
    pos = marker_positions(pose, res)
    length = shape.hand_length_mm
    i = MARKER_LABELS.index("dorsum_index_mcp")
    expect = pose.palm_origin + pose.palm_rotation @ (shape.base_mm[1] + (0.0, 0.0, 0.05 * length))
    np.testing.assert_allclose(pos[i], expect, atol=1e-12)
    # Rest pose: the palm frame is the world frame.
    rest = marker_positions(forward(shape, np.zeros(N_PARAMETERS)), res)
    np.testing.assert_allclose(rest[MARKER_LABELS.index("dorsum_wrist")],
                               np.array([0.05, -0.05, 0.05]) * length, atol=1e-12)
    # Thumb metacarpal marker: rest thumb frame at the CMC.
    j = MARKER_LABELS.index("thumb_metacarpal")
    r0 = shape.thumb_rest_rotation
    local = np.array([0.6 * shape.bone_mm[0, 0], 0.0, 0.045 * length])
    np.testing.assert_allclose(rest[j], shape.base_mm[0] + r0 @ local, atol=1e-12)
    # Palm markers keep their distances under digit motion, digit markers do not.
    th2 = th.copy()
    th2[6:26] = random_pose(np.random.default_rng(10))[6:26]
    pos2 = marker_positions(forward(shape, th2), res)
    palm = [i for i, s in enumerate(MARKER_SET.values()) if s.body == "palm"]
    np.testing.assert_allclose(pos2[palm], pos[palm], atol=1e-9)


@pytest.mark.parametrize("length", [150.0, 190.0, 230.0])
def test_marker_jacobians_vs_finite_differences(length: float) -> None:
    shape = scale_hand(length)
    res = resolve_markers(shape)
    worst = 0.0
    for seed in range(15):
        th = random_pose(np.random.default_rng(seed))
        jac = marker_jacobians(forward(shape, th), res)
        h = 1e-6
        fd = np.empty_like(jac)
        for k in range(N_PARAMETERS):
            step = np.zeros(N_PARAMETERS)
            step[k] = h
            plus = marker_positions(forward(shape, th + step), res)
            minus = marker_positions(forward(shape, th - step), res)
            fd[:, :, k] = (plus - minus) / (2 * h)
        worst = max(worst, float(np.max(np.abs(jac - fd) / np.maximum(1.0, np.abs(fd)))))
    assert worst < 1e-6


def test_digit_markers_validity_and_on_fiber_selection() -> None:
    shape = scale_hand(190.0)
    pose = forward(shape, random_pose(np.random.default_rng(0)))
    pos = marker_positions(pose, resolve_markers(shape))
    markers = dict(zip(MARKER_LABELS, pos, strict=True))
    markers["thumb_cmc"] = np.full(3, np.nan)  # off-fiber, but still the thumb's
    del markers["ring_distal"]  # missing = occluded
    on_fiber, valid = digit_markers(markers)
    assert valid.tolist() == [False, True, True, False, True]
    assert [m.shape[0] for m in on_fiber] == [2, 3, 3, 3, 3]
    assert np.isnan(on_fiber[3]).any() and np.all(np.isfinite(on_fiber[0]))
