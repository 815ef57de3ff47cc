"""Factory tunnel alignment (paper, "Routing Hub Tunnel Alignment").

Manufacturing leaves each real tunnel slightly off its CAD centerline, so
every fiber registered against the CAD template carries a consistent rigid
bias. From a session with mocap markers on the fiber loops (range-of-motion
phase, markers already in the hub frame via the hub markers), estimate the
rigid transform A that best aligns the registered fiber curves with the
markers over all frames and poses:

    min_A  sum_frames sum_markers | m - nearest_point(A . fiber) |^2

solved by Gauss-Newton on the distances of the markers to the fiber
polylines (the closest-point association is refreshed each iteration). Applying A to
the tunnel templates (``build_tunnel_tables(glove, alignment=A)``) and
re-registering moves every fiber by exactly A, because registration and the
B-spline upsampling commute with rigid motions.

``scope="digit"`` estimates one transform per tunnel (biases are per tunnel
in a printed hub); ``scope="glove"`` the single transform of the paper.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from fiberhand.ik import nearest_on_polyline

FloatArray = NDArray[np.float64]
Transform = tuple[FloatArray, FloatArray]


@dataclass(frozen=True)
class AlignmentFrame:
    """One frame: registered fibers (hub frame) and loop markers (hub frame, NaN = occluded)."""

    fibers: Mapping[str, FloatArray | None]
    markers: Mapping[str, FloatArray]  # digit -> (k, 3)


@dataclass(frozen=True)
class TunnelAlignment:
    transforms: Mapping[str, Transform]  # digit -> (R, t): p_corrected = R p + t
    rms_before_mm: float
    rms_after_mm: float
    n_pairs: int
    iterations: int


Pair = tuple[FloatArray, FloatArray]  # (fiber polyline, one visible marker)


def _pairs(frames: Sequence[AlignmentFrame], digits: Sequence[str]) -> list[Pair]:
    out = []
    for fr in frames:
        for d in digits:
            fiber, marks = fr.fibers.get(d), fr.markers.get(d)
            if fiber is None or marks is None:
                continue
            visible = np.all(np.isfinite(marks), axis=1)
            for m in marks[visible]:
                out.append((np.asarray(fiber), m))
    return out


def _rms(pairs: list[Pair], r: FloatArray, t: FloatArray) -> float:
    d2 = [np.sum((m - nearest_on_polyline(f @ r.T + t, m)[0]) ** 2) for f, m in pairs]
    return float(np.sqrt(np.mean(d2)))


def _hat(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _fit(pairs: list[Pair], iterations: int) -> tuple[Transform, int]:
    """Gauss-Newton on marker-to-curve distances, A updated on the left (A <- exp(w) A + dt).

    Each residual is the marker's offset from its nearest point on the
    aligned fiber, with the component along the fiber projected out (a
    marker may sit anywhere along its loop), so sliding along the curve costs
    nothing and the solve converges quadratically instead of ICP's crawl.
    """
    r, t = np.eye(3), np.zeros(3)
    done = 0
    while done < iterations:
        done += 1
        h, g = np.zeros((6, 6)), np.zeros(6)
        for f, m in pairs:
            q, tangent = nearest_on_polyline(f @ r.T + t, m)
            j = np.hstack([-_hat(q), np.eye(3)])
            res = q - m
            if tangent is not None:
                proj = np.eye(3) - np.outer(tangent, tangent)
                j, res = proj @ j, proj @ res
            h += j.T @ j
            g += j.T @ res
        step = -np.linalg.solve(h + 1e-9 * np.eye(6), g)
        dr = Rotation.from_rotvec(step[:3]).as_matrix()
        r, t = dr @ r, dr @ t + step[3:]
        if np.max(np.abs(step)) < 1e-10:
            break
    return (r, t), done


def estimate_tunnel_alignment(
    frames: Sequence[AlignmentFrame],
    digits: Sequence[str],
    scope: Literal["digit", "glove"] = "digit",
    iterations: int = 30,
) -> TunnelAlignment:
    """Estimate the tunnel alignment from marker frames.

    Raises ValueError when a group has fewer than 6 visible loop markers.
    """
    groups = [[d] for d in digits] if scope == "digit" else [list(digits)]
    transforms: dict[str, Transform] = {}
    all_pairs, before, after, used = [], 0.0, 0.0, 0
    total_iterations = 0
    for group in groups:
        pairs = _pairs(frames, group)
        if len(pairs) < 6:
            raise ValueError(f"tunnel alignment of {'/'.join(group)} needs at least 6 visible "
                             f"loop markers, found {len(pairs)}")
        (r, t), n = _fit(pairs, iterations)
        total_iterations = max(total_iterations, n)
        for d in group:
            transforms[d] = (r, t)
        before += _rms(pairs, np.eye(3), np.zeros(3)) ** 2 * len(pairs)
        after += _rms(pairs, r, t) ** 2 * len(pairs)
        used += len(pairs)
        all_pairs += pairs
    return TunnelAlignment(transforms, float(np.sqrt(before / used)), float(np.sqrt(after / used)),
                           used, total_iterations)
