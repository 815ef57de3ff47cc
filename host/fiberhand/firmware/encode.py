"""The firmware's fixed-point encodings of host objects (firmware/ik, firmware/handmodel).

One place for the Q formats the firmware's inputs use, so the goldens, the
replay stream and (later) the calibration record agree:

- positions Q15.16 mm, rotations and unit vectors Q1.30;
- theta: angles Q3.28 rad, the root translation (entries 3..5) Q15.16 mm;
- wavelengths pm x 2^8.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from fiberhand.glove import HubPlacement
from fiberhand.handmodel import HandShape

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int32]

POS_BITS = 16
UNIT_BITS = 30
ANGLE_BITS = 28
WAVELENGTH_BITS = 8
_THETA_BITS = np.array([ANGLE_BITS] * 3 + [POS_BITS] * 3 + [ANGLE_BITS] * 22)


def quantize(values: object, bits: int) -> IntArray:
    """round(v 2^bits) as int32; raises ValueError when a value does not fit."""
    q = np.round(np.asarray(values, dtype=np.float64) * 2.0**bits)
    if not np.all(np.isfinite(q)) or np.any(np.abs(q) >= 2.0**31):
        raise ValueError(f"value out of range for a Q{31 - bits}.{bits} int32")
    return q.astype(np.int32)


def nominal_wavelengths_q8() -> IntArray:
    """Each grating's unstrained wavelength as the firmware holds it
    (firmware/generated kNominal, pm x 2^8): the wire's shifts are from these."""
    from fiberhand.glove import load_glove

    return quantize(load_glove().fiber.bragg_nominal_pm, WAVELENGTH_BITS)


def theta_raw(theta: object) -> IntArray:
    """theta (28,) in rad / mm -> the firmware's raw int32 (28,)."""
    th = np.asarray(theta, dtype=np.float64)
    return np.round(th * 2.0**_THETA_BITS).astype(np.int32)


def theta_value(raw: object) -> FloatArray:
    """The firmware's raw theta (..., 28) -> rad / mm."""
    return np.asarray(raw, dtype=np.float64) / 2.0**_THETA_BITS


def shape_bytes(shape: HandShape) -> bytes:
    """HandShapeQ in field order (firmware/handmodel/forward.hpp), little-endian i32."""
    return b"".join(a.astype("<i4").tobytes() for a in (
        quantize(shape.base_mm, POS_BITS), quantize(shape.bone_mm, POS_BITS),
        quantize(shape.thumb_rest_rotation, UNIT_BITS), quantize(shape.palm_centre_mm, POS_BITS),
        quantize(shape.dorsum_mm, POS_BITS), quantize(shape.locator_fraction, UNIT_BITS),
        quantize(shape.locator_height_mm, POS_BITS)))


def rounded_shape(shape: HandShape) -> HandShape:
    """The shape whose free parameters are exactly the firmware's rounded ones."""
    return dataclasses.replace(
        shape,
        base_mm=quantize(shape.base_mm, POS_BITS) / 2.0**POS_BITS,
        bone_mm=quantize(shape.bone_mm, POS_BITS) / 2.0**POS_BITS,
        dorsum_mm=quantize(shape.dorsum_mm, POS_BITS) / 2.0**POS_BITS,
        locator_fraction=quantize(shape.locator_fraction, UNIT_BITS) / 2.0**UNIT_BITS,
        locator_height_mm=quantize(shape.locator_height_mm, POS_BITS) / 2.0**POS_BITS)


def placement_bytes(placement: HubPlacement) -> bytes:
    """HubPlacementQ: i32 R[9] Q1.30 (row-major), i32 t[3] Q15.16."""
    return (quantize(placement.rotation, UNIT_BITS).astype("<i4").tobytes()
            + quantize(placement.translation_mm, POS_BITS).astype("<i4").tobytes())


def rounded_placement(placement: HubPlacement) -> HubPlacement:
    return dataclasses.replace(
        placement,
        rotation=quantize(placement.rotation, UNIT_BITS) / 2.0**UNIT_BITS,
        translation_mm=quantize(placement.translation_mm, POS_BITS) / 2.0**POS_BITS)
