"""Self-calibration recovers a perturbed hub placement from a 2-second sequence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.fiberpath import root_for_placement, route_fiber
from fiberhand.glove import HubPlacement, load_glove
from fiberhand.handmodel import (
    DIGITS,
    LOWER_LIMITS,
    UPPER_LIMITS,
    forward,
    neutral_pose,
    scale_hand,
)
from fiberhand.ik.selfcal import self_calibrate

GLOVE = load_glove()
NOMINAL = GLOVE.hub.placement
SHAPE = scale_hand(NOMINAL.reference_hand_length_mm, NOMINAL.reference_hand_breadth_mm)


def sequence(placement: HubPlacement, n_frames: int = 120) -> list[dict[str, np.ndarray | None]]:
    """Two seconds at 60 Hz of every joint moving, fibers routed with the hub at ``placement``."""
    frames: list[dict[str, np.ndarray | None]] = []
    phase = np.arange(20)
    amplitude = np.where(phase % 4 == 1, 0.12, 0.4)  # abduction moves less than flexion
    for f in range(n_frames):
        theta = neutral_pose()
        theta[6:26] += amplitude * np.sin(2 * np.pi * 0.7 * f / 60 + phase)
        theta = root_for_placement(placement, np.clip(theta, LOWER_LIMITS, UPPER_LIMITS))
        pose = forward(SHAPE, theta)
        # Through the loop locators (the spline route): the IK's own model of the fiber.
        frames.append({d: route_fiber(pose, d, GLOVE.tunnel(d), GLOVE.fiber, model="spline")
                       .points_mm for d in DIGITS})
    return frames


def test_perturbed_placement_is_recovered() -> None:
    bias = Rotation.from_rotvec(np.radians([2.0, -1.5, 2.5])).as_matrix()
    true = HubPlacement(
        bias @ NOMINAL.rotation,
        NOMINAL.translation_mm + np.array([2.0, -3.0, 1.5]),
        NOMINAL.reference_hand_length_mm,
        NOMINAL.reference_hand_breadth_mm,
    )
    result = self_calibrate(SHAPE, sequence(true), NOMINAL)
    angle = np.degrees(
        Rotation.from_matrix(result.placement.rotation @ true.rotation.T).magnitude()
    )
    offset = np.linalg.norm(result.placement.translation_mm - true.translation_mm)
    assert angle < 0.5 and offset < 0.5, f"{angle:.3f} deg, {offset:.3f} mm"
    assert result.cost_final < result.cost_initial


def test_too_short_or_too_empty_sequences_are_refused() -> None:
    frames = sequence(NOMINAL, 2)
    with pytest.raises(ValueError, match="at least 2 frames"):
        self_calibrate(SHAPE, frames[:1], NOMINAL)
    sparse = [
        {d: (f if d in ("index", "middle") else None) for d, f in fr.items()} for fr in frames
    ]
    with pytest.raises(ValueError, match="at least 3 registered fibers"):
        self_calibrate(SHAPE, sparse, NOMINAL)
