"""Motions the simulator plays (`Motion`) and the recorded Leap input (`LeapRecording`).

A `Motion` is a joint-angle trajectory of the 28-parameter hand model at a
uniform rate, labelled with its phase ("range_of_motion" for the scripted
protocol of `rom.py`, "manipulation" for recorded motion retargeted by
`retarget.py`), with per-frame fit residuals and named health flags.

`load_leap` / `parse_leap` read and validate the Leap Motion v2 recordings of
``data/motion/leap`` (layout: data/README.md). Validation errors are
`MotionFormatError` naming the file and the field; frames with non-finite
values are not an error: they are flagged as dropped (``valid`` False) and
the retargeting interpolates across them.
"""

from __future__ import annotations

import enum
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from fiberhand.handmodel import N_PARAMETERS
from fiberhand.simulator.data import data_dir

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Phase = Literal["range_of_motion", "manipulation"]
PHASES: tuple[Phase, ...] = ("range_of_motion", "manipulation")
#: Output rate of every motion (the glove's frame rate, DESIGN.md).
RATE_HZ = 60.0

LEAP_FOLDER = "motion/leap"
#: Joint keys the retargeting uses, in this order (Leap v2 names end in "Position").
LEAP_JOINTS: tuple[str, ...] = ("mcp", "pip", "dip", "tip")
LEAP_FINGER_ORDER: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
_REQUIRED = ("t", "joints", "joint_keys", "palm", "palm_normal", "direction", "hand_type")


class MotionFlag(enum.IntFlag):
    """Per-frame health bits of a `Motion` (``Motion.flags``)."""

    #: The input sample was interpolated across dropped frames or a time gap
    #: longer than the retargeting's ``max_gap_s``.
    GAP = 1
    #: The per-frame fit hit its iteration bound (pose is the best found).
    NOT_CONVERGED = 2


@dataclass(frozen=True)
class MotionStep:
    """A labelled span ``[start, stop)`` of frames inside a motion (e.g. "pinch_index")."""

    name: str
    start: int
    stop: int


@dataclass(frozen=True)
class Motion:
    """A hand-model trajectory at a uniform rate.

    Fields:
        t (T,): seconds from the motion's start, ``k / rate_hz``.
        theta (T, 28): PARAMETERS order (rad, mm). The root pose is in the
            motion's world frame (z up; for Leap input, `LEAP_TO_WORLD`).
        source: where it came from (file stem, or "rom:<protocol>").
        phase: "range_of_motion" or "manipulation" (evaluation table phases).
        rate_hz: sample rate.
        residual_mm (T,): RMS fit residual per frame (NaN for scripted motion).
        flags (T,) uint8: `MotionFlag` bits.
        steps: labelled spans (the protocol's steps; empty for recordings).
    """

    t: FloatArray
    theta: FloatArray
    source: str
    phase: Phase
    rate_hz: float
    residual_mm: FloatArray
    flags: NDArray[np.uint8]
    steps: tuple[MotionStep, ...] = ()

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        if self.t.shape != (n,) or self.theta.shape != (n, N_PARAMETERS):
            raise ValueError(f"Motion: t {self.t.shape} / theta {self.theta.shape} mismatch")
        if self.residual_mm.shape != (n,) or self.flags.shape != (n,):
            raise ValueError("Motion: residual_mm and flags must have one entry per frame")
        if self.phase not in PHASES:
            raise ValueError(f"Motion.phase must be one of {PHASES}, not {self.phase!r}")

    @property
    def n_frames(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.rate_hz


class MotionFormatError(ValueError):
    """A motion file is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class LeapRecording:
    """One validated Leap Motion v2 recording (Leap sensor frame: y up, mm, s).

    Fields:
        name: file stem.
        t (T,): strictly increasing seconds.
        joints (T, 5, 4, 3): digits thumb..pinky, joints `LEAP_JOINTS`
            (mcp, pip, dip, tip). The thumb's "mcp" is its CMC (Leap's thumb
            metacarpal has zero length), so the thumb's pip/dip/tip are our
            thumb MCP, IP and tip.
        palm, palm_normal, direction (T, 3): palm centre, unit palm normal
            (out of the palm) and unit palm direction (towards the fingers).
        hand_type: "left" or "right".
        valid (T,): False for dropped frames (non-finite values, degenerate
            palm normal/direction); their data must not be used.
    """

    name: str
    t: FloatArray
    joints: FloatArray
    palm: FloatArray
    palm_normal: FloatArray
    direction: FloatArray
    hand_type: Literal["left", "right"]
    valid: BoolArray

    @property
    def n_dropped(self) -> int:
        return int(np.count_nonzero(~self.valid))


def leap_files(path: str | Path | None = None) -> list[Path]:
    """The Leap recordings (``*.npz``) under ``<data>/motion/leap``, sorted by name."""
    folder = data_dir(path) / LEAP_FOLDER
    return sorted(folder.glob("*.npz"))


def load_leap(path: str | Path) -> LeapRecording:
    """Load and validate one ``.npz`` recording (see `parse_leap`). Cost: O(T)."""
    file = Path(path)
    try:
        with np.load(file, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except FileNotFoundError as exc:
        raise MotionFormatError(f"{file}: no such motion file") from exc
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise MotionFormatError(f"{file}: not a readable .npz archive "
                                f"({exc or type(exc).__name__})") from exc
    return parse_leap(arrays, name=file.stem)


def parse_leap(arrays: Mapping[str, Any], name: str = "<leap>") -> LeapRecording:
    """Validate decoded recording arrays and build a `LeapRecording`.

    Raises `MotionFormatError` "<name>: field '<f>': <what>" for a missing
    key, a wrong shape or dtype, a non-finite or non-increasing ``t``, missing
    joint keys, an unknown hand type, or fewer than 2 usable frames. Rows with
    non-finite values (or a palm normal / direction that is not a unit vector
    within 10 %, or not perpendicular within 0.1) are flagged in ``valid``.
    Cost: O(T); copies the arrays as float64.
    """

    def fail(field: str, message: str) -> MotionFormatError:
        return MotionFormatError(f"{name}: field {field!r}: {message}")

    for key in _REQUIRED:
        if key not in arrays:
            raise fail(key, "missing")

    def numeric(field: str) -> FloatArray:
        arr = np.asarray(arrays[field])
        if not np.issubdtype(arr.dtype, np.number):
            raise fail(field, f"must be numeric, got dtype {arr.dtype}")
        return np.asarray(arr, dtype=np.float64)

    t = numeric("t")
    if t.ndim != 1 or t.shape[0] < 2:
        raise fail("t", f"must have shape (T,) with T >= 2, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise fail("t", f"non-finite time at index {int(np.flatnonzero(~np.isfinite(t))[0])}")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = int(bad[0])
        raise fail("t", f"not strictly increasing at index {i + 1} ({t[i]} -> {t[i + 1]})")
    n = t.shape[0]

    keys = [str(k) for k in np.asarray(arrays["joint_keys"]).reshape(-1)]
    short = [k[: -len("Position")] if k.endswith("Position") else k for k in keys]
    missing = [k for k in LEAP_JOINTS if k not in short]
    if missing:
        raise fail("joint_keys", f"needs {list(LEAP_JOINTS)}, missing {missing} (has {keys})")
    joints = numeric("joints")
    if joints.shape != (n, 5, len(keys), 3):
        raise fail("joints", f"must have shape (T, 5, K, 3) = ({n}, 5, {len(keys)}, 3), "
                             f"got {joints.shape}")
    joints = joints[:, :, [short.index(k) for k in LEAP_JOINTS], :]

    if "finger_order" in arrays:
        order = tuple(str(f) for f in np.asarray(arrays["finger_order"]).reshape(-1))
        if order != LEAP_FINGER_ORDER:
            raise fail("finger_order", f"must be {LEAP_FINGER_ORDER}, got {order}")

    vectors = {}
    for field in ("palm", "palm_normal", "direction"):
        v = numeric(field)
        if v.shape != (n, 3):
            raise fail(field, f"must have shape (T, 3) = ({n}, 3), got {v.shape}")
        vectors[field] = v

    hand = str(np.asarray(arrays["hand_type"]).reshape(-1)[0]) if np.size(
        arrays["hand_type"]) else ""
    if hand not in ("left", "right"):
        raise fail("hand_type", f"must be 'left' or 'right', got {hand!r}")

    finite = np.all(np.isfinite(joints.reshape(n, -1)), axis=1)
    for v in vectors.values():
        finite &= np.all(np.isfinite(v), axis=1)
    with np.errstate(invalid="ignore"):
        nrm = np.linalg.norm(vectors["palm_normal"], axis=1)
        drn = np.linalg.norm(vectors["direction"], axis=1)
        dot = np.einsum("ij,ij->i", vectors["palm_normal"], vectors["direction"])
        unit = (np.abs(nrm - 1.0) < 0.1) & (np.abs(drn - 1.0) < 0.1) & (np.abs(dot) < 0.1)
    valid = finite & unit
    if np.count_nonzero(valid) < 2:
        raise fail("joints", f"only {int(np.count_nonzero(valid))} of {n} frames are usable "
                             "(non-finite values or degenerate palm_normal/direction)")
    return LeapRecording(
        name=name,
        t=t,
        joints=joints,
        palm=vectors["palm"],
        palm_normal=vectors["palm_normal"],
        direction=vectors["direction"],
        hand_type="left" if hand == "left" else "right",
        valid=valid,
    )


def min_jerk(s: FloatArray) -> FloatArray:
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of s in [0, 1] (clipped)."""
    s = np.clip(s, 0.0, 1.0)
    return np.asarray(s**3 * (10.0 - 15.0 * s + 6.0 * s * s))


def concatenate(motions: list[Motion], transition_s: float = 0.5) -> Motion:
    """Play ``motions`` (same phase and rate) one after another as one `Motion`.

    Between two motions the hand moves from the last pose of one to the
    first of the next in ``transition_s`` with a minimum-jerk profile (no
    jumps a real hand could not make); transition frames carry the `GAP`
    flag and a NaN residual. The source joins the sources with "+".
    """
    if not motions:
        raise ValueError("nothing to concatenate")
    rate, phase = motions[0].rate_hz, motions[0].phase
    if any(m.rate_hz != rate or m.phase != phase for m in motions):
        raise ValueError("motions to concatenate need one rate and one phase")
    k_move = int(round(transition_s * rate))
    thetas, residuals, flags = [motions[0].theta], [motions[0].residual_mm], [motions[0].flags]
    for prev, nxt in zip(motions, motions[1:], strict=False):
        if k_move:
            s = min_jerk(np.arange(1, k_move + 1) / (k_move + 1))
            a, b = prev.theta[-1], nxt.theta[0]
            thetas.append(a + s[:, None] * (b - a))
            residuals.append(np.full(k_move, np.nan))
            flags.append(np.full(k_move, MotionFlag.GAP, dtype=np.uint8))
        thetas.append(nxt.theta)
        residuals.append(nxt.residual_mm)
        flags.append(nxt.flags)
    theta = np.concatenate(thetas)
    return Motion(
        t=np.arange(theta.shape[0], dtype=np.float64) / rate, theta=theta,
        source="+".join(m.source for m in motions), phase=phase, rate_hz=rate,
        residual_mm=np.concatenate(residuals), flags=np.concatenate(flags).astype(np.uint8))


def truncate(motion: Motion, seconds: float) -> Motion:
    """The first ``seconds`` of ``motion`` (at least one frame); steps clipped to it."""
    n = max(1, min(motion.n_frames, int(round(seconds * motion.rate_hz))))
    steps = tuple(MotionStep(st.name, st.start, min(st.stop, n)) for st in motion.steps
                  if st.start < n)
    return Motion(motion.t[:n], motion.theta[:n], motion.source, motion.phase, motion.rate_hz,
                  motion.residual_mm[:n], motion.flags[:n], steps)
