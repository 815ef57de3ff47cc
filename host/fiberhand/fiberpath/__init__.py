"""Where each glove fiber lies for a hand pose (geometry shared by tests, simulator and demo)."""

from fiberhand.fiberpath.route import FiberRoute, root_for_placement, route_fiber

__all__ = ["FiberRoute", "root_for_placement", "route_fiber"]
