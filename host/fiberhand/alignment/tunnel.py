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
    rms_before_mm: float  # over the markers kept by the robust fit
    rms_after_mm: float
    n_pairs: int  # markers kept
    iterations: int
    n_rejected: int = 0  # markers the robust fit gave zero weight (registration outliers)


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




def _hat(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


#: Tukey biweight cut-off in robust standard deviations (95 % efficiency).
TUKEY_C = 4.685
#: Floor of the robust scale (mm): below it the markers' own noise dominates.
MIN_SCALE_MM = 0.5


def _distances(pairs: list[Pair], r: FloatArray, t: FloatArray) -> FloatArray:
    return np.array([np.linalg.norm(m - nearest_on_polyline(f @ r.T + t, m)[0])
                     for f, m in pairs])


def _rms(pairs: list[Pair], r: FloatArray, t: FloatArray) -> float:
    return float(np.sqrt(np.mean(_distances(pairs, r, t) ** 2)))


def _system(pairs: list[Pair], r: FloatArray, t: FloatArray, weights: FloatArray | None
            ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Normal equations (h, g), the projected residual norms and the Tukey weights at (r, t).

    ``weights`` None: computed here from the robust scale of these residuals.
    """
    jac, res = [], []
    for f, m in pairs:
        q, tangent = nearest_on_polyline(f @ r.T + t, m)
        j = np.hstack([-_hat(q), np.eye(3)])
        e = q - m
        if tangent is not None:
            proj = np.eye(3) - np.outer(tangent, tangent)
            j, e = proj @ j, proj @ e
        jac.append(j)
        res.append(e)
    jj, ee = np.array(jac), np.array(res)  # (P, 3, 6), (P, 3)
    norms = np.linalg.norm(ee, axis=1)
    if weights is None:
        scale = max(1.4826 * float(np.median(norms)), MIN_SCALE_MM)
        u = norms / (TUKEY_C * scale)
        weights = np.where(u < 1.0, (1.0 - u * u) ** 2, 0.0)
    h = np.einsum("p,pki,pkj->ij", weights, jj, jj)
    g = np.einsum("p,pki,pk->i", weights, jj, ee)
    return h, g, norms, weights


def _fit(pairs: list[Pair], iterations: int) -> tuple[Transform, int, FloatArray]:
    """Robust Levenberg-Marquardt on marker-to-curve distances, A <- exp(w) A + dt (left update).

    Each residual is the marker's offset from its nearest point on the
    aligned fiber, with the component along the fiber projected out (a
    marker may sit anywhere along its loop), so sliding along the curve costs
    nothing and the solve converges quadratically instead of ICP's crawl.
    Residuals are Tukey-weighted with the robust scale (1.4826 x median
    distance, at least ``MIN_SCALE_MM``) re-estimated every iteration, so
    frames where registration slid to a wrong minimum (tens of mm off) lose
    their weight as the others align and do not pull the tunnels. A step is
    taken only if it lowers the weighted cost (damping raised otherwise), so
    a nearly straight fiber (rotation about its own axis barely observed)
    cannot send the solve away. Returns the transform, the iterations and
    the final weights.
    """
    r, t = np.eye(3), np.zeros(3)
    mu = 1e-4
    done = 0
    h, g, norms, weights = _system(pairs, r, t, None)
    while done < iterations:
        done += 1
        cost = float(np.sum(weights * norms**2))
        accepted = False
        while mu < 1e8:
            step = -np.linalg.solve(h + mu * np.diag(np.diag(h)) + 1e-9 * np.eye(6), g)
            dr = Rotation.from_rotvec(step[:3]).as_matrix()
            r_try, t_try = dr @ r, dr @ t + step[3:]
            _, _, n_try, _ = _system(pairs, r_try, t_try, weights)
            if float(np.sum(weights * n_try**2)) < cost:
                accepted = True
                break
            mu *= 4.0
        if not accepted:
            break
        r, t, mu = r_try, t_try, max(mu / 3.0, 1e-9)
        h, g, norms, weights = _system(pairs, r, t, None)
        if np.max(np.abs(step)) < 1e-10:
            break
    return (r, t), done, weights


def estimate_tunnel_alignment(
    frames: Sequence[AlignmentFrame],
    digits: Sequence[str],
    scope: Literal["digit", "glove"] = "digit",
    iterations: int = 30,
) -> TunnelAlignment:
    """Estimate the tunnel alignment from marker frames.

    Robust: markers far from their fiber in the uncorrected state (beyond
    ``TUKEY_C`` robust standard deviations; e.g. a frame where registration
    slid to a wrong minimum) get zero weight and are counted in ``n_rejected``.
    Raises ValueError when a group has fewer than 6 visible (or kept) loop markers.
    """
    groups = [[d] for d in digits] if scope == "digit" else [list(digits)]
    transforms: dict[str, Transform] = {}
    before, after, used, rejected = 0.0, 0.0, 0, 0
    total_iterations = 0
    for group in groups:
        pairs = _pairs(frames, group)
        if len(pairs) < 6:
            raise ValueError(f"tunnel alignment of {'/'.join(group)} needs at least 6 visible "
                             f"loop markers, found {len(pairs)}")
        (r, t), n, weights = _fit(pairs, iterations)
        total_iterations = max(total_iterations, n)
        for d in group:
            transforms[d] = (r, t)
        kept = [p for p, w in zip(pairs, weights, strict=True) if w > 0.0]
        if len(kept) < 6:
            raise ValueError(f"tunnel alignment of {'/'.join(group)}: only {len(kept)} markers "
                             "are consistent with one rigid correction")
        before += _rms(kept, np.eye(3), np.zeros(3)) ** 2 * len(kept)
        after += _rms(kept, r, t) ** 2 * len(kept)
        used += len(kept)
        rejected += len(pairs) - len(kept)
    return TunnelAlignment(transforms, float(np.sqrt(before / used)), float(np.sqrt(after / used)),
                           used, total_iterations, rejected)
