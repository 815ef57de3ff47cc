"""Where each glove fiber lies for a hand pose (geometry shared by tests, simulator and demo)."""

from fiberhand.fiberpath._common import FiberRoute
from fiberhand.fiberpath.bend import bend_radius_stats, circumradius_mm
from fiberhand.fiberpath.route import (
    RouteModel,
    root_for_placement,
    route_fiber,
    route_fiber_rod,
)
from fiberhand.fiberpath.spline_route import route_fiber_spline

__all__ = [
    "FiberRoute",
    "RouteModel",
    "bend_radius_stats",
    "circumradius_mm",
    "root_for_placement",
    "route_fiber",
    "route_fiber_rod",
    "route_fiber_spline",
]
