"""Shared fixtures for the shape tests."""

from __future__ import annotations

import numpy as np
import pytest

from fiberhand.glove import FiberSpec


def make_fiber() -> FiberSpec:
    """The v1 fiber, built directly (the glove data file may not exist yet)."""
    return FiberSpec(
        n_points=251,
        spacing_mm=1.0,
        core_angles_rad=np.radians([0.0, 120.0, 240.0]),
        core_offset_mm=0.035,
        n_gratings=26,
        grating_spacing_mm=10.0,
        first_grating_from_tip_mm=10.0,
        bragg_nominal_pm=1511000.0 + 3000.0 * np.arange(26, dtype=np.float64),
        strain_gauge_factor=0.78,
        thermal_coeff_per_k=6.7e-6,
        channel_half_width_pm=1400.0,
    )


@pytest.fixture
def fiber() -> FiberSpec:
    return make_fiber()
