"""The scaled kinematic hand model: parameter/landmark/locator tables, shape, FK, Jacobians.

Right hand only (left gloves mirror at the boundary, y -> -y). Hand frame =
palm frame at rest: origin at the wrist joint centre, x distal, y radial, z
dorsal; millimetres and radians. See README.md in this folder.
"""

from fiberhand.handmodel.kinematics import (
    MIRROR,
    HandJacobians,
    HandPose,
    forward,
    forward_and_jacobians,
    jacobians,
    mirror_points,
    mirror_rotation,
    point_jacobians,
    root_rotation,
)
from fiberhand.handmodel.shape import (
    ANSUR2_BREADTH_TO_LENGTH,
    BUCHHOLZ_RATIOS,
    HandShape,
    scale_hand,
)
from fiberhand.handmodel.tables import (
    DIGITS,
    FINGERS,
    LANDMARK_INDEX,
    LANDMARK_NAMES,
    LANDMARKS,
    LOCATOR_INDEX,
    LOCATOR_NAMES,
    LOCATORS,
    LOWER_LIMITS,
    N_LANDMARKS,
    N_LOCATORS,
    N_PARAMETERS,
    OBSERVABLE,
    PARAMETER_INDEX,
    PARAMETER_NAMES,
    PARAMETERS,
    UPPER_LIMITS,
    Landmark,
    Locator,
    Parameter,
    clamp_to_limits,
    neutral_pose,
    within_limits,
)

__all__ = [
    "ANSUR2_BREADTH_TO_LENGTH", "BUCHHOLZ_RATIOS", "DIGITS", "FINGERS", "LANDMARKS",
    "LANDMARK_INDEX", "LANDMARK_NAMES", "LOCATORS", "LOCATOR_INDEX", "LOCATOR_NAMES",
    "LOWER_LIMITS", "MIRROR", "N_LANDMARKS", "N_LOCATORS", "N_PARAMETERS", "OBSERVABLE",
    "PARAMETERS", "PARAMETER_INDEX", "PARAMETER_NAMES", "UPPER_LIMITS", "HandJacobians",
    "HandPose", "HandShape", "Landmark", "Locator", "Parameter", "clamp_to_limits", "forward",
    "forward_and_jacobians", "jacobians", "mirror_points", "mirror_rotation", "neutral_pose",
    "point_jacobians", "root_rotation", "scale_hand", "within_limits",
]
