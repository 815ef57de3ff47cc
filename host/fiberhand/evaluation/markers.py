"""The mocap hand marker set (19 markers) and its points/Jacobians on the hand model.

Paper (Experiments, "Experimental Setup"): 19 hand markers, three per finger
and four on the thumb on top of the fiber loops, three on the dorsum (plus 7
on the routing hub, see `alignment`). This module is the one table that says
where each marker sits on the model (`MARKER_SET`) and evaluates it.

Placement (estimates, scaled by hand length L so they follow `HandShape`):

- finger/thumb loop markers ``<digit>_distal``, ``<digit>_intermediate``,
  ``<digit>_proximal``: exactly at the hand model's locator of the same name
  (``shape.locator_fraction`` along the bone, ``shape.locator_height_mm``
  dorsal), i.e. on the fiber loop. The thumb has no ``_proximal`` locator.
- ``thumb_metacarpal``: on the thumb metacarpal (segment 0) at 0.6 of the
  bone, 0.045 L along its dorsal (thumbnail-side) axis. Glove v1 has no
  fiber loop there (the thumb fiber leaves the MCP for the hub's radial
  entrance, about 20 mm away), so this marker is on the skin, not on the
  fiber: it counts for the thumb's validity and the fit, not for
  fiber-to-marker.
- ``thumb_cmc``: fixed on the palm body over the thumb CMC joint,
  ``base_mm[thumb] + (0, 0.03, 0.03) L`` (radial, dorsal).
- ``dorsum_index_mcp``, ``dorsum_pinky_mcp``: on the palm body 0.05 L dorsal
  of the index / pinky MCP joint centres (the metacarpal heads; 0.05 L is
  the model's dorsal skin height, ``DORSUM_HEIGHT_TO_L``).
- ``dorsum_wrist``: on the palm body at (0.05 L, -0.05 L, 0.05 L) from the
  wrist joint centre: dorsal, just distal of the wrist, slightly ulnar (off
  the line of the other two so the three span the palm plane).

A real capture places markers by hand; pass another table of the same form
(with offsets measured, e.g. by a static calibration pose) to the fit.
``on_fiber`` marks the markers that sit on a fiber loop: those enter the
fiber-to-marker error. All of a digit's markers (``digit``) decide whether
the digit is valid in a frame.

Jacobians use the revolute formula, column i = a_i x (p - o_i) for the joints
between the marker's body and the world (``HandPose.joint_axes`` /
``joint_origins``), a_i for the root translations, as in
`fiberhand.handmodel.kinematics`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fiberhand.handmodel import (
    DIGITS,
    LOCATOR_INDEX,
    LOCATORS,
    N_PARAMETERS,
    PARAMETER_INDEX,
    HandPose,
    HandShape,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: First of each digit's four parameters, DIGITS order.
_DIGIT_FIRST = tuple(
    PARAMETER_INDEX["thumb_cmc_flex" if d == "thumb" else f"{d}_mcp_flex"] for d in DIGITS
)
_WRIST = (PARAMETER_INDEX["wrist_flex"], PARAMETER_INDEX["wrist_dev"])
_PRISMATIC = np.zeros(N_PARAMETERS, dtype=bool)
_PRISMATIC[[PARAMETER_INDEX[n] for n in ("root_tx", "root_ty", "root_tz")]] = True


@dataclass(frozen=True)
class MarkerSpec:
    """Where one mocap marker sits on the model.

    ``body``: "locator" (at the model locator ``locator``, plus ``offset_per_l``
    in that segment's frame), "segment" (on segment ``segment`` of ``digit``
    at ``fraction`` of its bone along x, plus ``offset_per_l`` in the segment
    frame) or "palm" (on the palm body at the palm-frame point ``anchor`` plus
    ``offset_per_l`` in the palm frame). Offsets are per hand length L.
    ``anchor``: "wrist" (origin) or "base:<digit>" (that digit's first joint,
    ``HandShape.base_mm``). ``digit``: the digit the marker belongs to, None
    for the dorsum.
    """

    label: str
    digit: str | None
    body: Literal["locator", "segment", "palm"]
    on_fiber: bool
    locator: str = ""
    segment: int = 0
    fraction: float = 0.0
    anchor: str = "wrist"
    offset_per_l: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _build_marker_set() -> dict[str, MarkerSpec]:
    rows: list[MarkerSpec] = []
    for d in DIGITS:
        for role in ("distal", "intermediate", "proximal"):
            name = f"{d}_{role}"
            if name in LOCATOR_INDEX:
                rows.append(MarkerSpec(name, d, "locator", True, locator=name))
        if d == "thumb":
            rows.append(MarkerSpec("thumb_metacarpal", d, "segment", False, segment=0,
                                   fraction=0.6, offset_per_l=(0.0, 0.0, 0.045)))
            rows.append(MarkerSpec("thumb_cmc", d, "palm", False, anchor="base:thumb",
                                   offset_per_l=(0.0, 0.03, 0.03)))
    rows.append(MarkerSpec("dorsum_index_mcp", None, "palm", False, anchor="base:index",
                           offset_per_l=(0.0, 0.0, 0.05)))
    rows.append(MarkerSpec("dorsum_pinky_mcp", None, "palm", False, anchor="base:pinky",
                           offset_per_l=(0.0, 0.0, 0.05)))
    rows.append(MarkerSpec("dorsum_wrist", None, "palm", False, anchor="wrist",
                           offset_per_l=(0.05, -0.05, 0.05)))
    return {r.label: r for r in rows}


#: The 19 hand markers: thumb (4), index, middle, ring, pinky (3 each), dorsum (3).
MARKER_SET: dict[str, MarkerSpec] = _build_marker_set()
MARKER_LABELS: tuple[str, ...] = tuple(MARKER_SET)

MarkerSet = Mapping[str, MarkerSpec]


@dataclass(frozen=True)
class ResolvedMarkers:
    """A marker set evaluated on one `HandShape`: body and body-frame point per marker.

    ``digit_index`` (m,): -1 for palm-body markers, else the digit whose
    segment ``segment_index`` carries it; ``local_mm`` (m, 3) in that body's
    frame (palm frame for palm markers).
    """

    labels: tuple[str, ...]
    digit_index: NDArray[np.int64]
    segment_index: NDArray[np.int64]
    local_mm: FloatArray
    masks: FloatArray  # (m, 28): 1 where the parameter moves the marker's body


def resolve_markers(shape: HandShape, marker_set: MarkerSet = MARKER_SET) -> ResolvedMarkers:
    """Body-frame coordinates of every marker for this hand. Cost: O(m)."""
    n = len(marker_set)
    digit = np.full(n, -1, dtype=np.int64)
    seg = np.zeros(n, dtype=np.int64)
    local = np.zeros((n, 3))
    masks = np.zeros((n, N_PARAMETERS))
    length = shape.hand_length_mm
    for i, spec in enumerate(marker_set.values()):
        offset = np.asarray(spec.offset_per_l, dtype=np.float64) * length
        if spec.body == "locator":
            j = LOCATOR_INDEX[spec.locator]
            lc = LOCATORS[j]
            digit[i], seg[i] = lc.digit, lc.segment
            local[i] = (shape.locator_fraction[j] * shape.bone_mm[lc.digit, lc.segment], 0.0,
                        shape.locator_height_mm[j])
            local[i] += offset
        elif spec.body == "segment":
            if spec.digit is None or not 0 <= spec.segment <= 2:
                raise ValueError(f"marker {spec.label}: needs a digit and a segment 0..2")
            digit[i], seg[i] = DIGITS.index(spec.digit), spec.segment
            local[i] = (spec.fraction * shape.bone_mm[digit[i], seg[i]], 0.0, 0.0)
            local[i] += offset
        elif spec.body == "palm":
            if spec.anchor == "wrist":
                anchor = np.zeros(3)
            elif spec.anchor.startswith("base:"):
                anchor = shape.base_mm[DIGITS.index(spec.anchor[5:])]
            else:
                raise ValueError(f"marker {spec.label}: unknown anchor {spec.anchor!r}")
            local[i] = anchor + offset
        else:
            raise ValueError(f"marker {spec.label}: unknown body {spec.body!r}")
        masks[i, 0:6] = 1.0
        masks[i, list(_WRIST)] = 1.0
        if digit[i] >= 0:
            first = _DIGIT_FIRST[digit[i]]
            masks[i, first : first + 2 + seg[i]] = 1.0
    return ResolvedMarkers(tuple(marker_set), digit, seg, local, masks)


def marker_positions(pose: HandPose, resolved: ResolvedMarkers) -> FloatArray:
    """World (hub-frame) marker positions (m, 3) for a `forward` result. Cost: O(m)."""
    on_seg = resolved.digit_index >= 0
    d = np.maximum(resolved.digit_index, 0)
    rot = np.where(on_seg[:, None, None], pose.segment_rotation[d, resolved.segment_index],
                   pose.palm_rotation[None])
    org = np.where(on_seg[:, None], pose.segment_origin[d, resolved.segment_index],
                   pose.palm_origin[None])
    return np.asarray(org + np.einsum("mij,mj->mi", rot, resolved.local_mm))


def marker_jacobians(pose: HandPose, resolved: ResolvedMarkers,
                     positions: FloatArray | None = None) -> FloatArray:
    """(m, 3, 28) Jacobian of the marker positions (revolute formula). Cost: O(28 m)."""
    p = marker_positions(pose, resolved) if positions is None else positions
    lever = p[:, None, :] - pose.joint_origins[None, :, :]
    cols = np.cross(pose.joint_axes[None, :, :], lever)
    cols[:, _PRISMATIC] = pose.joint_axes[_PRISMATIC]
    cols *= resolved.masks[:, :, None]
    return np.asarray(cols.transpose(0, 2, 1))


def markers_array(
    markers: Mapping[str, ArrayLike], labels: tuple[str, ...] = MARKER_LABELS
) -> FloatArray:
    """(m, 3) array in ``labels`` order from a label -> (3,) mapping; missing labels are NaN."""
    out = np.full((len(labels), 3), np.nan)
    for i, name in enumerate(labels):
        if name in markers:
            out[i] = np.asarray(markers[name], dtype=np.float64).reshape(3)
    return out


def digit_markers(
    markers: Mapping[str, ArrayLike], marker_set: MarkerSet = MARKER_SET
) -> tuple[tuple[FloatArray, ...], BoolArray]:
    """Per digit (DIGITS order): its on-fiber markers (k, 3), and whether all its markers are seen.

    The second output is the paper's per-digit validity (every marker of the
    digit detected, including off-fiber ones such as ``thumb_cmc``); pass it
    to `keypoint_errors`. The first feeds `fiber_to_marker_mm`.
    """
    per_digit: list[FloatArray] = []
    valid = np.zeros(len(DIGITS), dtype=bool)
    for d, name in enumerate(DIGITS):
        specs = [s for s in marker_set.values() if s.digit == name]
        pts = markers_array(markers, tuple(s.label for s in specs))
        valid[d] = bool(specs) and bool(np.all(np.isfinite(pts)))
        per_digit.append(pts[[s.on_fiber for s in specs]])
    return tuple(per_digit), valid
