"""Tests of the parameter, landmark and locator tables and the pose helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fiberhand.handmodel import (
    DIGITS,
    LANDMARK_NAMES,
    LANDMARKS,
    LOCATOR_NAMES,
    LOCATORS,
    LOWER_LIMITS,
    PARAMETER_INDEX,
    PARAMETER_NAMES,
    PARAMETERS,
    UPPER_LIMITS,
    clamp_to_limits,
    neutral_pose,
    within_limits,
)


def test_parameter_order_matches_design() -> None:
    expected = ["root_rx", "root_ry", "root_rz", "root_tx", "root_ty", "root_tz"]
    expected += ["thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp", "thumb_ip"]
    for finger in DIGITS[1:]:
        expected += [f"{finger}_mcp_flex", f"{finger}_mcp_abd", f"{finger}_pip", f"{finger}_dip"]
    expected += ["wrist_flex", "wrist_dev"]
    assert list(PARAMETER_NAMES) == expected
    assert len(PARAMETERS) == 28
    assert PARAMETER_INDEX["thumb_ip"] == 9 and PARAMETER_INDEX["pinky_dip"] == 25


def test_limits_complete_and_sane() -> None:
    for i, p in enumerate(PARAMETERS):
        assert p.source, p.name
        assert p.unit == ("mm" if p.name.startswith("root_t") else "rad")
        if i < 6:
            assert p.lower == -math.inf and p.upper == math.inf
        else:
            assert math.isfinite(p.lower) and math.isfinite(p.upper)
            assert p.lower < p.upper, p.name
            assert -math.radians(75) <= p.lower and p.upper <= math.radians(115), p.name
    deg = {p.name: (round(math.degrees(p.lower), 6), round(math.degrees(p.upper), 6))
           for p in PARAMETERS[6:]}
    for finger in DIGITS[1:]:
        assert deg[f"{finger}_mcp_flex"] == (-30, 90)
        assert deg[f"{finger}_mcp_abd"] == (-20, 20)
        assert deg[f"{finger}_pip"] == (0, 110)
        assert deg[f"{finger}_dip"] == (-10, 80)
    assert deg["thumb_cmc_abd"] == (0, 60)
    assert deg["thumb_mcp"] == (0, 55)
    assert deg["thumb_ip"] == (-15, 80)
    assert deg["wrist_flex"] == (-70, 70)
    assert deg["wrist_dev"] == (-30, 20)
    assert np.array_equal(LOWER_LIMITS, [p.lower for p in PARAMETERS])
    assert np.array_equal(UPPER_LIMITS, [p.upper for p in PARAMETERS])


def test_only_wrist_unobservable() -> None:
    hidden = [p.name for p in PARAMETERS if not p.observable_by_glove]
    assert hidden == ["wrist_flex", "wrist_dev"]


def test_landmark_table() -> None:
    expected = ["wrist", "palm_centre", "thumb_mcp", "thumb_ip", "thumb_tip"]
    for finger in DIGITS[1:]:
        expected += [f"{finger}_{j}" for j in ("mcp", "pip", "dip", "tip")]
    assert list(LANDMARK_NAMES) == expected
    assert len(LANDMARKS) == 21


def test_locator_table() -> None:
    expected = [f"{d}_distal" for d in DIGITS] + [f"{d}_intermediate" for d in DIGITS]
    expected += [f"{d}_proximal" for d in DIGITS[1:]]
    assert list(LOCATOR_NAMES) == expected
    for lc in LOCATORS:
        assert DIGITS[lc.digit] == lc.name.split("_")[0]
        assert lc.segment == {"distal": 2, "intermediate": 1, "proximal": 0}[lc.role]


def test_neutral_pose_inside_limits_and_flexed() -> None:
    theta = neutral_pose()
    assert theta.shape == (28,)
    assert within_limits(theta)
    for finger in DIGITS[1:]:
        assert theta[PARAMETER_INDEX[f"{finger}_mcp_flex"]] > 0
        assert theta[PARAMETER_INDEX[f"{finger}_pip"]] > 0


def test_clamp_to_limits() -> None:
    rng = np.random.default_rng(3)
    theta = rng.normal(scale=3.0, size=(50, 28))
    clamped = clamp_to_limits(theta)
    assert clamped.shape == theta.shape
    assert all(within_limits(row) for row in clamped)
    np.testing.assert_array_equal(clamped[:, :6], theta[:, :6])  # root unlimited
    inside = neutral_pose()
    np.testing.assert_array_equal(clamp_to_limits(inside), inside)
    assert not within_limits(theta[0])
    with pytest.raises(ValueError):
        clamp_to_limits(np.zeros(27))
