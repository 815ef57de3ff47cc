"""One evaluation frame: align mocap to the hub, fit the mocap pose, compute the errors.

Decisions only; the maths is in `alignment`, `fit` and `metrics`. Order
(paper, "Evaluation Methodology"): per-frame hub alignment from the hub
markers -> hand markers into the hub frame -> per-digit validity (all the
digit's markers visible) -> fiber-to-marker error -> hand-model fit to the
markers (mocap ground truth) -> MKPE / F.MKPE against the glove's landmarks.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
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
class MocapReference:
    """The mocap side of one frame, which does not depend on the glove.

    ``status``: "ok"; "no_alignment" (fewer than 3 usable hub markers: nothing
    else computed); "fit_failed" (the marker fit did not converge: the
    markers are usable for fiber-to-marker, the pose is not).
    ``markers_hub``: hand markers in the hub frame; ``on_fiber``: per digit
    its loop markers (k, 3), NaN rows where occluded; ``digit_valid``: all
    of the digit's markers seen.
    """

    status: FrameStatus
    alignment: HubAlignment | None
    markers_hub: dict[str, FloatArray]
    on_fiber: tuple[FloatArray, ...]
    digit_valid: NDArray[np.bool_]
    fit: MarkerFit | None


def mocap_reference(
    hub_markers_hub_frame: ArrayLike,
    hub_markers_mocap: ArrayLike,
    hand_markers_mocap: Mapping[str, ArrayLike],
    shape: HandShape,
    initial_theta: ArrayLike,
    marker_set: MarkerSet = MARKER_SET,
    fit_iterations: int = 100,
    extra_starts: Sequence[ArrayLike] = (),
    fit_tol: float = 1e-12,
) -> MocapReference:
    """Align the mocap frame to the hub and fit the hand model to the markers.

    Mocap inputs are in the mocap frame, NaN where occluded. ``initial_theta``:
    the fit's start (the previous frame's fit, or the glove's IK pose, which
    is in the same hub frame); ``extra_starts`` and ``fit_tol`` (relative cost
    decrease that ends the fit) as in `fit_hand_to_markers`.
    Cost: one `hub_alignment`, one `fit_hand_to_markers` (bound ``fit_iterations``).
    """
    labels = tuple(marker_set)
    empty = np.zeros(5, dtype=bool)
    align = hub_alignment(hub_markers_hub_frame, hub_markers_mocap)
    if align is None:
        return MocapReference("no_alignment", None, {}, (), empty, None)
    measured = markers_array(hand_markers_mocap, labels)
    pts = apply_rigid(align.rotation, align.translation_mm, measured)
    markers_hub = {name: pts[i] for i, name in enumerate(labels)}
    on_fiber, valid = digit_markers(markers_hub, marker_set)
    fit = fit_hand_to_markers(shape, markers_hub, initial_theta, marker_set, fit_iterations,
                              tol=fit_tol, extra_starts=extra_starts)
    status: FrameStatus = "ok" if fit.ok else "fit_failed"
    return MocapReference(status, align, markers_hub, on_fiber, valid, fit)


def score_frame(
    reference: MocapReference, fibers_hub: PerDigit, landmarks_est: ArrayLike
) -> tuple[FiberToMarker | None, KeypointErrors | None]:
    """The glove's errors against one mocap reference (None where undefined)."""
    if reference.status == "no_alignment":
        return None, None
    fiber = fiber_to_marker_mm(fibers_hub, list(reference.on_fiber))
    if reference.fit is None or not reference.fit.ok:
        return fiber, None
    return fiber, keypoint_errors(landmarks_est, reference.fit.landmarks, reference.digit_valid)


@dataclass(frozen=True)
class FrameEvaluation:
    """``status`` as in `MocapReference`: with "no_alignment" nothing is computed,
    with "fit_failed" fiber-to-marker is reported and keypoints are not.
    ``markers_hub``: hand markers in the hub frame."""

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
    """Evaluate one frame: `mocap_reference`, then `score_frame` on the glove's
    hub-frame outputs ``fibers_hub`` and ``landmarks_est``."""
    ref = mocap_reference(hub_markers_hub_frame, hub_markers_mocap, hand_markers_mocap, shape,
                          initial_theta, marker_set, fit_iterations)
    fiber, kp = score_frame(ref, fibers_hub, landmarks_est)
    return FrameEvaluation(ref.status, ref.alignment, ref.markers_hub, ref.digit_valid, fiber,
                           ref.fit, kp)
