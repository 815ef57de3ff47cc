"""Retarget a Leap recording onto a simulated subject's hand model.

Leap's hand (its own bone lengths, palm shape) is not the subject's, so the
subject copies the recording's *angles*, not its positions:

1. Hand frame per input frame from ``direction`` (x) and ``-palm_normal``
   (z, dorsal), y = z x x (`hand_frames`); keypoints are expressed in it, and
   a left hand is mirrored there (y -> -y, handmodel convention), so the
   mirrored right hand keeps the left hand's palm pose.
2. Resampling to `RATE_HZ` (linear for the hand-frame keypoints and palm
   position, slerp for the frame), flagging samples taken across dropped
   frames or long gaps (`MotionFlag.GAP`).
3. Per output frame a Levenberg-Marquardt fit of the 26 root + digit
   parameters (wrist held at 0, as in `fiberhand.evaluation.fit`; joint
   angles projected onto their limits after each step) to *scaled direction
   targets* (`frame_residuals`): every bone of the subject, scaled to its own
   length, along the recorded bone's direction, and the five digit bases
   (thumb CMC, finger MCPs) at the recorded ones scaled about their centroid
   by the palm-size ratio `palm_scale`. A subject of any size then follows the
   same joint angles. Warm-started from the previous frame, so a few
   iterations suffice (`RetargetConfig.iterations`); the first frame and
   frames after a gap get ``first_iterations``.
4. The root pose in the world frame (`LEAP_TO_WORLD`: Leap y up -> z up).

Kernels (`hand_frames`, `leap_local_keypoints`, `direction_targets`,
`palm_scale`, `frame_residuals`, `fit_frame`) are apart from the per-frame
decisions in `retarget_recording`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from fiberhand.evaluation.fit import FREE_PARAMETERS
from fiberhand.handmodel import (
    FINGERS,
    LANDMARK_INDEX,
    LOWER_LIMITS,
    N_PARAMETERS,
    UPPER_LIMITS,
    HandPose,
    HandShape,
    clamp_to_limits,
    forward,
    jacobians,
    neutral_pose,
    root_rotation,
)
from fiberhand.simulator.motion import RATE_HZ, LeapRecording, Motion, MotionFlag

FloatArray = NDArray[np.float64]

#: p_world = LEAP_TO_WORLD @ p_leap: Leap's (x right, y up, z towards the
#: user) becomes (x right, y away from the user, z up), the usual z-up mocap frame.
LEAP_TO_WORLD: FloatArray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
LEAP_TO_WORLD.setflags(write=False)

# Landmarks at chain points 1..3 of each digit (point 0, the base, is the thumb
# CMC or a finger MCP; the thumb CMC is not a landmark and is on the palm body).
_THUMB_LM = [LANDMARK_INDEX[n] for n in ("thumb_mcp", "thumb_ip", "thumb_tip")]
_FINGER_LM = [[LANDMARK_INDEX[f"{f}_{j}"] for j in ("mcp", "pip", "dip", "tip")] for f in FINGERS]
_LO_FREE = LOWER_LIMITS[FREE_PARAMETERS]
_HI_FREE = UPPER_LIMITS[FREE_PARAMETERS]
_EX = np.array([1.0, 0.0, 0.0])
_EZ = np.array([0.0, 0.0, 1.0])
N_RESIDUALS = 63
#: A cost below this (mm^2, summed) is an exact fit: stop (numerical noise floor).
_COST_FLOOR_MM2 = 1e-16


@dataclass(frozen=True)
class ResidualWeights:
    """Weights of the residual groups (the bones have weight 1).

    ``mcp``: finger MCP positions (dimensionless, mm per mm). ``palm_axis_mm``:
    the palm x and z axes against the recorded direction and normal; a unit
    axis error costs like this many mm (30 mm: about half the MCP span, so the
    recorded palm orientation and the MCP positions weigh about equally).
    """

    mcp: float = 1.0
    palm_axis_mm: float = 30.0


@dataclass(frozen=True)
class RetargetConfig:
    """Knobs of `retarget_recording`.

    ``iterations``: bound per warm-started frame; ``first_iterations``: for
    the first frame and after a gap (cold start from the neutral pose).
    ``weights``: `ResidualWeights`. ``max_gap_s``: input gaps longer than this (or
    containing dropped frames) flag the samples inside as `MotionFlag.GAP`
    and restart the fit cold. ``tol``: relative cost decrease that counts as
    converged.
    """

    rate_hz: float = RATE_HZ
    iterations: int = 6
    first_iterations: int = 60
    weights: ResidualWeights = ResidualWeights()
    max_gap_s: float = 0.1
    tol: float = 1e-4


@dataclass(frozen=True)
class FrameFit:
    """One frame's fit: pose (28,), RMS residual (mm), iterations used, converged?"""

    theta: FloatArray
    rms_mm: float
    iterations: int
    converged: bool


@dataclass(frozen=True)
class RetargetResult:
    """`Motion` plus what the fit measured.

    ``palm_scale``: subject / Leap palm-size ratio used for the base targets.
    ``bone_rms_mm`` / ``mcp_rms_mm`` (T,): RMS of the 15 bone and the 4 finger
    MCP residual vectors. ``iterations`` (T,). ``fit_seconds``: wall time of the
    per-frame fits (all frames); ``seconds_per_frame`` its mean.
    """

    motion: Motion
    palm_scale: float
    bone_rms_mm: FloatArray
    mcp_rms_mm: FloatArray
    iterations: NDArray[np.int64]
    fit_seconds: float

    @property
    def seconds_per_frame(self) -> float:
        return self.fit_seconds / max(self.motion.n_frames, 1)


# --------------------------------------------------------------------------- kernels


def hand_frames(palm_normal: FloatArray, direction: FloatArray) -> FloatArray:
    """Rotations (T, 3, 3) whose columns are the hand axes in Leap coordinates.

    x = direction, z = -palm_normal made perpendicular to x (Gram-Schmidt),
    y = z x x. For a right hand y is radial (our hand frame); for a left
    hand it is ulnar (mirror the local points, `leap_local_keypoints`).
    """
    x = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    z = -palm_normal
    z = z - np.einsum("ij,ij->i", z, x)[:, None] * x
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def leap_local_keypoints(rec: LeapRecording, frames: FloatArray) -> FloatArray:
    """Keypoints (T, 5, 4, 3) in each frame's hand frame (origin: palm), left hands mirrored."""
    rel = rec.joints - rec.palm[:, None, None, :]
    local = np.einsum("tji,tdkj->tdki", frames, rel)
    if rec.hand_type == "left":
        local[..., 1] *= -1.0
    return np.asarray(local)


def direction_targets(local: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit bone directions (T, 5, 3, 3) and base points (T, 5, 3) of hand-frame keypoints.

    Bone k of a digit runs from keypoint k to k + 1 (thumb: CMC -> MCP ->
    IP -> tip; fingers: MCP -> PIP -> DIP -> tip). Raises ValueError if a
    bone has zero length (the thumb's zero metacarpal is not among them: its
    "mcp" point is already the CMC).
    """
    bones = np.diff(local, axis=2)
    length = np.linalg.norm(bones, axis=-1, keepdims=True)
    if np.any(length < 1e-6):
        raise ValueError("a recorded bone has zero length: cannot take its direction")
    return bones / length, local[:, :, 0, :].copy()


def palm_scale(shape: HandShape, base_points: FloatArray) -> float:
    """Subject / recording palm size: RMS spread of the 4 finger MCPs about their centroid.

    ``base_points`` (T, 5, 3) recorded (row 0, the thumb CMC, is not used:
    Leap places it far from where our model does); the subject's are
    ``shape.base_mm[1:]``. The median over frames is used (Leap keeps its
    hand shape constant).
    """
    ours = shape.base_mm[1:] - shape.base_mm[1:].mean(axis=0)
    mcp = base_points[:, 1:]
    theirs = mcp - mcp.mean(axis=1, keepdims=True)
    spread = np.sqrt(np.mean(np.sum(theirs**2, axis=-1), axis=1))
    return float(np.sqrt(np.mean(np.sum(ours**2, axis=-1))) / np.median(spread))


def scaled_base_targets(base_points: FloatArray, scale: float) -> FloatArray:
    """Finger MCP targets (..., 4, 3): the recorded MCPs (rows 1-4 of ``base_points``
    (..., 5, 3)) scaled by ``scale`` about their per-frame centroid."""
    mcp = base_points[..., 1:, :]
    c = mcp.mean(axis=-2, keepdims=True)
    return np.asarray(c + scale * (mcp - c))


def chain_points(pose: HandPose) -> FloatArray:
    """(5, 4, 3): each digit's base joint, the two joints after it, and its tip."""
    return np.concatenate([pose.segment_origin, pose.tips[:, None, :]], axis=1)


def frame_residuals(
    shape: HandShape, pose: HandPose, bone_dir: FloatArray, mcp_target: FloatArray,
    weights: ResidualWeights | None = None,
) -> FloatArray:
    """Residual (`N_RESIDUALS` = 63,) in mm, in the hand frame of the recording.

    Rows 0-44: the 15 bone vectors minus the subject's bone length along the
    target direction ``bone_dir`` (5, 3, 3), i.e. L (u_model - u_target);
    rows 45-56: ``weights.mcp`` x the 4 finger MCP errors against
    ``mcp_target`` (4, 3); rows 57-62: ``weights.palm_axis_mm`` x (palm x
    axis - e_x, palm z axis - e_z): the palm follows the recorded palm
    direction and normal.
    """
    w = weights or ResidualWeights()
    p = chain_points(pose)
    bones = (p[:, 1:] - p[:, :-1]) - shape.bone_mm[:, :, None] * bone_dir
    mcp = w.mcp * (p[1:, 0] - mcp_target)
    rot = pose.palm_rotation
    axes = w.palm_axis_mm * np.concatenate([rot[:, 0] - _EX, rot[:, 2] - _EZ])
    return np.concatenate([bones.reshape(-1), mcp.reshape(-1), axes])


def frame_jacobian(
    shape: HandShape, theta: FloatArray, pose: HandPose, weights: ResidualWeights | None = None
) -> FloatArray:
    """Jacobian (63, 28) of `frame_residuals` (the targets are constants)."""
    w = weights or ResidualWeights()
    jac = jacobians(shape, theta, pose)
    jp = np.empty((5, 4, 3, N_PARAMETERS))
    jp[0, 1:] = jac.landmarks[_THUMB_LM]
    jp[1:] = jac.landmarks[_FINGER_LM]
    # Thumb CMC: a palm-body point, dp = w x (p - t) + dt.
    lever = pose.segment_origin[0, 0] - pose.palm_origin
    jp[0, 0] = np.cross(jac.palm_angular.T, lever).T
    jp[0, 0, :, 3:6] += np.eye(3)
    bones = jp[:, 1:] - jp[:, :-1]
    # d(R e) = w x (R e) for the palm axes.
    ang = jac.palm_angular.T  # (28, 3)
    jx = np.cross(ang, pose.palm_rotation[:, 0]).T
    jz = np.cross(ang, pose.palm_rotation[:, 2]).T
    return np.concatenate([
        bones.reshape(45, N_PARAMETERS),
        w.mcp * jp[1:, 0].reshape(12, N_PARAMETERS),
        w.palm_axis_mm * np.concatenate([jx, jz]),
    ])


def point_rms_mm(residual: FloatArray) -> tuple[float, float, float]:
    """RMS (mm) of a `frame_residuals` vector: all 19 point vectors, the 15 bones, the 4 MCPs.

    The palm-axis rows are not included (they are a regulariser, not a distance).
    """
    sq = residual[:57].reshape(19, 3) ** 2
    per = sq.sum(axis=1)
    return (float(np.sqrt(per.mean())), float(np.sqrt(per[:15].mean())),
            float(np.sqrt(per[15:].mean())))


def fit_frame(
    shape: HandShape, theta0: FloatArray, bone_dir: FloatArray, mcp_target: FloatArray,
    iterations: int, weights: ResidualWeights | None = None, tol: float = 1e-4,
) -> FrameFit:
    """Levenberg-Marquardt fit of the root and digit angles to one frame's targets.

    Same scheme as `fiberhand.evaluation.fit` (Marquardt diagonal damping,
    lambda /3 on success and x4 on failure, wrist held at ``theta0``'s
    values), with an active set for the limits: a joint at a limit whose
    gradient points outwards is held for that step, the others move and are
    projected onto the limits. Converged when the relative cost decrease
    falls below ``tol``, the cost is at the numerical floor, or no damped
    step decreases the cost; otherwise the
    iteration bound was hit (``converged`` False).
    Cost: per iteration one `forward` + `jacobians` + a <= 26 x 26 solve
    (~0.5 ms); a rejected step adds a `forward`.
    """
    theta = clamp_to_limits(theta0)
    pose = forward(shape, theta)
    res = frame_residuals(shape, pose, bone_dir, mcp_target, weights)
    cost = float(res @ res)
    lam = 1e-3
    converged = False
    done = 0
    for it in range(1, iterations + 1):
        done = it
        j_all = frame_jacobian(shape, theta, pose, weights)[:, FREE_PARAMETERS]
        g_all = j_all.T @ res
        th_free = theta[FREE_PARAMETERS]
        blocked = ((th_free <= _LO_FREE + 1e-12) & (g_all > 0.0)) | (
            (th_free >= _HI_FREE - 1e-12) & (g_all < 0.0))
        move = FREE_PARAMETERS[~blocked]
        j = j_all[:, ~blocked]
        a = j.T @ j
        g = g_all[~blocked]
        diag = np.maximum(np.diag(a), 1e-9 * max(float(np.max(np.diag(a))), 1.0))
        accepted = False
        while lam < 1e10:
            step = np.linalg.solve(a + lam * np.diag(diag), -g)
            trial = theta.copy()
            trial[move] += step
            trial = clamp_to_limits(trial)
            t_pose = forward(shape, trial)
            t_res = frame_residuals(shape, t_pose, bone_dir, mcp_target, weights)
            t_cost = float(t_res @ t_res)
            if t_cost < cost:
                accepted = True
                break
            lam *= 4.0
        if not accepted:
            converged = True  # no damped step descends: a (local) minimum
            break
        decrease = cost - t_cost
        theta, pose, res, cost = trial, t_pose, t_res, t_cost
        lam = max(lam / 3.0, 1e-9)
        if decrease <= tol * (cost + decrease) or cost < _COST_FLOOR_MM2:
            converged = True
            break
    return FrameFit(theta, point_rms_mm(res)[0], done, converged)


def world_root(
    frames: FloatArray, palm: FloatArray, theta_local: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Root Euler angles (T, 3, unwrapped) and translation (T, 3) in the world frame.

    The fit's root is relative to each hand frame: R = W F R_local,
    t = W (palm + F t_local), with W = `LEAP_TO_WORLD`, F = ``frames``.
    """
    r_local = np.stack([root_rotation(*th[0:3]) for th in theta_local])
    r_world = LEAP_TO_WORLD @ frames @ r_local
    euler = Rotation.from_matrix(r_world).as_euler("XYZ")  # intrinsic: Rx Ry Rz
    euler = np.unwrap(euler, axis=0)
    trans = (palm + np.einsum("tij,tj->ti", frames, theta_local[:, 3:6])) @ LEAP_TO_WORLD.T
    return euler, trans


# ------------------------------------------------------------------ orchestration


def _resample(
    rec: LeapRecording, frames: FloatArray, local: FloatArray, rate_hz: float, max_gap_s: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """Valid input frames resampled at ``rate_hz``: (t, frames, palm, local, gap)."""
    idx_valid = np.flatnonzero(rec.valid)
    tv = rec.t[idx_valid]
    n_out = int(np.floor((tv[-1] - tv[0]) * rate_hz + 1e-9)) + 1
    t_out = tv[0] + np.arange(n_out) / rate_hz
    k = np.clip(np.searchsorted(tv, t_out, side="right") - 1, 0, tv.size - 2)
    w = (t_out - tv[k]) / (tv[k + 1] - tv[k])
    lv, pv = local[idx_valid], rec.palm[idx_valid]
    local_out = (1.0 - w)[:, None, None, None] * lv[k] + w[:, None, None, None] * lv[k + 1]
    palm_out = (1.0 - w)[:, None] * pv[k] + w[:, None] * pv[k + 1]
    slerp = Slerp(tv, Rotation.from_matrix(frames[idx_valid]))
    frames_out = slerp(t_out).as_matrix()
    exact = w <= 1e-9  # a sample on an input frame needs no interpolation
    gap = ((tv[k + 1] - tv[k] > max_gap_s) | (idx_valid[k + 1] - idx_valid[k] > 1)) & ~exact
    return t_out - t_out[0], frames_out, palm_out, local_out, gap


def retarget_recording(
    rec: LeapRecording, shape: HandShape, config: RetargetConfig | None = None
) -> RetargetResult:
    """Retarget ``rec`` onto the subject ``shape``: a "manipulation" `Motion` at 60 Hz.

    Frames are fit in time order, each warm-started from the previous one;
    the first frame and frames after a gap start cold from `neutral_pose`.
    ``Motion.residual_mm`` is the RMS over the 19 point residuals
    (`point_rms_mm`). Cost: T_out x (``iterations`` bound) x ~0.5 ms; the
    measured mean is in README.md. Raises ValueError only for a recording
    with zero-length bones.
    """
    cfg = config or RetargetConfig()
    frames = hand_frames(rec.palm_normal, rec.direction)
    local = leap_local_keypoints(rec, frames)
    t_out, f_out, palm_out, local_out, gap = _resample(rec, frames, local, cfg.rate_hz,
                                                       cfg.max_gap_s)
    bone_dir, base = direction_targets(local_out)
    scale = palm_scale(shape, base)
    mcp_target = scaled_base_targets(base, scale)
    mcp_centroid = shape.base_mm[1:].mean(axis=0)

    n = t_out.size
    theta_local = np.empty((n, N_PARAMETERS))
    rms = np.empty((n, 3))
    iters = np.empty(n, dtype=np.int64)
    flags = np.zeros(n, dtype=np.uint8)
    cold = neutral_pose()
    start = time.perf_counter()
    prev: FloatArray | None = None
    for i in range(n):
        if prev is None or gap[i]:
            theta0 = cold.copy()
            theta0[3:6] = mcp_target[i].mean(axis=0) - mcp_centroid
            budget = cfg.first_iterations
        else:
            theta0, budget = prev, cfg.iterations
        fit = fit_frame(shape, theta0, bone_dir[i], mcp_target[i], budget, cfg.weights, cfg.tol)
        theta_local[i], iters[i] = fit.theta, fit.iterations
        if not fit.converged:
            flags[i] |= MotionFlag.NOT_CONVERGED
        if gap[i]:
            flags[i] |= MotionFlag.GAP
        prev = fit.theta
    elapsed = time.perf_counter() - start

    # Residual breakdown (one forward per frame, outside the timed fit).
    for i in range(n):
        r = frame_residuals(shape, forward(shape, theta_local[i]), bone_dir[i], mcp_target[i],
                            cfg.weights)
        rms[i] = point_rms_mm(r)

    theta = theta_local.copy()
    theta[:, 0:3], theta[:, 3:6] = world_root(f_out, palm_out, theta_local)
    motion = Motion(
        t=t_out, theta=theta, source=rec.name, phase="manipulation", rate_hz=cfg.rate_hz,
        residual_mm=rms[:, 0], flags=flags,
    )
    return RetargetResult(motion, scale, rms[:, 1], rms[:, 2], iters, elapsed)
