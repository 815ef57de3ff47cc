"""Per-frame error metrics of the paper's evaluation (Experiments, Tables I and II).

- fiber-to-marker error: distance of each finger-loop marker to the closest
  point of its digit's registered fiber, averaged over the digit's markers,
  then over digits;
- MKPE: mean Euclidean landmark error over the 21 model landmarks;
- F.MKPE: the same over the five fingertips, and per fingertip.

A digit counts in a frame only when all of its mocap markers are visible
(paper: "we evaluate only frames in which all mocap markers on a finger are
detected"). Everything is array in, numbers out: a simulator and a factory
station feed the same functions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fiberhand.handmodel import DIGITS, LANDMARK_INDEX, LANDMARKS, N_LANDMARKS

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Landmark row of each digit's fingertip, DIGITS order.
TIP_INDEX: tuple[int, ...] = tuple(LANDMARK_INDEX[f"{d}_tip"] for d in DIGITS)
#: Digit of each landmark (-1: wrist and palm centre, always evaluated).
LANDMARK_DIGIT: NDArray[np.int64] = np.array([lm.digit for lm in LANDMARKS], dtype=np.int64)

PerDigit = Mapping[str, ArrayLike | None] | Sequence[ArrayLike | None]


def _per_digit(values: PerDigit, name: str) -> list[ArrayLike | None]:
    if isinstance(values, Mapping):
        extra = set(values) - set(DIGITS)
        if extra:
            raise ValueError(f"{name}: unknown digit(s) {sorted(extra)}")
        return [values.get(d) for d in DIGITS]
    out = list(values)
    if len(out) != len(DIGITS):
        raise ValueError(f"{name} must have {len(DIGITS)} entries (DIGITS order), got {len(out)}")
    return out


def closest_point_distance_mm(polyline: ArrayLike, points: ArrayLike) -> FloatArray:
    """Distance (k,) from each point (k, 3) to the closest point of a polyline (n, 3).

    Exact over every segment (each point is projected on all n - 1 segments,
    the parameter clipped to [0, 1], the minimum taken), not the nearest
    sample and not only the segments beside it: a hairpin fiber can bring a
    far-away segment closest. A one-point polyline gives the distance to it.

    Cost: O(k n) flops and an O(k n) temporary (k <= 4 markers, n = 251
    samples: ~1000 projections).
    """
    c = np.asarray(polyline, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 1:
        raise ValueError(f"polyline must have shape (n >= 1, 3), got {c.shape}")
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (k, 3), got {p.shape}")
    if c.shape[0] == 1:
        return np.asarray(np.linalg.norm(p - c[0], axis=1))
    a = c[:-1]
    ab = c[1:] - a  # (n-1, 3)
    len2 = np.einsum("ij,ij->i", ab, ab)
    ap = p[:, None, :] - a[None, :, :]  # (k, n-1, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(len2 > 0.0, np.einsum("kij,ij->ki", ap, ab) / len2, 0.0)
    s = np.clip(s, 0.0, 1.0)
    d = ap - s[:, :, None] * ab[None, :, :]
    return np.asarray(np.sqrt(np.min(np.einsum("kij,kij->ki", d, d), axis=1)))


@dataclass(frozen=True)
class FiberToMarker:
    """Fiber-to-marker error of one frame.

    ``mean_mm``: mean over the valid digits of each digit's mean marker
    distance (NaN if none is valid). ``per_digit_mm`` (5,): DIGITS order, NaN
    where invalid. ``valid`` (5,): fiber present and finite, at least one
    marker, all markers visible. ``marker_mm``: per digit the (k,) distances
    (NaN for occluded markers; empty when the digit has no fiber).
    """

    mean_mm: float
    per_digit_mm: FloatArray
    valid: BoolArray
    marker_mm: tuple[FloatArray, ...]


def fiber_to_marker_mm(fibers: PerDigit, markers: PerDigit) -> FiberToMarker:
    """Fiber-to-marker error (paper Experiments, "Fiber-to-marker Error").

    ``fibers``: per digit (DIGITS order, or a mapping digit -> value) the
    registered fiber polyline (n, 3) in the hub frame, or None when the
    digit's registration failed. ``markers``: per digit the (k, 3) hub-frame
    positions of the markers on that digit's fiber loops, a NaN row where a
    marker is occluded (None or k = 0: no markers). Only digits with a
    fiber and all markers visible count.

    Cost: O(sum_d k_d n_d); see `closest_point_distance_mm`.
    """
    fib = _per_digit(fibers, "fibers")
    mk = _per_digit(markers, "markers")
    per_digit = np.full(len(DIGITS), np.nan)
    valid = np.zeros(len(DIGITS), dtype=bool)
    per_marker: list[FloatArray] = []
    for d in range(len(DIGITS)):
        raw = mk[d]
        m = np.zeros((0, 3)) if raw is None else np.asarray(raw, dtype=np.float64).reshape(-1, 3)
        f = fib[d]
        dist = np.full(m.shape[0], np.nan)
        if f is not None:
            curve = np.asarray(f, dtype=np.float64)
            seen = np.all(np.isfinite(m), axis=1)
            if curve.size and np.all(np.isfinite(curve)) and np.any(seen):
                dist[seen] = closest_point_distance_mm(curve, m[seen])
            if m.shape[0] > 0 and bool(np.all(seen)) and curve.size and np.all(np.isfinite(curve)):
                valid[d] = True
                per_digit[d] = float(dist.mean())
        per_marker.append(dist)
    mean = float(per_digit[valid].mean()) if valid.any() else float("nan")
    return FiberToMarker(mean, per_digit, valid, tuple(per_marker))


@dataclass(frozen=True)
class KeypointErrors:
    """Landmark errors of one frame.

    ``mkpe_mm``: mean over the evaluated landmarks (wrist and palm centre
    always, a digit's landmarks when the digit is valid). ``fmkpe_mm``: mean
    over the valid digits' fingertips (NaN if none). ``per_finger_tip_mm``
    (5,): fingertip error per digit, NaN where invalid. ``landmark_mm`` (21,):
    every landmark's error; ``used`` (21,): which entered MKPE.
    """

    mkpe_mm: float
    fmkpe_mm: float
    per_finger_tip_mm: FloatArray
    landmark_mm: FloatArray
    used: BoolArray
    digit_valid: BoolArray


def keypoint_errors(
    landmarks_est: ArrayLike, landmarks_ref: ArrayLike, digit_valid: ArrayLike | None = None
) -> KeypointErrors:
    """MKPE / F.MKPE between two (21, 3) landmark sets (paper "Hand Keypoint Error").

    ``landmarks_est``: the glove's IK result; ``landmarks_ref``: the
    mocap-derived pose (`fit_hand_to_markers`), both LANDMARKS order, same
    frame. ``digit_valid`` (5,) bool: digits whose mocap markers were all
    visible (None: all). Non-finite landmarks also drop out. Cost: O(21).
    """
    est = np.asarray(landmarks_est, dtype=np.float64)
    ref = np.asarray(landmarks_ref, dtype=np.float64)
    if est.shape != (N_LANDMARKS, 3) or ref.shape != (N_LANDMARKS, 3):
        raise ValueError(f"landmarks must be ({N_LANDMARKS}, 3), got {est.shape}, {ref.shape}")
    dv = np.ones(len(DIGITS), dtype=bool)
    if digit_valid is not None:
        dv = np.asarray(digit_valid, dtype=bool)
    if dv.shape != (len(DIGITS),):
        raise ValueError(f"digit_valid must have shape ({len(DIGITS)},), got {dv.shape}")
    err = np.linalg.norm(est - ref, axis=1)
    finite = np.isfinite(err)
    used = finite & np.where(LANDMARK_DIGIT < 0, True, dv[np.maximum(LANDMARK_DIGIT, 0)])
    tips = np.array(TIP_INDEX)
    per_tip = np.where(used[tips], err[tips], np.nan)
    tip_ok = np.isfinite(per_tip)
    return KeypointErrors(
        mkpe_mm=float(err[used].mean()) if used.any() else float("nan"),
        fmkpe_mm=float(per_tip[tip_ok].mean()) if tip_ok.any() else float("nan"),
        per_finger_tip_mm=per_tip,
        landmark_mm=err,
        used=used,
        digit_valid=dv.copy(),
    )
