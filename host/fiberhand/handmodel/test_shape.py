"""Tests of `scale_hand` and `HandShape`."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fiberhand.handmodel import (
    ANSUR2_BREADTH_TO_LENGTH,
    BUCHHOLZ_RATIOS,
    HandShape,
    scale_hand,
)
from fiberhand.simulator.data import data_file


@pytest.mark.parametrize("length", [160.0, 190.0, 215.0])
def test_bones_follow_buchholz_ratios(length: float) -> None:
    shape = scale_hand(length)
    r = BUCHHOLZ_RATIOS
    np.testing.assert_allclose(shape.bone_mm[0] / length, [0.251, 0.196, 0.158])
    np.testing.assert_allclose(shape.bone_mm[1:] / length, r[1:, 1:], rtol=1e-12)
    np.testing.assert_allclose(shape.finger_metacarpal_mm / length, r[1:, 0], rtol=1e-12)
    # The thumb metacarpal is the thumb chain's first moving bone.
    assert shape.bone_mm[0, 0] == pytest.approx(r[0, 0] * length)
    assert r[2, 1] == 0.277 and r[4, 3] == 0.093  # spot-check the table against data/README.md


def test_breadth_default_and_mcp_spread() -> None:
    shape = scale_hand(200.0)
    assert shape.hand_breadth_mm == pytest.approx(ANSUR2_BREADTH_TO_LENGTH * 200.0)
    wide = scale_hand(200.0, 100.0)
    span = wide.base_mm[1, 1] - wide.base_mm[4, 1]
    assert span == pytest.approx(0.70 * 100.0)
    assert np.all(np.diff(wide.base_mm[1:, 1]) < 0)  # index radial .. pinky ulnar
    assert wide.base_mm[2, 1] == 0.0  # middle ray on the x axis
    # Breadth changes the spread, not the bone lengths.
    np.testing.assert_allclose(wide.bone_mm, shape.bone_mm)


def test_ansur_ratio_matches_data_file() -> None:
    path = data_file("anthropometry/ansur2_hand_dims.csv")
    data = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding=None)
    ratio = float(np.mean(data["handbreadth"] / data["handlength"]))
    assert ratio == pytest.approx(ANSUR2_BREADTH_TO_LENGTH, abs=5e-5)


def test_middle_ray_closes_hand_length() -> None:
    shape = scale_hand(190.0)
    reach = shape.base_mm[2, 0] + shape.bone_mm[2].sum()
    assert reach == pytest.approx(190.0)
    assert shape.finger_cmc_mm[1, 0] == pytest.approx(190.0 * (1 - 0.928))


def test_locators_and_dorsum_plausible() -> None:
    shape = scale_hand(190.0)
    assert np.all((shape.locator_height_mm > 5.0) & (shape.locator_height_mm < 11.0))
    assert np.all((shape.locator_fraction > 0.0) & (shape.locator_fraction < 1.0))
    # Thinner distally: distal < intermediate < proximal for each finger.
    for d in range(1, 5):
        dist, inter, prox = (shape.locator_height_mm[i] for i in (d, 5 + d, 9 + d))
        assert dist < inter < prox
    assert shape.dorsum_mm[2] > 0.0


def test_thumb_rest_rotation_is_proper() -> None:
    r = scale_hand(190.0).thumb_rest_rotation
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    angle_from_index = math.degrees(math.acos(r[0, 0]))
    assert 40.0 <= angle_from_index <= 50.0
    assert r[1, 2] > 0.7  # thumbnail faces radially (pronated ~80 deg)


def test_roundtrip_and_validation() -> None:
    shape = scale_hand(205.0, 95.0)
    back = HandShape.from_dict(shape.to_dict())
    for f in dataclasses.fields(HandShape):
        np.testing.assert_array_equal(getattr(back, f.name), getattr(shape, f.name))
    with pytest.raises(ValueError):
        dataclasses.replace(shape, bone_mm=np.zeros((5, 2)))
    with pytest.raises(ValueError):
        dataclasses.replace(shape, bone_mm=-shape.bone_mm)
    with pytest.raises(ValueError):
        scale_hand(20.0)
    bumped = shape.perturbed(np.full((5, 3), 1.0))
    np.testing.assert_allclose(bumped.bone_mm, shape.bone_mm + 1.0)
