"""The previous fiber route, kept to compare against: a spline through the loops.

Until the rod model (`route.py`) the fiber was one clamped cubic spline (C2,
chord-length parameter) through the fabric loops, from the straight distal
run at the fingertip fixture to the hub tunnel entrance; where a flexed
joint's knuckle poked through it, the knuckle point (the joint centre raised
along the mean dorsal axis of its two bones by the mean height of the
neighbouring loops) joined the spline's points. It bends tighter than the
tube can (fiberpath/README.md, "Before and after"). Tests and the bend-radius
study use it; the simulator does not.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from fiberhand.fiberpath._common import (
    DENSE_STEP_MM,
    DISTAL_RUN_MM,
    FiberRoute,
    FloatArray,
    arc_length,
    clamped_cubic,
    line,
    linspace,
    row_norms,
    unit,
)
from fiberhand.glove import FiberSpec, TunnelSpec
from fiberhand.handmodel import DIGITS, LOCATOR_INDEX, HandPose


def route_fiber_spline(
    pose: HandPose, digit: str, tunnel: TunnelSpec, fiber: FiberSpec
) -> FiberRoute:
    """The previous model's fiber of ``digit`` (``pose`` in the hub frame): a spline."""
    d = DIGITS.index(digit)
    distal = pose.locators[LOCATOR_INDEX[f"{digit}_distal"]]
    axis = pose.distal_axis[d]

    # Tunnel interpolant, parametrised by arc position from its outlet end.
    tunnel_pts = tunnel.points_mm
    s_tunnel = np.concatenate(
        [[0.0], np.cumsum(np.linalg.norm(np.diff(tunnel_pts, axis=0), axis=1))]
    )
    tunnel_curve = CubicSpline(s_tunnel, tunnel_pts)
    entrance = tunnel_pts[-1]
    entrance_dir = unit(tunnel_curve(s_tunnel[-1], 1))
    outlet_dir = -unit(tunnel_curve(0.0, 1))

    # Walk from the distal grating towards the hub; tangents point proximally.
    run_end = distal - DISTAL_RUN_MM * axis
    loops, knuckles = _loops_and_knuckles(pose, digit)
    before_tunnel = np.vstack(
        [
            line(distal, run_end),
            _wrapped_spline(run_end, -axis, loops, knuckles, entrance, -entrance_dir)[1:],
        ]
    )
    inside = tunnel_curve(np.arange(s_tunnel[-1], 0.0, -DENSE_STEP_MM))[1:]
    outlet = tunnel_pts[0]
    beyond = outlet + np.outer(np.arange(0.0, fiber.length_mm + 1.0, DENSE_STEP_MM), outlet_dir)
    dense = np.vstack([before_tunnel, inside, beyond])

    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    from_distal = np.arange(fiber.n_points) * fiber.spacing_mm
    samples = np.column_stack([np.interp(from_distal, arc, dense[:, k]) for k in range(3)])
    points = samples[::-1].copy()
    # Arc position of the outlet from the distal grating, then in index units.
    outlet_arc = arc_length(before_tunnel) + arc_length(
        np.vstack([before_tunnel[-1:], inside, beyond[:1]])
    )
    tunnel_start = (fiber.length_mm - outlet_arc) / fiber.spacing_mm
    return FiberRoute(points, float(tunnel_start), bool(tunnel_start >= 0.0))


def _loops_and_knuckles(
    pose: HandPose, digit: str
) -> tuple[list[FloatArray], list[tuple[int, FloatArray, FloatArray]]]:
    """The loop points distal to proximal, and each knuckle between them.

    A knuckle is (number of loops distal to it, point, outward normal): thumb
    IP and MCP, finger DIP, PIP and MCP. Its height is the mean height of the
    locators on the two bones that meet there (the palm side of an MCP uses
    the proximal locator's).
    """
    d = DIGITS.index(digit)
    roles = ["distal", "intermediate"] + ([] if digit == "thumb" else ["proximal"])
    locators = [pose.locators[LOCATOR_INDEX[f"{digit}_{r}"]] for r in roles]
    heights = [_height_above_bone(pose, d, 2 - k, p) for k, p in enumerate(locators)]
    dorsal = [pose.segment_rotation[d, s, :, 2] for s in range(3)] + [pose.palm_rotation[:, 2]]
    knuckles = []
    # Joint k (0 = most distal) sits at the origin of segment 2 - k, between
    # that segment and the one proximal to it (the palm below an MCP).
    for k in range(3 if digit != "thumb" else 2):
        seg = 2 - k
        h = 0.5 * (heights[k] + heights[min(k + 1, len(heights) - 1)])
        below = dorsal[seg - 1] if seg > 0 else dorsal[3]
        normal = unit(below + dorsal[seg])
        knuckles.append((k, pose.segment_origin[d, seg] + h * normal, normal))
    return locators[1:], knuckles


def _wrapped_spline(
    a: FloatArray,
    ta: FloatArray,
    loops: list[FloatArray],
    knuckles: list[tuple[int, FloatArray, FloatArray]],
    b: FloatArray,
    tb: FloatArray,
) -> FloatArray:
    """Clamped cubic spline a -> loops -> b that stays outside every knuckle.

    A knuckle the spline passes inside of (the closest curve point lies below
    it along its normal) becomes a point the curve goes through; repeated until
    none is violated (at most one pass per knuckle).
    """
    wrapped: dict[int, FloatArray] = {}  # knuckle -> the point the curve is lifted to
    for _ in range(len(knuckles) + 1):
        pts = [a]
        for i, loop in enumerate([*loops, b]):
            pts += [wrapped[j] for j, (n, _, _) in enumerate(knuckles) if n == i and j in wrapped]
            pts.append(loop)
        knots = np.vstack(pts)
        chord = row_norms(knots[1:] - knots[:-1])
        u = np.concatenate([[0.0], np.cumsum(chord)])
        n_dense = max(int(np.ceil(1.5 * u[-1] / DENSE_STEP_MM)), 2)
        dense = clamped_cubic(
            u, knots, unit(ta), unit(tb), linspace(0.0, float(u[-1]), n_dense + 1)
        )
        inside = {}
        for j, (_, k, normal) in enumerate(knuckles):
            closest = dense[np.argmin(row_norms(dense - k))]
            depth = float((k - closest) @ normal)
            if j not in wrapped and depth > 0.0:
                # Lift the curve along the knuckle's normal where it crosses it;
                # keeping its side position (a fiber beside the crest is not
                # pulled onto it).
                inside[j] = closest + depth * normal
        if not inside:
            return np.asarray(dense)
        wrapped.update(inside)
    return np.asarray(dense)  # pragma: no cover - every knuckle wraps at most once


def _height_above_bone(pose: HandPose, d: int, seg: int, point: FloatArray) -> float:
    """Distance of a locator from its bone's axis (the segment's x axis through its origin)."""
    origin, x = pose.segment_origin[d, seg], pose.segment_rotation[d, seg, :, 0]
    v = point - origin
    return float(np.linalg.norm(v - (v @ x) * x))
