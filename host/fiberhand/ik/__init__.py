"""Per-frame inverse kinematics of the hand model on registered fibers, and hub self-calibration."""

from fiberhand.ik.residuals import DorsumTarget, IkWeights, nearest_on_polyline
from fiberhand.ik.solver import (
    IkResult,
    WorldTransform,
    build_residuals,
    dorsum_target,
    solve_frame,
    to_world,
)

__all__ = [
    "DorsumTarget",
    "IkResult",
    "IkWeights",
    "WorldTransform",
    "build_residuals",
    "dorsum_target",
    "nearest_on_polyline",
    "solve_frame",
    "to_world",
]
