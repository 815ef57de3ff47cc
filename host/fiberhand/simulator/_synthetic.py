"""Test support: Leap-layout recordings synthesised from known angles through our own FK.

`leap_arrays_from_theta` is the inverse of the retargeting's input side: our
landmarks become Leap's joints (the thumb's "mcp" is the CMC, Leap's quirk),
the palm centre becomes ``palm``, the palm axes ``direction`` (x) and
``palm_normal`` (-z), and the world frame (z up) becomes Leap's y-up frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from fiberhand.handmodel import (
    LANDMARK_INDEX,
    LOWER_LIMITS,
    N_PARAMETERS,
    UPPER_LIMITS,
    HandShape,
    forward,
)
from fiberhand.simulator.retarget import LEAP_TO_WORLD, chain_points

FloatArray = NDArray[np.float64]
#: Leap's left-right mirror (sensor x -> -x) used to make a left-hand recording.
LEAP_MIRROR = np.diag([-1.0, 1.0, 1.0])


def smooth_trajectory(t: FloatArray, seed: int = 0, margin: float = 0.12) -> FloatArray:
    """(T, 28) smooth angles inside [lo + margin, hi - margin] of each range (fraction),
    wrist zero, root rotating by tens of degrees and moving by ~100 mm about (0, 0, 200)."""
    rng = np.random.default_rng(seed)
    theta = np.zeros((t.size, N_PARAMETERS))
    j = np.arange(6, 26)
    lo, hi = LOWER_LIMITS[j], UPPER_LIMITS[j]
    mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0 * (1.0 - 2.0 * margin)
    freq = rng.uniform(0.3, 1.2, j.size)
    phase = rng.uniform(0.0, 2.0 * np.pi, j.size)
    theta[:, j] = mid + half * np.sin(2.0 * np.pi * freq * t[:, None] + phase)
    rf = rng.uniform(0.2, 0.5, 6)
    rp = rng.uniform(0.0, 2.0 * np.pi, 6)
    theta[:, 0:3] = np.radians(40.0) * np.sin(2.0 * np.pi * rf[:3] * t[:, None] + rp[:3])
    theta[:, 3:6] = 100.0 * np.sin(2.0 * np.pi * rf[3:] * t[:, None] + rp[3:])
    theta[:, 5] += 200.0
    return theta


def leap_arrays_from_theta(
    shape: HandShape, theta: FloatArray, t: FloatArray, hand_type: str = "right"
) -> dict[str, Any]:
    """A `parse_leap`-ready dict for the poses ``theta`` (T, 28) at times ``t``.

    ``hand_type="left"`` mirrors the whole recording (Leap x -> -x): a left
    hand with the same joint angles.
    """
    to_leap = LEAP_TO_WORLD.T
    if hand_type == "left":
        to_leap = LEAP_MIRROR @ to_leap
    n = t.size
    joints = np.empty((n, 5, 4, 3))
    palm = np.empty((n, 3))
    normal = np.empty((n, 3))
    direction = np.empty((n, 3))
    for i in range(n):
        pose = forward(shape, theta[i])
        joints[i] = chain_points(pose) @ to_leap.T
        palm[i] = to_leap @ pose.landmarks[LANDMARK_INDEX["palm_centre"]]
        direction[i] = to_leap @ pose.palm_rotation[:, 0]
        normal[i] = -(to_leap @ pose.palm_rotation[:, 2])
    return {
        "t": t.astype(np.float64),
        "joints": joints.astype(np.float32),
        "joint_keys": np.array(["mcpPosition", "pipPosition", "dipPosition", "tipPosition"]),
        "finger_order": np.array(["thumb", "index", "middle", "ring", "pinky"]),
        "palm": palm.astype(np.float32),
        "palm_normal": normal.astype(np.float32),
        "direction": direction.astype(np.float32),
        "hand_type": np.array(hand_type),
    }


def short_session(path: Any, model: Any, seconds: float = 0.25, seed: int = 4,
                  route_model: str = "rod") -> tuple[Any, Any]:
    """Simulate the first ``seconds`` of subject 0's range of motion to ``path``.

    Returns (subject, read_session(path)); glove seed 1, don seed 2.
    ``route_model``: `simulate_session`'s.
    """
    from fiberhand.glove import load_glove
    from fiberhand.recording import read_session
    from fiberhand.simulator.motion import truncate
    from fiberhand.simulator.rom import rom_motion
    from fiberhand.simulator.sensor import glove_instance, session_state
    from fiberhand.simulator.session import simulate_session
    from fiberhand.simulator.subjects import sample_subjects

    glove = load_glove()
    subject = sample_subjects(1, 0)[0]
    motion = truncate(rom_motion(subject.true_shape), seconds)
    simulate_session(path, glove, glove_instance(glove, 1, model), subject, 0,
                     session_state(glove, 2, model), motion, model, seed,
                     route_model=route_model)  # type: ignore[arg-type]
    return subject, read_session(path)
