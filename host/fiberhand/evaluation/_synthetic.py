"""Test support: random in-limit hand poses and the markers they produce."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fiberhand.evaluation.markers import MARKER_LABELS, marker_positions, resolve_markers
from fiberhand.handmodel import LOWER_LIMITS, N_PARAMETERS, UPPER_LIMITS, HandShape, forward

FloatArray = NDArray[np.float64]


def random_pose(rng: np.random.Generator, wrist: bool = True, root_mm: float = 300.0) -> FloatArray:
    """Joint angles uniform within their limits (wrist zero unless ``wrist``), any root."""
    th = np.zeros(N_PARAMETERS)
    j = np.arange(6, N_PARAMETERS if wrist else 26)
    th[j] = rng.uniform(LOWER_LIMITS[j], UPPER_LIMITS[j])
    th[0:3] = rng.uniform(-np.pi, np.pi, 3)
    th[3:6] = rng.uniform(-root_mm, root_mm, 3)
    return th


def markers_for_pose(shape: HandShape, theta: FloatArray) -> dict[str, FloatArray]:
    """The 19 `MARKER_SET` markers (world/hub frame) of a pose, exact."""
    pos = marker_positions(forward(shape, theta), resolve_markers(shape))
    return {name: pos[i] for i, name in enumerate(MARKER_LABELS)}
