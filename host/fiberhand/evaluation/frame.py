"""One evaluation frame: align mocap to the hub, fit the mocap pose, compute the errors.

Decisions only; the maths is in `alignment`, `fit` and `metrics`. Order
(paper, "Evaluation Methodology"): per-frame hub alignment from the hub
markers -> hand markers into the hub frame -> per-digit validity (all the
digit's markers visible) -> fiber-to-marker error -> hand-model fit to the
markers (mocap ground truth) -> MKPE / F.MKPE against the glove's landmarks.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fiberhand.evaluation.alignment import HubAlignment, apply_rigid, hub_alignment
from fiberhand.evaluation.fit import MarkerFit, fit_hand_to_markers
from fiberhand.evaluation.markers import MARKER_SET, MarkerSet, digit_markers, markers_array
from fiberhand.evaluation.metrics import (
    FiberToMarker,
    KeypointErrors,
    PerDigit,
    fiber_to_marker_mm,
    keypoint_errors,
)
from fiberhand.handmodel import HandShape

FloatArray = NDArray[np.float64]
FrameStatus = Literal["ok", "no_alignment", "fit_failed"]


@dataclass(frozen=True)
class FrameEvaluation:
    """``status``: "ok"; "no_alignment" (fewer than 3 usable hub markers: nothing
    else computed); "fit_failed" (the marker fit did not converge: fiber-to-marker
    is reported, keypoints are not). ``markers_hub``: hand markers in the hub frame."""

    status: FrameStatus
    alignment: HubAlignment | None
    markers_hub: dict[str, FloatArray]
    digit_valid: NDArray[np.bool_]
    fiber: FiberToMarker | None
    fit: MarkerFit | None
    keypoints: KeypointErrors | None


def evaluate_frame(
    hub_markers_hub_frame: ArrayLike,
    hub_markers_mocap: ArrayLike,
    hand_markers_mocap: Mapping[str, ArrayLike],
    fibers_hub: PerDigit,
    landmarks_est: ArrayLike,
    shape: HandShape,
    initial_theta: ArrayLike,
    marker_set: MarkerSet = MARKER_SET,
    fit_iterations: int = 100,
) -> FrameEvaluation:
    """Evaluate one frame. Mocap inputs are in the mocap frame, NaN where occluded;
    ``fibers_hub`` and ``landmarks_est`` are the glove's hub-frame outputs.
    ``initial_theta``: the fit's start (the previous frame's fit, or the glove's IK
    pose, which is in the same hub frame). Cost: one `hub_alignment`, one
    `fiber_to_marker_mm`, one `fit_hand_to_markers` (bound ``fit_iterations``)."""
    labels = tuple(marker_set)
    empty = np.zeros(5, dtype=bool)
    align = hub_alignment(hub_markers_hub_frame, hub_markers_mocap)
    if align is None:
        return FrameEvaluation("no_alignment", None, {}, empty, None, None, None)
    measured = markers_array(hand_markers_mocap, labels)
    pts = apply_rigid(align.rotation, align.translation_mm, measured)
    markers_hub = {name: pts[i] for i, name in enumerate(labels)}
    on_fiber, valid = digit_markers(markers_hub, marker_set)
    fiber = fiber_to_marker_mm(fibers_hub, list(on_fiber))
    fit = fit_hand_to_markers(shape, markers_hub, initial_theta, marker_set, fit_iterations)
    if not fit.ok:
        return FrameEvaluation("fit_failed", align, markers_hub, valid, fiber, fit, None)
    kp = keypoint_errors(landmarks_est, fit.landmarks, valid)
    return FrameEvaluation("ok", align, markers_hub, valid, fiber, fit, kp)
