"""Fiber-to-hub registration (paper Algorithm 1): kernels, tunnel tables, per-frame tracking.

Kernels (``kernels.py``): :func:`discrete_curvature`, :func:`kabsch`,
:func:`upsample`. Tables (``tables.py``): :class:`TunnelTable` and its
quantised binary layout, :func:`build_tunnel_tables`. One frame
(``register.py``): :func:`register_fiber`. Over time (``tracker.py``):
:class:`FiberRegistrar`. In the gratings' own domain (``gratings.py``, not
in the pipeline yet): :func:`register_gratings`; the whole fiber in the hub
frame from it and the known tunnel (``hub_shape.py``): :func:`fiber_in_hub`,
over time :class:`GratingRegistrar`. See README.md.
"""

from fiberhand.registration.gratings import (
    END_MARGIN_MM,
    MIN_GRATINGS,
    GratingRegistration,
    register_gratings,
    tunnel_bishop,
    tunnel_points_and_range,
)
from fiberhand.registration.hub_shape import HubShape, failed_hub_shape, fiber_in_hub
from fiberhand.registration.kernels import (
    curvature_match_cost,
    discrete_curvature,
    kabsch,
    relative_minima,
    upsample,
    upsampling_matrix,
)
from fiberhand.registration.register import RegistrationResult, register_fiber
from fiberhand.registration.tables import (
    CURVATURE_FRAC_BITS,
    HEADER_SIZE,
    LAYOUT_VERSION,
    MAGIC,
    POINT_FRAC_BITS,
    ROTATION_FRAC_BITS,
    Alignment,
    TunnelTable,
    build_tunnel_table,
    build_tunnel_tables,
    table_size_bytes,
)
from fiberhand.registration.tracker import (
    MAX_SLIDE_MM_PER_FRAME,
    RESET_GAP_S,
    FiberRegistrar,
    GratingRegistrar,
    RegistrarCounters,
    default_window_half_width,
)

__all__ = [
    "CURVATURE_FRAC_BITS", "END_MARGIN_MM", "HEADER_SIZE", "LAYOUT_VERSION", "MAGIC",
    "MAX_SLIDE_MM_PER_FRAME", "MIN_GRATINGS", "POINT_FRAC_BITS", "RESET_GAP_S",
    "ROTATION_FRAC_BITS", "Alignment", "FiberRegistrar", "GratingRegistrar", "GratingRegistration",
    "HubShape", "RegistrarCounters", "RegistrationResult", "TunnelTable", "build_tunnel_table",
    "build_tunnel_tables", "curvature_match_cost", "default_window_half_width",
    "discrete_curvature", "failed_hub_shape", "fiber_in_hub", "kabsch", "register_fiber",
    "register_gratings", "relative_minima", "table_size_bytes", "tunnel_bishop",
    "tunnel_points_and_range", "upsample", "upsampling_matrix"
]
