"""Per-frame glove <- mocap frame alignment from the routing-hub markers.

The paper (Experiments, "Evaluation Methodology") aligns the glove and mocap
reference frames with a rigid transform estimated in every frame from the 7
markers at the hub's tunnel entrances/exits. The hub frame is the glove's
frame (the registered fibers live in it), so the transform maps mocap
coordinates into the hub frame: ``p_hub = R @ p_mocap + t``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fiberhand.registration import kabsch

FloatArray = NDArray[np.float64]

#: Minimum RMS spread (mm) of the visible hub-frame markers away from their
#: best-fit line. Below it the rotation about that line is not determined
#: (three nearly collinear markers). The hub markers are ~20-50 mm apart, so
#: any three real ones are far above this.
MIN_SPREAD_MM = 1.0
MIN_MARKERS = 3


class HubAlignment(NamedTuple):
    """``p_hub = rotation @ p_mocap + translation_mm``; unpacks as (R, t, rms_mm, n_used)."""

    rotation: FloatArray  # (3, 3), det +1
    translation_mm: FloatArray  # (3,)
    rms_mm: float  # RMS residual over the markers used
    n_used: int


def hub_alignment(
    hub_markers_hub_frame: ArrayLike, hub_markers_mocap: ArrayLike
) -> HubAlignment | None:
    """Rigid transform mocap -> hub from the hub markers visible in this frame.

    ``hub_markers_hub_frame`` (m, 3): the markers' design positions in the hub
    frame (``Glove.hub.markers_mm``, m = 7). ``hub_markers_mocap`` (m, 3): the
    same markers as measured, a row of NaN (any non-finite entry) where the
    marker is occluded. Returns None when fewer than ``MIN_MARKERS`` are
    visible or the visible ones are collinear (spread < ``MIN_SPREAD_MM``):
    the frame cannot be aligned and must be skipped.

    Cost: one m-point Kabsch (3x3 SVD) plus one 3x3 SVD for the
    collinearity check; allocates O(m).
    """
    hub = np.asarray(hub_markers_hub_frame, dtype=np.float64)
    mocap = np.asarray(hub_markers_mocap, dtype=np.float64)
    if hub.ndim != 2 or hub.shape[1] != 3 or mocap.shape != hub.shape:
        raise ValueError(f"hub markers must be two (m, 3) arrays, got {hub.shape}, {mocap.shape}")
    if not np.all(np.isfinite(hub)):
        raise ValueError("hub_markers_hub_frame (the design positions) must be finite")
    visible = np.all(np.isfinite(mocap), axis=1)
    n_used = int(visible.sum())
    if n_used < MIN_MARKERS:
        return None
    src, dst = mocap[visible], hub[visible]
    centred = dst - dst.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] / np.sqrt(n_used) < MIN_SPREAD_MM:
        return None
    rotation, translation, ssr = kabsch(src, dst)
    return HubAlignment(rotation, translation, float(np.sqrt(ssr / n_used)), n_used)


def apply_rigid(rotation: ArrayLike, translation_mm: ArrayLike, points: ArrayLike) -> FloatArray:
    """``R @ p + t`` for points (..., 3); NaN rows (occluded markers) stay NaN."""
    r = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation_mm, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return np.asarray(p @ r.T + t)
