"""Hub self-calibration: the hub placement refined from a short sequence.

The paper's "Routing Hub Self-Calibration":

1. Per-frame IK with the dorsum terms off, to initialise each frame's pose.
2. One Gauss-Newton sequence solve of the shared hub placement (6 DoF) with
   all per-frame poses, dorsum terms on (plus the usual fiber and limit terms).

The unknown is the palm frame's pose in the hub frame, (A, b) with
A = R^T and b = -R^T t for the placement p_palm = R p_hub + t; A is updated
on the left, A <- exp([da]x) A. The normal equations are block-arrow
shaped (26 unknowns per frame, 6 shared), so the frames are eliminated by
a Schur complement: cost per iteration is F small 26x26 solves and one 6x6.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from fiberhand.glove import HubPlacement
from fiberhand.handmodel import HandShape, forward, jacobians
from fiberhand.ik.residuals import (
    CM_PER_MM,
    DorsumTarget,
    IkWeights,
    Residuals,
    dorsum_terms,
    fiber_terms,
    limit_terms,
)
from fiberhand.ik.solver import free_parameters, solve_frame

FloatArray = NDArray[np.float64]
Frame = Mapping[str, FloatArray | None]


@dataclass(frozen=True)
class SelfCalibration:
    placement: HubPlacement
    thetas: FloatArray  # (F, 28) per-frame poses of the sequence solve
    cost_initial: float
    cost_final: float
    iterations: int


def _hat(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _frame_system(
    shape: HandShape,
    theta: FloatArray,
    fibers: Mapping[str, FloatArray],
    a: FloatArray,
    b: FloatArray,
    free: NDArray[np.bool_],
    w: IkWeights,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Residuals r, their Jacobian in the free frame parameters, and in the placement (da, db)."""
    pose = forward(shape, theta)
    jac = jacobians(shape, theta, pose)
    res = Residuals()
    for digit, fiber in fibers.items():
        fiber_terms(res, digit, fiber, pose, jac, w)
    n_fiber = sum(v.size for v in res.values)
    target = DorsumTarget(rotation=a, position_mm=a @ shape.dorsum_mm + b)
    dorsum_terms(res, target, pose, jac, w)
    limit_terms(res, theta, free, w)
    r, j = res.stacked()
    # d(target)/d(placement): R* = A -> dR*/da_k = [e_k]x A;
    # p* = A d + b -> dp*/da = -[A d]x, dp*/db = I.
    k = np.zeros((r.size, 6))
    sq_rot, sq_pos = np.sqrt(w.dorsum_orientation), np.sqrt(w.dorsum_position)
    sq_plane = np.sqrt(w.dorsum_plane)
    scale = CM_PER_MM * w.dorsum_position_scale
    rows = n_fiber
    for axis in range(3):
        k[rows : rows + 9, axis] = -sq_rot * (_hat(np.eye(3)[axis]) @ a).reshape(9)
    rows += 9
    dp = np.hstack([-_hat(a @ shape.dorsum_mm), np.eye(3)])
    k[rows : rows + 3] = -sq_pos * scale * dp
    rows += 3
    k[rows] = -sq_plane * scale * (target.plane_normal @ dp)
    return r, j[:, free], k


def self_calibrate(
    shape: HandShape,
    frames: Sequence[Frame],
    initial: HubPlacement,
    *,
    weights: IkWeights | None = None,
    init_iterations: int = 15,
    iterations: int = 10,
) -> SelfCalibration:
    """Refine the hub placement from a sequence of registered-fiber frames (about 2 s at 60 Hz)."""
    w = weights or IkWeights()
    if len(frames) < 2:
        raise ValueError("self-calibration needs a sequence of at least 2 frames")
    # 1. Per-frame IK without the dorsum terms.
    thetas, clean, frees = [], [], []
    previous = None
    for frame in frames:
        fibers = {d: np.asarray(f) for d, f in frame.items() if f is not None}
        if len(fibers) < 3:
            raise ValueError("each self-calibration frame needs at least 3 registered fibers")
        result = solve_frame(shape, frame, initial=previous, iterations=init_iterations, weights=w)
        previous = result.theta
        thetas.append(result.theta.copy())
        clean.append(fibers)
        frees.append(free_parameters({d: True for d in fibers}))
    a = initial.rotation.T.copy()
    b = -initial.rotation.T @ initial.translation_mm

    def total_cost(th: list[FloatArray], a_: FloatArray, b_: FloatArray) -> float:
        return float(
            sum(
                np.sum(_frame_system(shape, t, f, a_, b_, fr, w)[0] ** 2)
                for t, f, fr in zip(th, clean, frees, strict=True)
            )
        )

    cost0 = cost = total_cost(thetas, a, b)
    mu = 1e-4
    done = 0
    while done < iterations:
        done += 1
        systems = [
            _frame_system(shape, t, f, a, b, fr, w)
            for t, f, fr in zip(thetas, clean, frees, strict=True)
        ]
        s_mat = np.zeros((6, 6))
        s_rhs = np.zeros(6)
        factors = []
        for r, j, k in systems:
            h = j.T @ j
            h += mu * np.diag(np.diag(h)) + 1e-12 * np.eye(h.shape[0])
            hfp = j.T @ k
            gf, gp = j.T @ r, k.T @ r
            x = np.linalg.solve(h, np.column_stack([hfp, gf]))
            s_mat += k.T @ k - hfp.T @ x[:, :6]
            s_rhs += -gp + hfp.T @ x[:, 6]
            factors.append((h, hfp, gf))
        s_mat += mu * np.diag(np.diag(s_mat)) + 1e-12 * np.eye(6)
        dp = np.linalg.solve(s_mat, s_rhs)
        new_thetas = []
        for t, fr, (h, hfp, gf) in zip(thetas, frees, factors, strict=True):
            nt = t.copy()
            nt[fr] += np.linalg.solve(h, -gf - hfp @ dp)
            new_thetas.append(nt)
        new_a = Rotation.from_rotvec(dp[:3]).as_matrix() @ a
        new_b = b + dp[3:]
        new_cost = total_cost(new_thetas, new_a, new_b)
        if new_cost <= cost:
            thetas, a, b, cost = new_thetas, new_a, new_b, new_cost
            mu = max(mu * 0.1, 1e-10)
        else:
            mu *= 10.0
    rotation = a.T
    placement = HubPlacement(
        rotation, -rotation @ b, initial.reference_hand_length_mm, initial.reference_hand_breadth_mm
    )
    return SelfCalibration(placement, np.array(thetas), cost0, cost, done)
