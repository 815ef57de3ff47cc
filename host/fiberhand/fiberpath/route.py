"""Where a glove fiber lies for a given hand pose: its centerline in the hub frame.

The fiber is fixed at the fingertip fixture with its distal grating on the
distal locator, runs proximally over the digit through the fabric loops (the
intermediate and, for fingers, proximal locators), enters the hub tunnel,
follows the tunnel to the ulnar outlet and leaves along the outlet direction.
It is free to slide, so its sampled index at the tunnel moves with flexion.

The path is a C1 curve: a straight run along the distal phalanx axis (so the
paper's distal direction d = (x_N - x_{N-5}) / |.| is exactly that axis), cubic
Hermite blends between the loops with the bones' directions as tangents, the
tunnel's own cubic interpolant inside the hub, and a straight run past the
outlet. It is resampled at the fiber's spacing from the distal grating
backwards, so index n-1 is the distal grating and index 0 the proximal one.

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
#: Dense sampling step of the path before arc-length resampling (mm).
DENSE_STEP_MM = 0.05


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
    loops = [pose.locators[LOCATOR_INDEX[f"{digit}_intermediate"]]]
    loop_dirs = [pose.segment_rotation[d, 1, :, 0]]
    if digit != "thumb":
        loops.append(pose.locators[LOCATOR_INDEX[f"{digit}_proximal"]])
        loop_dirs.append(pose.segment_rotation[d, 0, :, 0])

    # Tunnel interpolant, parametrised by arc position from its outlet end.
    tunnel_pts = tunnel.points_mm
    s_tunnel = np.concatenate(
        [[0.0], np.cumsum(np.linalg.norm(np.diff(tunnel_pts, axis=0), axis=1))]
    )
    tunnel_curve = CubicSpline(s_tunnel, tunnel_pts)
    entrance = tunnel_pts[-1]
    entrance_dir = _unit(tunnel_curve(s_tunnel[-1], 1))
    outlet_dir = -_unit(tunnel_curve(0.0, 1))

    # Walk from the distal grating towards the proximal end; tangents point proximally.
    pieces = [_line(distal, distal - DISTAL_RUN_MM * axis)]
    here, here_dir = distal - DISTAL_RUN_MM * axis, -axis
    for p, u in zip(loops, loop_dirs, strict=True):
        pieces.append(_hermite(here, here_dir, p, -_unit(u)))
        here, here_dir = p, -_unit(u)
    pieces.append(_hermite(here, here_dir, entrance, -entrance_dir))
    before_tunnel = np.vstack(pieces)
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


def _hermite(a: FloatArray, ta: FloatArray, b: FloatArray, tb: FloatArray) -> FloatArray:
    """Cubic Hermite from a to b with unit tangents scaled by the chord (C1 joins)."""
    chord = float(np.linalg.norm(b - a))
    n = max(int(np.ceil(1.5 * chord / DENSE_STEP_MM)), 2)
    u = np.linspace(0.0, 1.0, n + 1)[:, None]
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    curve = h00 * a + h10 * chord * ta + h01 * b + h11 * chord * tb
    return np.asarray(curve[1:])


def _rot_y(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
