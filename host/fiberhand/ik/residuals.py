"""The IK cost terms of the paper (Methods, "Inverse Kinematic Solution") and their Jacobians.

Every term is a weighted sum of squared residuals, ``w * |r|^2``; the total
cost is the sum over terms. Units (what each weight multiplies):

=====================  =========================================  =======  ==========
term                   residual r                                  unit     default w
=====================  =========================================  =======  ==========
distal_position        distal locator - fiber end x_N (per digit)  cm       1
distal_axis            distal phalanx axis - d, d = unit(x_N -      1        1
                       x_{N-5}) (per digit; Momentum's fixed axis)
spline                 locator - nearest point of the fiber         cm       0.5
                       polyline (intermediate of all digits,
                       proximal of the four fingers)
dorsum_orientation     R_dorsum - R_target (9 entries)              1        10
dorsum_position        0.01 * (p_dorsum - p_target)                 cm       1
dorsum_plane           0.01 * n . (p_dorsum - p_target), n = hub +z cm       1
previous               theta - theta_prev (angles; root             rad, cm  4
                       translation in cm)
limits                 distance outside [lower, upper]              rad      100
=====================  =========================================  =======  ==========

Positions enter in centimetres, the length unit of the Momentum library the
paper's weights were tuned in, so the paper's weights keep their balance
(a 1 mm fingertip error costs as much as a 0.57 deg dorsum tilt).

The point-to-spline residual uses the nearest point on the fiber polyline
(the nearest sample, then the closer of its two segments), re-associated at
every evaluation as the paper does; projecting on the segment rather than
snapping to the sample removes the up-to-0.5 mm bias of 1 mm sampling.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fiberhand.handmodel import (
    DIGITS,
    LOCATOR_INDEX,
    LOWER_LIMITS,
    UPPER_LIMITS,
    HandJacobians,
    HandPose,
)

FloatArray = NDArray[np.float64]

CM_PER_MM = 0.1
#: Number of samples back from the fiber's end for the distal direction (paper).
DISTAL_DIRECTION_SAMPLES = 5
#: Translation entries of theta (mm), scaled to cm in the previous-frame term.
_ROOT_TRANSLATION = slice(3, 6)


@dataclass(frozen=True)
class IkWeights:
    """Weights of the IK terms (the paper's defaults); see the module table for units."""

    distal_position: float = 1.0
    distal_axis: float = 1.0
    spline: float = 0.5
    dorsum_orientation: float = 10.0
    dorsum_position: float = 1.0
    dorsum_position_scale: float = 0.01
    dorsum_plane: float = 1.0
    previous: float = 4.0
    limits: float = 100.0


@dataclass(frozen=True)
class DorsumTarget:
    """Where the dorsum frame must be, in the hub frame (from the hub placement)."""

    rotation: FloatArray  # (3, 3)
    position_mm: FloatArray  # (3,)
    plane_normal: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))


@dataclass
class Residuals:
    """Stacked weighted residuals sqrt(w) r and their Jacobian, with per-term bookkeeping."""

    values: list[FloatArray] = field(default_factory=list)
    jacobians: list[FloatArray] = field(default_factory=list)
    terms: list[str] = field(default_factory=list)

    def add(self, term: str, weight: float, r: FloatArray, j: FloatArray) -> None:
        s = np.sqrt(weight)
        self.values.append(s * np.atleast_1d(r))
        self.jacobians.append(s * np.atleast_2d(j))
        self.terms.append(term)

    def stacked(self) -> tuple[FloatArray, FloatArray]:
        return np.concatenate(self.values), np.vstack(self.jacobians)

    def cost_by_term(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for t, v in zip(self.terms, self.values, strict=True):
            out[t] = out.get(t, 0.0) + float(v @ v)
        return out


def nearest_on_polyline(points: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray | None]:
    """Nearest point to y on the polyline, and the unit tangent if it lies inside a segment."""
    i = int(np.argmin(np.sum((points - y) ** 2, axis=1)))
    best, best_d2, tangent = points[i], float(np.sum((points[i] - y) ** 2)), None
    for a, b in ((i - 1, i), (i, i + 1)):
        if a < 0 or b >= len(points):
            continue
        seg = points[b] - points[a]
        length2 = float(seg @ seg)
        u = float((y - points[a]) @ seg) / length2
        if 0.0 < u < 1.0:
            q = points[a] + u * seg
            d2 = float(np.sum((q - y) ** 2))
            if d2 < best_d2:
                best, best_d2, tangent = q, d2, seg / np.sqrt(length2)
    return best, tangent


def distal_direction(fiber: FloatArray) -> FloatArray:
    d = fiber[-1] - fiber[-1 - DISTAL_DIRECTION_SAMPLES]
    return np.asarray(d / np.linalg.norm(d))


def fiber_terms(
    res: Residuals, digit: str, fiber: FloatArray, pose: HandPose, jac: HandJacobians, w: IkWeights
) -> None:
    """Distal position, distal axis and point-to-spline terms of one digit."""
    d = DIGITS.index(digit)
    k = LOCATOR_INDEX[f"{digit}_distal"]
    res.add(
        "distal_position",
        w.distal_position,
        CM_PER_MM * (pose.locators[k] - fiber[-1]),
        CM_PER_MM * jac.locators[k],
    )
    res.add(
        "distal_axis",
        w.distal_axis,
        pose.distal_axis[d] - distal_direction(fiber),
        jac.distal_axis[d],
    )
    roles = ("intermediate",) if digit == "thumb" else ("intermediate", "proximal")
    for role in roles:
        k = LOCATOR_INDEX[f"{digit}_{role}"]
        y = pose.locators[k]
        s, tangent = nearest_on_polyline(fiber, y)
        j = jac.locators[k]
        if tangent is not None:  # sliding along the segment does not change r
            j = j - np.outer(tangent, tangent @ j)
        res.add("spline", w.spline, CM_PER_MM * (y - s), CM_PER_MM * j)


def dorsum_terms(
    res: Residuals, target: DorsumTarget, pose: HandPose, jac: HandJacobians, w: IkWeights
) -> None:
    r_rot = pose.dorsum_rotation - target.rotation
    # dR = [w]x R dtheta, so d(R_ij) / dtheta = sum over columns of (w x R e_j)_i.
    jw = jac.palm_angular  # (3, 28)
    cols = pose.dorsum_rotation  # columns R e_j
    j_rot = np.stack(
        [np.cross(jw.T, cols[:, c]).T for c in range(3)], axis=1
    )  # (3 rows, 3 cols, 28)
    res.add("dorsum_orientation", w.dorsum_orientation, r_rot.reshape(9), j_rot.reshape(9, -1))
    scale = CM_PER_MM * w.dorsum_position_scale
    dp = pose.dorsum_position - target.position_mm
    res.add("dorsum_position", w.dorsum_position, scale * dp, scale * jac.dorsum_position)
    n = target.plane_normal
    res.add("dorsum_plane", w.dorsum_plane, scale * (n @ dp), scale * (n @ jac.dorsum_position))


def previous_terms(
    res: Residuals, theta: FloatArray, previous: FloatArray, free: NDArray[np.bool_], w: IkWeights
) -> None:
    scale = np.ones_like(theta)
    scale[_ROOT_TRANSLATION] = CM_PER_MM
    j = np.diag(scale)[free]
    res.add("previous", w.previous, (scale * (theta - previous))[free], j)


def limit_terms(res: Residuals, theta: FloatArray, free: NDArray[np.bool_], w: IkWeights) -> None:
    over = np.maximum(theta - UPPER_LIMITS, 0.0) + np.minimum(theta - LOWER_LIMITS, 0.0)
    active = free & (over != 0.0)
    if np.any(active):
        res.add("limits", w.limits, over[active], np.eye(theta.size)[active])
