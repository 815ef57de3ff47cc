"""Hand geometry (`HandShape`) and its scaling from a measured hand size.

Every number the forward kinematics reads is a field of `HandShape`, so a
simulator can perturb one bone (the between-person spread, Buryanov & Kotiuk
2010: SD about 2-6 mm per bone) and a firmware table generator can export the
whole shape. `scale_hand` fills it from hand length (and breadth) with the
Buchholz, Armstrong & Goldstein (1992) segment ratios.

Palm-frame geometry (right hand; x distal, y radial, z dorsal; origin at the
wrist joint centre; mm). Hand length is taken from the wrist joint centre to
the tip of the straight middle finger, so the middle tip is exactly at
``(hand_length, 0, 0)`` at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fiberhand.handmodel.tables import LOCATORS, N_LOCATORS

FloatArray = NDArray[np.float64]

#: Segment length / hand length, Buchholz, Armstrong & Goldstein 1992
#: (J. Biomech. 25:149-155, "Anthropometric data for describing the kinematics
#: of the human hand"), as quoted in data/README.md. Rows in DIGITS order;
#: columns (metacarpal, proximal, middle, distal); the thumb has no middle
#: phalanx (NaN). The distal segment runs from the distal joint to the tip.
BUCHHOLZ_RATIOS: FloatArray = np.array(
    [
        [0.251, 0.196, math.nan, 0.158],
        [0.374, 0.265, 0.143, 0.097],
        [0.373, 0.277, 0.170, 0.108],
        [0.336, 0.259, 0.165, 0.107],
        [0.295, 0.206, 0.117, 0.093],
    ]
)
BUCHHOLZ_RATIOS.setflags(write=False)

#: Mean hand breadth / hand length over all 6068 ANSUR II subjects (4082 men
#: 0.457, 1986 women 0.432; SD 0.024), computed from
#: shared/data/anthropometry/ansur2_hand_dims.csv.
ANSUR2_BREADTH_TO_LENGTH = 0.4490

# Modelling choices of this module (not from a table; see README.md).
MCP_SPAN_TO_BREADTH = 0.70  # index..pinky MCP joint centres span / skin breadth
FINGER_CMC_Y_TO_MCP_Y = 0.5  # carpus is narrower than the metacarpal heads
THUMB_CMC_TO_L = (0.04, 0.0, -0.04)  # thumb CMC x, -, z per hand length
THUMB_CMC_Y_TO_BREADTH = 0.30  # thumb CMC y per hand breadth
THUMB_REST_DEG = (38.0, 22.0, -80.0)  # spread about z, palmar tilt about y', roll about x''
DORSUM_HEIGHT_TO_L = 0.050  # dorsal skin above the middle metacarpal axis
# Locator fraction along the bone and dorsal height / hand length, by role;
# the thumb's are a little thicker (its intermediate is the proximal phalanx).
LOCATOR_FRACTION = {"distal": 0.55, "intermediate": 0.5, "proximal": 0.5}
LOCATOR_HEIGHT_TO_L = {"distal": 0.036, "intermediate": 0.042, "proximal": 0.050}
THUMB_LOCATOR_HEIGHT_TO_L = {"distal": 0.038, "intermediate": 0.047}


@dataclass(frozen=True)
class HandShape:
    """Every geometric number of one right hand (palm frame, mm, radians).

    Digit rows follow ``DIGITS`` (thumb, index, middle, ring, pinky). Each
    digit is a chain of three moving segments k = 0, 1, 2: thumb metacarpal,
    proximal, distal phalanx; finger proximal, middle, distal phalanx.

    Fields:
        hand_length_mm, hand_breadth_mm: what the shape was scaled from.
        base_mm (5, 3): the first moving joint of each digit in the palm
            frame: thumb CMC, finger MCPs (the metacarpal heads).
        bone_mm (5, 3): length of segment k of each digit; the distal one
            ends at the fingertip.
        thumb_rest_rad (3,): rest orientation of the thumb CMC frame in the
            palm frame, R = Rz(a0) Ry(a1) Rx(a2): spread from the x axis in
            the palm plane, palmar tilt, roll about the metacarpal
            (pronation). Fingers' rest frames are the palm frame.
        finger_cmc_mm (4, 3): finger CMC joints (metacarpal bases), fixed on
            the palm body; not used by the kinematics, kept for export and
            drawing (finger metacarpal = base_mm - finger_cmc_mm).
        locator_fraction (14,): position of each locator along its bone
            (0 = proximal joint, 1 = distal end), LOCATORS order.
        locator_height_mm (14,): dorsal offset of each locator from the bone
            axis (segment +z): where the fiber rests on the dorsal surface.
        dorsum_mm (3,): the dorsum point on the palm body (dorsal surface above
            the middle metacarpal), origin of the dorsum frame.

    Arrays are not copied; use `dataclasses.replace` with new arrays (or
    `perturbed`) to derive a shape.
    """

    hand_length_mm: float
    hand_breadth_mm: float
    base_mm: FloatArray
    bone_mm: FloatArray
    thumb_rest_rad: FloatArray
    finger_cmc_mm: FloatArray
    locator_fraction: FloatArray
    locator_height_mm: FloatArray
    dorsum_mm: FloatArray
    thumb_rest_rotation: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        expected = {
            "base_mm": (5, 3),
            "bone_mm": (5, 3),
            "thumb_rest_rad": (3,),
            "finger_cmc_mm": (4, 3),
            "locator_fraction": (N_LOCATORS,),
            "locator_height_mm": (N_LOCATORS,),
            "dorsum_mm": (3,),
        }
        for name, shp in expected.items():
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != shp:
                raise ValueError(f"HandShape.{name} must have shape {shp}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"HandShape.{name} has non-finite entries")
            object.__setattr__(self, name, arr)
        if np.any(self.bone_mm <= 0.0):
            raise ValueError("HandShape.bone_mm must be positive")
        a = self.thumb_rest_rad
        # Cached: the kinematics reads it on every call.
        object.__setattr__(self, "thumb_rest_rotation", _rot_zyx(a[0], a[1], a[2]))

    @property
    def finger_metacarpal_mm(self) -> FloatArray:
        """Length of the four finger metacarpals (CMC to MCP), (4,)."""
        return np.asarray(np.linalg.norm(self.base_mm[1:] - self.finger_cmc_mm, axis=1))

    @property
    def base_rotation(self) -> FloatArray:
        """Rest rotation of each digit's first joint frame in the palm frame, (5, 3, 3)."""
        rot = np.tile(np.eye(3), (5, 1, 1))
        rot[0] = self.thumb_rest_rotation
        return rot

    @property
    def palm_centre_mm(self) -> FloatArray:
        """Palm centre in the palm frame: centroid of the wrist and the four finger MCPs."""
        return np.asarray(self.base_mm[1:].sum(axis=0) / 5.0)

    def perturbed(self, bone_delta_mm: FloatArray) -> HandShape:
        """A copy with ``bone_delta_mm`` (5, 3) added to ``bone_mm`` (other fields shared)."""
        return HandShape(
            self.hand_length_mm,
            self.hand_breadth_mm,
            self.base_mm.copy(),
            self.bone_mm + np.asarray(bone_delta_mm, dtype=np.float64),
            self.thumb_rest_rad.copy(),
            self.finger_cmc_mm.copy(),
            self.locator_fraction.copy(),
            self.locator_height_mm.copy(),
            self.dorsum_mm.copy(),
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (floats and nested lists) for JSON or table generators."""
        out: dict[str, Any] = {
            "hand_length_mm": float(self.hand_length_mm),
            "hand_breadth_mm": float(self.hand_breadth_mm),
        }
        for name in (
            "base_mm", "bone_mm", "thumb_rest_rad", "finger_cmc_mm",
            "locator_fraction", "locator_height_mm", "dorsum_mm",
        ):
            out[name] = np.asarray(getattr(self, name)).tolist()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HandShape:
        """Inverse of `to_dict`; validates shapes."""
        return cls(
            float(data["hand_length_mm"]),
            float(data["hand_breadth_mm"]),
            np.asarray(data["base_mm"], dtype=np.float64),
            np.asarray(data["bone_mm"], dtype=np.float64),
            np.asarray(data["thumb_rest_rad"], dtype=np.float64),
            np.asarray(data["finger_cmc_mm"], dtype=np.float64),
            np.asarray(data["locator_fraction"], dtype=np.float64),
            np.asarray(data["locator_height_mm"], dtype=np.float64),
            np.asarray(data["dorsum_mm"], dtype=np.float64),
        )


def _rot_zyx(a: float, b: float, c: float) -> FloatArray:
    """Rz(a) @ Ry(b) @ Rx(c)."""
    ca, sa = math.cos(a), math.sin(a)
    cb, sb = math.cos(b), math.sin(b)
    cc, sc = math.cos(c), math.sin(c)
    rz = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cc, -sc], [0.0, sc, cc]])
    return np.asarray(rz @ ry @ rx)


def scale_hand(hand_length_mm: float, hand_breadth_mm: float | None = None) -> HandShape:
    """Build a `HandShape` from hand length (wrist to middle fingertip) and breadth.

    Bones: Buchholz et al. 1992 ratios times ``hand_length_mm`` (all 19).
    Breadth defaults to ``ANSUR2_BREADTH_TO_LENGTH * hand_length_mm``.
    Finger MCPs are equally spaced across ``MCP_SPAN_TO_BREADTH * breadth``
    with the middle MCP on the x axis; the middle ray's wrist-to-CMC carpal
    offset closes the hand length (L * (1 - sum of middle ratios) = 0.072 L);
    the other finger CMCs sit at the same x, at half the MCP's y, and each
    metacarpal keeps its Buchholz length (so the ring and pinky MCPs fall
    proximal). Thumb CMC, thumb rest rotation, locators and dorsum: the
    module constants above (README.md gives the reasoning).

    Cost: a few dozen scalar operations; allocates the shape's arrays.
    """
    length = float(hand_length_mm)
    if not (50.0 <= length <= 400.0):
        raise ValueError(f"hand_length_mm={length} is outside 50..400 mm")
    if hand_breadth_mm is None:
        breadth = ANSUR2_BREADTH_TO_LENGTH * length
    else:
        breadth = float(hand_breadth_mm)
    if not (0.2 * length <= breadth <= 0.8 * length):
        raise ValueError(f"hand_breadth_mm={breadth} is implausible for hand length {length} mm")

    ratios = BUCHHOLZ_RATIOS
    metacarpal = ratios[:, 0] * length
    bone = np.empty((5, 3))
    bone[0] = ratios[0, [0, 1, 3]] * length  # thumb: MC, P, D
    bone[1:] = ratios[1:, 1:] * length  # fingers: P, M, D

    carpal_x = length * (1.0 - float(np.sum(ratios[2])))
    step = MCP_SPAN_TO_BREADTH * breadth / 3.0
    mcp_y = np.array([1.0, 0.0, -1.0, -2.0]) * step
    cmc = np.zeros((4, 3))
    cmc[:, 0] = carpal_x
    cmc[:, 1] = FINGER_CMC_Y_TO_MCP_Y * mcp_y
    base = np.zeros((5, 3))
    dy = mcp_y - cmc[:, 1]
    base[1:, 0] = carpal_x + np.sqrt(metacarpal[1:] ** 2 - dy**2)
    base[1:, 1] = mcp_y
    base[0] = (
        THUMB_CMC_TO_L[0] * length,
        THUMB_CMC_Y_TO_BREADTH * breadth,
        THUMB_CMC_TO_L[2] * length,
    )

    fraction = np.array([LOCATOR_FRACTION[lc.role] for lc in LOCATORS])
    height = length * np.array(
        [
            (THUMB_LOCATOR_HEIGHT_TO_L if lc.digit == 0 else LOCATOR_HEIGHT_TO_L)[lc.role]
            for lc in LOCATORS
        ]
    )

    dorsum = np.array([carpal_x + 0.5 * metacarpal[2], 0.0, DORSUM_HEIGHT_TO_L * length])
    return HandShape(
        hand_length_mm=length,
        hand_breadth_mm=breadth,
        base_mm=base,
        bone_mm=bone,
        thumb_rest_rad=np.radians(np.array(THUMB_REST_DEG)),
        finger_cmc_mm=cmc,
        locator_fraction=fraction,
        locator_height_mm=height,
        dorsum_mm=dorsum,
    )
