"""The hand model's tables: parameter order and limits, landmarks, locators.

These tables are the single definition of names and order (DESIGN.md, "one
table defines order and names"); the firmware's generated tables and the
proto enums are derived from them, never typed again.

Limits are stored in radians (angles) and millimetres (translations); the
``source`` column says where each number comes from. Root parameters are
unlimited (``-inf .. inf``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

DIGITS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
FINGERS: tuple[str, ...] = DIGITS[1:]

N_PARAMETERS = 28
N_LANDMARKS = 21
N_LOCATORS = 14

#: Index of the first of the four per-digit parameters; digit d owns
#: ``DIGIT_PARAMETER_START + 4 * d + (0, 1, 2, 3)`` =
#: (base flexion, base abduction, middle-joint flexion, distal-joint flexion).
DIGIT_PARAMETER_START = 6
WRIST_FLEX_INDEX = 26
WRIST_DEV_INDEX = 27


@dataclass(frozen=True)
class Parameter:
    """One entry of the parameter vector ``theta``.

    ``lower``/``upper`` are in ``unit`` ("rad" or "mm"); ``observable_by_glove``
    is False where nothing the glove measures constrains the value (the wrist
    angles: the hub sits on the dorsum and nothing measures the forearm).
    """

    name: str
    lower: float
    upper: float
    unit: Literal["rad", "mm"]
    source: str
    observable_by_glove: bool


_INF = math.inf
_RAD = math.pi / 180.0

_SRC_README = "data/README.md typical range of motion"
_SRC_MCP_FLEX = _SRC_README + " (MCP flexion 0-90, hyperextension to about 30-45; 30 used)"
_SRC_MCP_ABD = _SRC_README + " (MCP abduction about +-20)"
_SRC_PIP = _SRC_README + " (PIP 0-100, to 110)"
_SRC_DIP = _SRC_README + " (DIP 0-80, about 10 hyperextension)"
_SRC_CMC_FLEX = (
    "chosen: CMC flexion-extension roughly parallel to the palm; -20 puts the first metacarpal "
    "60 deg from the index (mean radial abduction 62.9 deg, Barakat, Field & Taylor 2013, "
    "Hand 8:179), +40 at its closest approach to the index (24 deg; the flexion plane passes "
    "palmar of it); arc 60 deg vs the 40-50 deg textbook flexion-extension arc"
)
_SRC_CMC_ABD = _SRC_README + " (thumb CMC abduction 0-60; cf. anteposition 61 deg, Barakat 2013)"
_SRC_THUMB_MCP = _SRC_README + " (thumb MCP 0-55)"
_SRC_THUMB_IP = _SRC_README + " (thumb IP -15 to 80)"
_SRC_WRIST_FLEX = (
    "AAOS 1965 'Joint Motion: Method of Measuring and Recording' (extension 70, flexion 80); "
    "flexion capped at 70 (AMA Guides: 60) for a symmetric -70..70"
)
_SRC_WRIST_DEV = "AAOS 1965 'Joint Motion: Method of Measuring and Recording' (ulnar 30, radial 20)"
_SRC_ROOT = "unlimited (rigid root pose)"


def _deg(lo: float, hi: float) -> tuple[float, float]:
    return lo * _RAD, hi * _RAD


def _build_parameters() -> tuple[Parameter, ...]:
    rows: list[Parameter] = []
    for axis in ("rx", "ry", "rz"):
        rows.append(Parameter(f"root_{axis}", -_INF, _INF, "rad", _SRC_ROOT, True))
    for axis in ("tx", "ty", "tz"):
        rows.append(Parameter(f"root_{axis}", -_INF, _INF, "mm", _SRC_ROOT, True))
    thumb = (
        ("thumb_cmc_flex", _deg(-20.0, 40.0), _SRC_CMC_FLEX),
        ("thumb_cmc_abd", _deg(0.0, 60.0), _SRC_CMC_ABD),
        ("thumb_mcp", _deg(0.0, 55.0), _SRC_THUMB_MCP),
        ("thumb_ip", _deg(-15.0, 80.0), _SRC_THUMB_IP),
    )
    for name, (lo, hi), src in thumb:
        rows.append(Parameter(name, lo, hi, "rad", src, True))
    for finger in FINGERS:
        finger_rows = (
            (f"{finger}_mcp_flex", _deg(-30.0, 90.0), _SRC_MCP_FLEX),
            (f"{finger}_mcp_abd", _deg(-20.0, 20.0), _SRC_MCP_ABD),
            (f"{finger}_pip", _deg(0.0, 110.0), _SRC_PIP),
            (f"{finger}_dip", _deg(-10.0, 80.0), _SRC_DIP),
        )
        for name, (lo, hi), src in finger_rows:
            rows.append(Parameter(name, lo, hi, "rad", src, True))
    lo, hi = _deg(-70.0, 70.0)
    rows.append(Parameter("wrist_flex", lo, hi, "rad", _SRC_WRIST_FLEX, False))
    lo, hi = _deg(-30.0, 20.0)
    rows.append(Parameter("wrist_dev", lo, hi, "rad", _SRC_WRIST_DEV, False))
    return tuple(rows)


#: The 28 parameters of ``theta``, in order (DESIGN.md hand model).
PARAMETERS: tuple[Parameter, ...] = _build_parameters()
PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
PARAMETER_INDEX: dict[str, int] = {n: i for i, n in enumerate(PARAMETER_NAMES)}
LOWER_LIMITS: FloatArray = np.array([p.lower for p in PARAMETERS], dtype=np.float64)
UPPER_LIMITS: FloatArray = np.array([p.upper for p in PARAMETERS], dtype=np.float64)
OBSERVABLE: NDArray[np.bool_] = np.array([p.observable_by_glove for p in PARAMETERS])
LOWER_LIMITS.setflags(write=False)
UPPER_LIMITS.setflags(write=False)
OBSERVABLE.setflags(write=False)


@dataclass(frozen=True)
class Landmark:
    """An anatomical landmark: a joint centre or fingertip.

    ``digit`` is -1 for the palm landmarks; ``segment`` names the body the
    point is fixed to: -1 root (the wrist joint centre, moved only by the root
    translation), 0 palm body, or ``1 + k`` for segment k (0..2) of ``digit``.
    """

    name: str
    digit: int
    segment: int


def _build_landmarks() -> tuple[Landmark, ...]:
    rows = [Landmark("wrist", -1, -1), Landmark("palm_centre", -1, 0)]
    # Thumb: segment 0 is the metacarpal, so its MCP is the end of segment 0.
    rows += [Landmark("thumb_mcp", 0, 1), Landmark("thumb_ip", 0, 2), Landmark("thumb_tip", 0, 3)]
    for d, finger in enumerate(FINGERS, start=1):
        rows += [
            Landmark(f"{finger}_mcp", d, 0),
            Landmark(f"{finger}_pip", d, 1),
            Landmark(f"{finger}_dip", d, 2),
            Landmark(f"{finger}_tip", d, 3),
        ]
    return tuple(rows)


#: The 21 landmarks, in order (DESIGN.md, paper Section "Hand Model").
LANDMARKS: tuple[Landmark, ...] = _build_landmarks()
LANDMARK_NAMES: tuple[str, ...] = tuple(lm.name for lm in LANDMARKS)
LANDMARK_INDEX: dict[str, int] = {n: i for i, n in enumerate(LANDMARK_NAMES)}


@dataclass(frozen=True)
class Locator:
    """A point where the glove's fiber rests on a digit (paper Section "IK").

    It lies on segment ``segment`` (0..2) of ``digit`` at ``HandShape.locator_fraction``
    of the bone plus ``HandShape.locator_height_mm`` along the segment's dorsal
    (+z) axis. ``role`` is "distal" (fingernail: distal position and axis
    terms), "intermediate" or "proximal" (point-to-spline terms).
    """

    name: str
    digit: int
    segment: int
    role: Literal["distal", "intermediate", "proximal"]


def _build_locators() -> tuple[Locator, ...]:
    rows = [Locator(f"{dg}_distal", d, 2, "distal") for d, dg in enumerate(DIGITS)]
    rows += [Locator(f"{dg}_intermediate", d, 1, "intermediate") for d, dg in enumerate(DIGITS)]
    rows += [
        Locator(f"{dg}_proximal", d, 0, "proximal") for d, dg in enumerate(DIGITS) if d > 0
    ]
    return tuple(rows)


#: The 14 locators, in order: 5 distal, 5 intermediate, 4 proximal.
LOCATORS: tuple[Locator, ...] = _build_locators()
LOCATOR_NAMES: tuple[str, ...] = tuple(lc.name for lc in LOCATORS)
LOCATOR_INDEX: dict[str, int] = {n: i for i, n in enumerate(LOCATOR_NAMES)}


def neutral_pose() -> FloatArray:
    """A relaxed, slightly flexed right hand at the origin (28,), inside the limits.

    Fingers: MCP 20 deg with a small fan (index +5 .. pinky -8 deg abduction),
    PIP 30, DIP 15 deg; thumb CMC flexion 28, abduction 5, MCP 10, IP 10 deg
    (thumb tip about 50 mm from the index DIP, palmar to it);
    wrist and root at zero. Cost: O(1), allocates one (28,) array.
    """
    theta = np.zeros(N_PARAMETERS)
    r = _RAD
    thumb = DIGIT_PARAMETER_START
    theta[thumb : thumb + 4] = (28 * r, 5 * r, 10 * r, 10 * r)
    spread = {"index": 5.0, "middle": 0.0, "ring": -4.0, "pinky": -8.0}
    for finger, abd in spread.items():
        i = PARAMETER_INDEX[f"{finger}_mcp_flex"]
        theta[i : i + 4] = (20 * r, abd * r, 30 * r, 15 * r)
    return theta


def clamp_to_limits(theta: ArrayLike) -> FloatArray:
    """Return a copy of ``theta`` (..., 28) clipped to ``PARAMETERS`` limits.

    Root parameters are unlimited and pass through. Cost: O(28) per pose.
    """
    arr = np.asarray(theta, dtype=np.float64)
    if arr.shape[-1] != N_PARAMETERS:
        raise ValueError(f"theta must have {N_PARAMETERS} entries in its last axis: {arr.shape}")
    return np.clip(arr, LOWER_LIMITS, UPPER_LIMITS)


def within_limits(theta: ArrayLike, tol: float = 0.0) -> bool:
    """True when every entry of ``theta`` (28,) lies inside its limits (+- ``tol``)."""
    arr = np.asarray(theta, dtype=np.float64)
    return bool(np.all(arr >= LOWER_LIMITS - tol) and np.all(arr <= UPPER_LIMITS + tol))
