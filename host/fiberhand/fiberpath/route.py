"""Where a glove fiber lies for a given hand pose: its centerline in the hub frame.

The fiber is fixed at the fingertip fixture with its distal grating on the
distal locator, runs proximally over the digit through the fabric loops (the
intermediate and, for fingers, proximal locators), enters the hub tunnel,
follows the tunnel to the ulnar outlet and leaves along the outlet direction.
It is free to slide, so its sampled index at the tunnel moves with flexion.

Between the fingertip fixture and the hub the fiber is a stiff rod held
only in position by the loops, so it takes the least-bending path: one cubic
spline (C2, chord-length parameter) through the loops, clamped along the
distal phalanx at the fixture (a straight run of :data:`DISTAL_RUN_MM`, so the
paper's distal direction d = (x_N - x_{N-5}) / |.| is exactly that axis) and
along the tunnel at the hub entrance. Where a flexed joint's knuckle would
poke through that path, the fiber wraps the knuckle instead: the knuckle
point (the joint centre raised along the mean dorsal axis of its two bones
by the mean height of the neighbouring loops) joins the spline's points.
Inside the hub the fiber follows the tunnel's own cubic interpolant, then a
straight run past the outlet. It is resampled at the fiber's spacing from
the distal grating backwards, so index n-1 is the distal grating and index
0 the proximal one.

This is geometry only; sensor error sources belong to the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from fiberhand.glove import FiberSpec, HubPlacement, TunnelSpec
from fiberhand.handmodel import DIGITS, LOCATOR_INDEX, N_PARAMETERS, HandPose

FloatArray = NDArray[np.float64]

#: Length of the straight run along the distal phalanx behind the distal
#: grating (mm): longer than the paper's 5-sample direction baseline.
DISTAL_RUN_MM = 6.0
#: Dense sampling step of the path before arc-length resampling (mm). The
#: chord of a 0.2 mm step on the tightest wrap (about 8 mm radius) is 0.6 um
#: off the arc; measured against 0.05 mm: points within 0.3 um.
DENSE_STEP_MM = 0.2


@dataclass(frozen=True)
class FiberRoute:
    """A fiber's centerline for one pose, in the hub frame.

    points_mm (n_points, 3): index 0 proximal, n_points-1 the distal grating.
    tunnel_start_mm: arc position (in fiber samples from index 0) of the
        tunnel's first point (its outlet end); registration's 1 mm start index
        should find round(tunnel_start_mm).
    complete: False when the fiber's sensed length ends inside the tunnel
        (the outlet end of the tunnel is not covered).
    """

    points_mm: FloatArray
    tunnel_start_mm: float
    complete: bool


def root_for_placement(placement: HubPlacement, theta: FloatArray | None = None) -> FloatArray:
    """Parameters whose root puts the palm where ``placement`` says, in the hub frame.

    The palm frame's pose in the hub frame is the inverse of the placement
    (p_palm = R p_hub + t). Wrist angles are kept (they are not observable);
    the root is chosen so the palm lands on the placement regardless.
    """
    th = np.zeros(N_PARAMETERS) if theta is None else np.array(theta, dtype=np.float64)
    wf, wd = th[26], th[27]
    palm_in_hub = placement.rotation.T
    wrist = _rot_y(wf) @ _rot_z(wd)
    root_rot = palm_in_hub @ wrist.T
    th[0:3] = Rotation.from_matrix(root_rot).as_euler("XYZ")
    th[3:6] = -placement.rotation.T @ placement.translation_mm
    return th


def route_fiber(pose: HandPose, digit: str, tunnel: TunnelSpec, fiber: FiberSpec) -> FiberRoute:
    """The fiber of ``digit`` for a posed hand (``pose`` computed in the hub frame)."""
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
    entrance_dir = _unit(tunnel_curve(s_tunnel[-1], 1))
    outlet_dir = -_unit(tunnel_curve(0.0, 1))

    # Walk from the distal grating towards the hub; tangents point proximally.
    run_end = distal - DISTAL_RUN_MM * axis
    loops, knuckles = _loops_and_knuckles(pose, digit)
    before_tunnel = np.vstack([
        _line(distal, run_end),
        _wrapped_spline(run_end, -axis, loops, knuckles, entrance, -entrance_dir)[1:],
    ])
    inside = tunnel_curve(np.arange(s_tunnel[-1], 0.0, -DENSE_STEP_MM))[1:]
    outlet = tunnel_pts[0]
    beyond = outlet + np.outer(np.arange(0.0, fiber.length_mm + 1.0, DENSE_STEP_MM), outlet_dir)
    dense = np.vstack([before_tunnel, inside, beyond])

    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    from_distal = np.arange(fiber.n_points) * fiber.spacing_mm
    samples = np.column_stack([np.interp(from_distal, arc, dense[:, k]) for k in range(3)])
    points = samples[::-1].copy()
    # Arc position of the outlet from the distal grating, then in index units.
    outlet_arc = _arc_length(before_tunnel) + _arc_length(
        np.vstack([before_tunnel[-1:], inside, beyond[:1]])
    )
    tunnel_start = (fiber.length_mm - outlet_arc) / fiber.spacing_mm
    return FiberRoute(points, float(tunnel_start), bool(tunnel_start >= 0.0))


def _arc_length(points: FloatArray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def _unit(v: FloatArray) -> FloatArray:
    return np.asarray(v / np.linalg.norm(v))


def _line(a: FloatArray, b: FloatArray) -> FloatArray:
    n = max(int(np.ceil(np.linalg.norm(b - a) / DENSE_STEP_MM)), 1)
    return np.asarray(a + np.outer(np.linspace(0.0, 1.0, n + 1), b - a))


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
        normal = _unit(below + dorsal[seg])
        knuckles.append((k, pose.segment_origin[d, seg] + h * normal, normal))
    return locators[1:], knuckles


def _height_above_bone(pose: HandPose, d: int, seg: int, point: FloatArray) -> float:
    """Distance of a locator from its bone's axis (the segment's x axis through its origin)."""
    origin, x = pose.segment_origin[d, seg], pose.segment_rotation[d, seg, :, 0]
    v = point - origin
    return float(np.linalg.norm(v - (v @ x) * x))


def _wrapped_spline(
    a: FloatArray, ta: FloatArray, loops: list[FloatArray],
    knuckles: list[tuple[int, FloatArray, FloatArray]], b: FloatArray, tb: FloatArray,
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
        chord = np.linalg.norm(np.diff(knots, axis=0), axis=1)
        u = np.concatenate([[0.0], np.cumsum(chord)])
        spline = CubicSpline(u, knots, bc_type=((1, _unit(ta)), (1, _unit(tb))))
        n_dense = max(int(np.ceil(1.5 * u[-1] / DENSE_STEP_MM)), 2)
        dense = spline(np.linspace(0.0, u[-1], n_dense + 1))
        inside = {}
        for j, (_, k, normal) in enumerate(knuckles):
            closest = dense[np.argmin(np.linalg.norm(dense - k, axis=1))]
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


def _rot_y(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
