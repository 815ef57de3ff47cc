"""The scripted range-of-motion protocol (paper, Experiments: "range of motion").

The paper's subjects first run through a range-of-motion protocol: pinch of
each finger to the thumb, palm flat on a table, thumb-to-finger side rub,
fist, splay. `rom_motion` scripts it as smooth joint-angle trajectories at
60 Hz for a given `HandShape`, labelled phase "range_of_motion", one
`MotionStep` per step.

Key poses come from the hand model, not from fixed angles where contact
matters: `pinch_pose` solves the thumb and finger angles that bring the two
tips together, `side_rub_pose` the thumb angles that put its tip on the
radial side of the index's middle phalanx. Between key poses the angles
follow a minimum-jerk profile (10 s^3 - 15 s^4 + 6 s^5), so velocity and
acceleration are zero at every key pose. The root stays at the origin with
the identity rotation (world = hand frame at rest: palm down, dorsal up);
for "palm_flat" the table is the plane below the palm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fiberhand.handmodel import (
    FINGERS,
    LANDMARK_INDEX,
    LOWER_LIMITS,
    N_PARAMETERS,
    PARAMETER_INDEX,
    UPPER_LIMITS,
    HandShape,
    forward,
    jacobians,
)
from fiberhand.simulator.motion import RATE_HZ, Motion, MotionStep, min_jerk

FloatArray = NDArray[np.float64]
_DEG = np.pi / 180.0
SOURCE = "rom:paper"

_THUMB = [PARAMETER_INDEX[n] for n in ("thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp", "thumb_ip")]


def _finger_params(finger: str) -> list[int]:
    i = PARAMETER_INDEX[f"{finger}_mcp_flex"]
    return [i, i + 1, i + 2, i + 3]


def _pose(thumb_deg: tuple[float, float, float, float],
          finger_deg: dict[str, tuple[float, float, float, float]]) -> FloatArray:
    th = np.zeros(N_PARAMETERS)
    th[_THUMB] = np.array(thumb_deg) * _DEG
    for f, q in finger_deg.items():
        th[_finger_params(f)] = np.array(q) * _DEG
    return th


#: Key postures (degrees: thumb cmc_flex, cmc_abd, mcp, ip; fingers mcp_flex,
#: mcp_abd, pip, dip), chosen inside the limits from data/README.md ranges.
REST = _pose((10, 10, 10, 10), {"index": (10, 3, 15, 8), "middle": (10, 0, 15, 8),
                                "ring": (10, -3, 15, 8), "pinky": (10, -6, 15, 8)})
FLAT = _pose((-10, 0, 0, 0), {"index": (0, 2, 0, 0), "middle": (0, 0, 0, 0),
                              "ring": (0, -2, 0, 0), "pinky": (0, -4, 0, 0)})
FIST = _pose((35, 25, 40, 35), {f: (85, 0, 100, 60) for f in FINGERS})
SPLAY = _pose((-20, 10, 0, 0), {"index": (0, 18, 0, 0), "middle": (0, 0, 0, 0),
                                "ring": (0, -12, 0, 0), "pinky": (0, -20, 0, 0)})
#: Starting guesses of the contact solves (a loose tip pinch).
_PINCH_START = {"thumb": (30, 30, 20, 10), "finger": (40, 0, 45, 20)}
#: Index posture for the side rub (a key-pinch-like curl) and the radial offset of
#: the rubbed surface from the bone axis, per hand length (about half a finger's width).
_RUB_INDEX = (65, 0, 70, 30)
RUB_SURFACE_TO_L = 0.045
#: The stroke runs between these fractions of the middle phalanx (0 = PIP,
#: 1 = DIP); nearer the PIP the thumb tip cannot reach the radial side within
#: its limits (measured: 4.5 mm short at 0, < 0.1 mm from 0.25 on, L 195-220).
RUB_STROKE = (0.25, 1.0)


@dataclass(frozen=True)
class ContactSolve:
    """Result of a contact solve: pose (28,), remaining distance (mm), iterations, converged."""

    theta: FloatArray
    distance_mm: float
    iterations: int
    converged: bool


def _solve_contact(
    shape: HandShape, theta0: FloatArray, params: list[int], residual_fn: str, finger: str,
    fraction: float = 0.0, iterations: int = 100, reg_mm_per_rad: float = 1.0,
) -> ContactSolve:
    """Levenberg-Marquardt on ``params`` (active-set limits, as `retarget.fit_frame`)
    for one contact.

    residual_fn "tips": thumb tip - finger tip; "rub": thumb tip - the point
    at ``fraction`` along the finger's middle phalanx, offset radially by
    ``RUB_SURFACE_TO_L`` L. A small pull (``reg_mm_per_rad``) towards
    ``theta0`` picks one pose out of the redundant ones. Cost per iteration:
    one `forward` + `jacobians`, a <= 8 x 8 solve.
    """
    idx = np.array(params)
    theta = np.clip(theta0, LOWER_LIMITS, UPPER_LIMITS)
    ref = theta[idx].copy()
    thumb_tip = LANDMARK_INDEX["thumb_tip"]
    lm_tip = LANDMARK_INDEX[f"{finger}_tip"]
    fi = FINGERS.index(finger) + 1
    offset = RUB_SURFACE_TO_L * shape.hand_length_mm

    def residual(th: FloatArray) -> tuple[FloatArray, FloatArray]:
        pose = forward(shape, th)
        jac = jacobians(shape, th, pose)
        if residual_fn == "tips":
            r = pose.landmarks[thumb_tip] - pose.landmarks[lm_tip]
            j = jac.landmarks[thumb_tip] - jac.landmarks[lm_tip]
        else:
            rot = pose.segment_rotation[fi, 1]
            local = np.array([fraction * shape.bone_mm[fi, 1], offset, 0.0])
            target = pose.segment_origin[fi, 1] + rot @ local
            # The finger is held (not in params), so the target is constant.
            r = pose.landmarks[thumb_tip] - target
            j = jac.landmarks[thumb_tip]
        reg = reg_mm_per_rad * (th[idx] - ref)
        full = np.concatenate([r, reg])
        jj = np.vstack([j[:, idx], reg_mm_per_rad * np.eye(idx.size)])
        return full, jj

    res, jac = residual(theta)
    cost = float(res @ res)
    lam = 1e-3
    converged = False
    done = 0
    for it in range(1, iterations + 1):
        done = it
        g = jac.T @ res
        q = theta[idx]
        # Active set: a joint at a limit that the gradient pushes outwards is held.
        move = ~(((q <= LOWER_LIMITS[idx] + 1e-12) & (g > 0.0))
                 | ((q >= UPPER_LIMITS[idx] - 1e-12) & (g < 0.0)))
        a = jac[:, move].T @ jac[:, move]
        step = np.linalg.solve(a + lam * np.diag(np.diag(a)), -g[move])
        trial = theta.copy()
        trial[idx[move]] += step
        trial = np.clip(trial, LOWER_LIMITS, UPPER_LIMITS)
        t_res, t_jac = residual(trial)
        t_cost = float(t_res @ t_res)
        if t_cost < cost:
            decrease = cost - t_cost
            theta, res, jac, cost = trial, t_res, t_jac, t_cost
            lam = max(lam / 3.0, 1e-9)
            if decrease <= 1e-8 * (cost + decrease):
                converged = True
                break
        else:
            lam *= 4.0
            if lam > 1e10:
                converged = True
                break
    return ContactSolve(theta, float(np.linalg.norm(res[:3])), done, converged)


def pinch_pose(shape: HandShape, finger: str, base: FloatArray | None = None) -> ContactSolve:
    """Thumb tip to ``finger`` tip: solves the thumb's and that finger's 8 angles.

    ``base`` (28,) gives the other digits and the root (default `REST`).
    ``distance_mm`` is the tip-to-tip distance left (0 when reachable).
    """
    if finger not in FINGERS:
        raise ValueError(f"finger must be one of {FINGERS}, not {finger!r}")
    th = (REST if base is None else base).copy()
    th[_THUMB] = np.array(_PINCH_START["thumb"]) * _DEG
    th[_finger_params(finger)] = np.array(_PINCH_START["finger"]) * _DEG
    return _solve_contact(shape, th, _THUMB + _finger_params(finger), "tips", finger)


def side_rub_pose(shape: HandShape, fraction: float, base: FloatArray | None = None
                  ) -> ContactSolve:
    """Thumb tip on the radial side of the index's middle phalanx at ``fraction`` (0 = PIP,
    1 = DIP); the index is held in `_RUB_INDEX`, the thumb's 4 angles are solved."""
    th = (REST if base is None else base).copy()
    th[_finger_params("index")] = np.array(_RUB_INDEX) * _DEG
    th[_THUMB] = np.array(_PINCH_START["thumb"]) * _DEG
    return _solve_contact(shape, th, _THUMB, "rub", "index", fraction=fraction)


@dataclass(frozen=True)
class RomScript:
    """The protocol as (step name, [(target pose, move s, hold s), ...]) entries."""

    steps: tuple[tuple[str, tuple[tuple[FloatArray, float, float], ...]], ...]


def rom_script(shape: HandShape) -> RomScript:
    """The protocol's key poses for ``shape`` (contact poses solved with the hand model).

    Steps: rest; pinch_index .. pinch_pinky (move 1 s, hold 0.5 s, release
    1 s); palm_flat (hold 2 s); thumb_side_rub (two strokes along the
    index's middle phalanx, `RUB_STROKE`, 0.8 s each); fist (close 1 s, hold
    1 s, open 1 s); splay (twice: spread 0.8 s, hold 0.5 s, close 0.8 s).
    About 28 s.
    """
    steps: list[tuple[str, tuple[tuple[FloatArray, float, float], ...]]] = []
    steps.append(("rest", ((REST, 0.0, 1.0),)))
    for finger in FINGERS:
        p = pinch_pose(shape, finger).theta
        steps.append((f"pinch_{finger}", ((p, 1.0, 0.5), (REST, 1.0, 0.0))))
    steps.append(("palm_flat", ((FLAT, 1.0, 2.0), (REST, 1.0, 0.0))))
    near = side_rub_pose(shape, RUB_STROKE[0]).theta
    far = side_rub_pose(shape, RUB_STROKE[1]).theta
    steps.append(("thumb_side_rub", ((near, 1.0, 0.2), (far, 0.8, 0.0), (near, 0.8, 0.0),
                                     (far, 0.8, 0.0), (near, 0.8, 0.2), (REST, 1.0, 0.0))))
    steps.append(("fist", ((FIST, 1.0, 1.0), (REST, 1.0, 0.0))))
    steps.append(("splay", ((SPLAY, 0.8, 0.5), (REST, 0.8, 0.0), (SPLAY, 0.8, 0.5),
                            (REST, 0.8, 0.5))))
    return RomScript(tuple(steps))


def rom_motion(shape: HandShape, rate_hz: float = RATE_HZ) -> Motion:
    """The range-of-motion protocol for ``shape`` as a `Motion` (phase "range_of_motion").

    Angles move between key poses with `min_jerk`; each step's frames form a
    `MotionStep`. ``residual_mm`` is NaN (scripted, not fitted); no flags.
    Cost: 6 contact solves (~100 ms) plus O(T) interpolation.
    """
    script = rom_script(shape)
    dt = 1.0 / rate_hz
    chunks: list[FloatArray] = []
    steps: list[MotionStep] = []
    current = REST.copy()
    n = 0
    for name, moves in script.steps:
        start = n
        for target, move_s, hold_s in moves:
            k_move = int(round(move_s * rate_hz))
            if k_move:
                s = min_jerk((np.arange(1, k_move + 1)) / k_move)
                chunks.append(current + s[:, None] * (target - current))
            k_hold = int(round(hold_s * rate_hz))
            if k_hold:
                chunks.append(np.tile(target, (k_hold, 1)))
            current = target
            n += k_move + k_hold
        steps.append(MotionStep(name, start, n))
    theta = np.concatenate(chunks)
    t = np.arange(theta.shape[0], dtype=np.float64) * dt
    return Motion(
        t=t, theta=theta, source=SOURCE, phase="range_of_motion", rate_hz=rate_hz,
        residual_mm=np.full(t.size, np.nan), flags=np.zeros(t.size, dtype=np.uint8),
        steps=tuple(steps),
    )
