"""Fiber shape reconstruction: Bragg wavelengths -> curvature -> 3D shape, and the forward model.

See README.md in this folder for conventions and cost.
"""

from fiberhand.shape.bishop import integrate_bishop
from fiberhand.shape.curvature import (
    GratingCurvature,
    core_design_matrix,
    curvature_from_wavelengths,
    curvature_lsq_matrix,
    interpolation_matrix,
    spline_matrix,
    strain_from_wavelengths,
    wavelengths_from_curvature,
)
from fiberhand.shape.forward import CurveCurvature, curvature_from_curve, wavelengths_from_curve
from fiberhand.shape.reconstruct import (
    MAX_CONSECUTIVE_MISSING,
    MAX_MISSING_FRACTION,
    ShapeResult,
    missing_policy,
    reconstruct_shape,
)

__all__ = [
    "MAX_CONSECUTIVE_MISSING", "MAX_MISSING_FRACTION", "CurveCurvature", "GratingCurvature",
    "ShapeResult", "core_design_matrix", "curvature_from_curve", "curvature_from_wavelengths",
    "curvature_lsq_matrix", "integrate_bishop", "interpolation_matrix", "missing_policy",
    "reconstruct_shape", "spline_matrix", "strain_from_wavelengths", "wavelengths_from_curvature",
    "wavelengths_from_curve",
]
