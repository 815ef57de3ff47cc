"""Where a glove fiber lies for a given hand pose: its centerline in the hub frame.

The fiber is fixed at the fingertip fixture with its distal grating on the
distal locator, runs proximally over the digit through the fabric loops (the
intermediate and, for fingers, proximal locators), enters the hub tunnel,
follows the tunnel to the ulnar outlet and leaves along the outlet direction.
It is free to slide, so its sampled index at the tunnel moves with flexion.

`route_fiber` is the elastic rod (`route_fiber_rod`), or with
``model="spline"`` the clamped cubic spline through the loops, lifted over
the knuckles (`spline_route.route_fiber_spline`). Both start with a
straight run of :data:`DISTAL_RUN_MM` along the distal phalanx at the
fixture, so the paper's distal direction d = (x_N - x_{N-5}) / |.| is
exactly that axis. `route_fiber_rod` models the fiber's nitinol tube as an elastic rod
(`rod.py`): clamped along that run and along the tunnel inside the hub,
sliding freely through the fabric loops (each a spring beyond its play) and
into the tunnel (its free length is part of the solve), lying over the
dorsal skin (`digit_skin`: each bone a tapered capsule of the locator
heights, whose round ends are the knuckles over a flexed joint) which it
cannot enter, and on into the hub's bore, where the 0.4 mm tube tilts in the
1.0 mm bore (wall points along the tunnel's centerline hold it within the
play) until it is clamped on the centerline :data:`BORE_LENGTH_MM` inside;
a cubic spline through its nodes is the centerline. Both then
follow the tunnel's own cubic interpolant inside the hub and a straight run
past the outlet, and are resampled at the fiber's spacing from the distal
grating backwards, so index n-1 is the distal grating and index 0 the
proximal one.

The model, its constants and sources, and how it compares with the spline
it replaced (`spline_route.py`): README.md in this folder. This is geometry
and mechanics only; sensor error sources belong to the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from fiberhand.fiberpath._common import (
    DENSE_STEP_MM,
    DISTAL_RUN_MM,
    FiberRoute,
    FloatArray,
    arc_length,
    clamped_cubic,
    line,
    linspace,
    norm,
    row_norms,
    unit,
)
from fiberhand.fiberpath.rod import (
    RodProblem,
    RodSolution,
    Skin,
    displaced_loops,
    initial_nodes,
    solve_rod,
)
from fiberhand.fiberpath.spline_route import (
    _loops_and_knuckles,
    _wrapped_spline,
    route_fiber_spline,
)
from fiberhand.glove import HUB_BORE_LENGTH_MM, FiberSpec, HubPlacement, TunnelSpec
from fiberhand.handmodel import DIGITS, LOCATOR_INDEX, N_PARAMETERS, HandPose

#: How the simulated fiber lies: the elastic rod (the world) or the spline through
#: the rest loops (the estimators' own model; README.md).
RouteModel = Literal["rod", "spline"]
#: Target segment length of the rod solve (mm); README.md: its agreement
#: with a fine solve.
ROD_SEGMENT_MM = 2.5
#: Largest skin depth of a warm start's nodes (mm) above which the solve starts
#: cold (from the spline) instead: a numerical guard, not a physical value.
WARM_DEPTH_MM = 0.05
#: Length of the metacarpal's dorsal skin proximal of a finger MCP (mm): far
#: enough to reach the hub tunnel entrances.
METACARPAL_SKIN_MM = 40.0
#: How far the rod continues into the hub's bore (mm), the default of
#: `route_fiber_rod`'s ``bore_mm``: the hub's bore (`glove.HUB_BORE_LENGTH_MM`),
#: clamped there along the tunnel, in between the rod's curve held within the
#: bore's play (`rod.BORE_PLAY_MM`) of the centerline by the wall: README.md,
#: "The bore". ``bore_mm=0`` clamps the rod rigidly at the entrance along the
#: tunnel (the world before glove 1.1.3, bit-identical to it).
BORE_LENGTH_MM = HUB_BORE_LENGTH_MM
#: Spacing of the bore's wall points along the centerline (mm): finer than the
#: rod's segments, so the polyline cannot pass between two of them.
BORE_WALL_STEP_MM = 1.0
#: The fabric loops of a finger (index False) and of the thumb (True), distal first.
LOOP_ROLES: tuple[tuple[str, ...], tuple[str, ...]] = (
    ("intermediate", "proximal"),
    ("intermediate",),
)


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


def route_fiber(
    pose: HandPose,
    digit: str,
    tunnel: TunnelSpec,
    fiber: FiberSpec,
    previous: FiberRoute | None = None,
    *,
    model: RouteModel = "rod",
    bore_mm: float = BORE_LENGTH_MM,
) -> FiberRoute:
    """The fiber of ``digit`` for a posed hand (``pose`` computed in the hub frame).

    ``model="rod"`` (the simulated world): the elastic rod, `route_fiber_rod`
    (``bore_mm`` into the hub's bore); ``previous`` is this digit's route at
    the previous frame, its warm start.
    ``"spline"``: the spline through the rest loops (`route_fiber_spline`,
    ``previous`` unused), the world in which the IK's and the loop-marker
    estimators' model (the fiber passes through the loop locators) holds
    exactly: what their tests use as an oracle.
    """
    if model == "spline":
        return route_fiber_spline(pose, digit, tunnel, fiber)
    if model != "rod":
        raise ValueError(f"route model {model!r}: expected 'rod' or 'spline'")
    return route_fiber_rod(pose, digit, tunnel, fiber, previous, bore_mm=bore_mm)


def route_fiber_rod(
    pose: HandPose,
    digit: str,
    tunnel: TunnelSpec,
    fiber: FiberSpec,
    previous: FiberRoute | None = None,
    *,
    bore_mm: float = BORE_LENGTH_MM,
) -> FiberRoute:
    """The fiber of ``digit`` as an elastic rod (``pose`` computed in the hub frame).

    ``previous``: this digit's route for a nearby pose (the previous frame),
    whose rod (its ends moved onto this pose's clamps) starts the solve
    unless one of its nodes starts inside the skin (deeper than
    :data:`WARM_DEPTH_MM`); otherwise, or when the warm solve does not
    converge, the solve starts from the spline through the loops. The
    result's ``loops_mm`` are the loops' centres after the rod pushed them
    (`rod.displaced_loops`). The rod runs ``bore_mm`` into the hub's bore
    and is clamped there along the tunnel's centerline; inside the bore its
    nodes keep within the bore's play of the centerline (the wall points,
    `rod.RodProblem.walls`), so the tube tilts at the mouth instead of
    leaving it along the tunnel (default :data:`BORE_LENGTH_MM`; ``bore_mm=0``
    clamps it rigidly at the entrance, about 1.6x cheaper: README.md).
    Past the rod's end the fiber follows the tunnel's interpolant. Cost: one
    rod solve (about 45 free nodes, O(nodes) work per Levenberg-Marquardt
    iteration) and the resampling;
    over the ROM protocol on this 2-core machine with another job on it
    (load about 1.6) about 1.6 ms warm from the previous 60 Hz frame
    (median 0.8) and 3.7 ms cold (README.md); no state between calls.
    """
    d = DIGITS.index(digit)
    distal = pose.locators[LOCATOR_INDEX[f"{digit}_distal"]]
    axis = pose.distal_axis[d]
    tun = _tunnel_path(tunnel)

    # Walk from the distal grating towards the hub; tangents point proximally.
    run_end = distal - DISTAL_RUN_MM * axis
    bore = tun.bore(bore_mm)
    problem = rod_problem(
        pose, digit, run_end, -axis, bore.clamp, bore.clamp_dir, walls=bore.walls,
        entrance=tun.entrance,
    )
    # The node count follows the pose alone (not the start), so warm and cold solves agree.
    chord = arc_length(np.vstack([problem.start, problem.loops, problem.end]))
    n_seg = max(int(np.ceil(chord / ROD_SEGMENT_MM)), 4)
    start_nodes = None
    if previous is not None and previous.rod_nodes_mm is not None:
        # The previous rod, with its ends moved onto this pose's clamps; only when no node
        # starts inside the skin (one the bones moved onto could otherwise be pushed out on
        # the wrong side of the skin's slab pieces and settle there).
        warm = initial_nodes(problem, n_seg, _moved_ends(previous.rod_nodes_mm, problem))
        if problem.skin.max_depth(warm) <= WARM_DEPTH_MM:
            start_nodes = warm
    rod = None if start_nodes is None else solve_rod(problem, n_seg, start_nodes)
    if rod is None or not rod.converged:
        # Cold, also when a warm start from a pose too far away stalled (a tracking
        # glitch in a recorded motion jumps a joint 35 deg in one frame).
        guide = spline_guide(pose, digit, problem, tun.entrance, -tun.entrance_dir, bore.centre)
        rod = solve_rod(problem, n_seg, initial_nodes(problem, n_seg, guide))
    run, curve = line(distal, run_end), _rod_curve(rod, -axis, bore.clamp_dir)[1:]
    tail, tail_steps = tun.tail(fiber.length_mm, bore_mm)
    dense = np.vstack([run, curve, tail])
    n_before = run.shape[0] + curve.shape[0]  # dense points before the tunnel
    head = dense[: n_before + 1]  # up to the tunnel's first dense point
    steps = np.concatenate([row_norms(head[1:] - head[:-1]), tail_steps])
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    from_distal = np.arange(fiber.n_points) * fiber.spacing_mm
    points = np.empty((fiber.n_points, 3))
    for k in range(3):  # index 0 is proximal
        points[:, k] = np.interp(from_distal, arc, dense[:, k])[::-1]
    # Arc position of the outlet from the distal grating, then in index units.
    outlet_arc = arc[n_before - 1] + bore.inside_arc_mm
    tunnel_start = (fiber.length_mm - outlet_arc) / fiber.spacing_mm
    roles = LOOP_ROLES[digit == "thumb"]
    loops = dict(zip(roles, displaced_loops(problem, rod.nodes), strict=True))
    return FiberRoute(
        points, float(tunnel_start), bool(tunnel_start >= 0.0), rod.converged, rod.nodes, loops
    )


@dataclass(frozen=True)
class _Bore:
    """The rod's end ``depth_mm`` inside the tunnel, and the tunnel beyond it."""

    clamp: FloatArray  # the centerline point at the depth: the rod's end
    clamp_dir: FloatArray  # unit, the tunnel's tangent there, pointing into the hub
    walls: FloatArray  # (k, 3) centerline points from the entrance to the clamp (excluded)
    centre: FloatArray  # dense centerline points from the entrance to the clamp (both included)
    inside: FloatArray  # dense points from the clamp (excluded) to the outlet (excluded)
    inside_arc_mm: float  # dense arc length from the clamp to the outlet


@dataclass(frozen=True)
class _TunnelPath:
    entrance: FloatArray
    entrance_dir: FloatArray  # unit, pointing out of the tunnel towards the digit
    outlet: FloatArray
    outlet_dir: FloatArray  # unit, pointing out of the outlet
    inside: FloatArray  # dense points from the entrance (excluded) to the outlet (excluded)
    inside_arc_mm: float  # dense arc length from the entrance to the outlet
    curve: CubicSpline  # the tunnel's interpolant, arc parameter from the outlet
    length_mm: float  # its parameter at the entrance
    _tails: dict[tuple[float, float], tuple[FloatArray, FloatArray]] = field(
        default_factory=dict, compare=False
    )
    _bores: dict[float, _Bore] = field(default_factory=dict, compare=False)

    def bore(self, depth_mm: float) -> _Bore:
        """The rod's clamp ``depth_mm`` (of the interpolant's parameter) inside the entrance,
        the wall points before it and the tunnel past it (cached per depth)."""
        hit = self._bores.get(depth_mm)
        if hit is not None:
            return hit
        if depth_mm <= 0.0:
            hit = _Bore(
                self.entrance, -self.entrance_dir, np.zeros((0, 3)), self.entrance[None],
                self.inside, self.inside_arc_mm,
            )
        else:
            if depth_mm > self.length_mm - 1.0:
                raise ValueError(f"bore depth {depth_mm} mm: the tunnel is {self.length_mm:.1f} mm")
            s_clamp = self.length_mm - depth_mm
            clamp = np.asarray(self.curve(s_clamp))
            k = max(int(np.ceil(depth_mm / BORE_WALL_STEP_MM)), 1)
            walls = np.asarray(self.curve(self.length_mm - linspace(0.0, depth_mm, k + 1)[:-1]))
            centre = np.asarray(self.curve(np.append(
                np.arange(self.length_mm, s_clamp, -DENSE_STEP_MM), s_clamp)))
            inside = np.asarray(self.curve(np.arange(s_clamp, 0.0, -DENSE_STEP_MM)))[1:]
            hit = _Bore(
                clamp, -unit(np.asarray(self.curve(s_clamp, 1))), walls, centre, inside,
                arc_length(np.vstack([clamp[None], inside, self.outlet[None]])),
            )
        self._bores[depth_mm] = hit
        return hit

    def tail(self, fiber_length_mm: float, bore_mm: float = 0.0) -> tuple[FloatArray, FloatArray]:
        """Dense points from the rod's end ``bore_mm`` inside the entrance (excluded) through
        the tunnel and a straight run of ``fiber_length_mm`` past the outlet, and their step
        lengths: the same for every pose, so built once (the lengths cost more than the rest
        of the resampling)."""
        hit = self._tails.get((fiber_length_mm, bore_mm))
        if hit is None:
            run = np.arange(0.0, fiber_length_mm + 1.0, DENSE_STEP_MM)
            inside = self.bore(bore_mm).inside
            points = np.vstack([inside, self.outlet + np.outer(run, self.outlet_dir)])
            hit = (points, row_norms(points[1:] - points[:-1]))
            self._tails[(fiber_length_mm, bore_mm)] = hit
        return hit


_TUNNEL_CACHE: dict[bytes, _TunnelPath] = {}


def _tunnel_path(tunnel: TunnelSpec) -> _TunnelPath:
    """The tunnel's cubic interpolant, sampled densely (cached by the tunnel's points)."""
    key = tunnel.points_mm.tobytes()
    hit = _TUNNEL_CACHE.get(key)
    if hit is not None:
        return hit
    pts = tunnel.points_mm
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    curve = CubicSpline(s, pts)
    inside = curve(np.arange(s[-1], 0.0, -DENSE_STEP_MM))[1:]
    path = _TunnelPath(
        entrance=pts[-1].copy(),
        entrance_dir=unit(curve(s[-1], 1)),
        outlet=pts[0].copy(),
        outlet_dir=-unit(curve(0.0, 1)),
        inside=inside,
        inside_arc_mm=arc_length(np.vstack([pts[-1:], inside, pts[:1]])),
        curve=curve,
        length_mm=float(s[-1]),
    )
    if len(_TUNNEL_CACHE) >= 64:
        _TUNNEL_CACHE.clear()
    _TUNNEL_CACHE[key] = path
    return path


def _moved_ends(nodes: FloatArray, problem: RodProblem) -> FloatArray:
    """A previous rod's nodes with its end displacements blended linearly onto the new clamps."""
    w = linspace(1.0, 0.0, nodes.shape[0])[:, None]
    moved = nodes + w * (problem.start - nodes[0]) + (1.0 - w) * (problem.end - nodes[-1])
    return np.asarray(moved)


def _rod_curve(rod: RodSolution, start_dir: FloatArray, end_dir: FloatArray) -> FloatArray:
    """Dense points of the C2 cubic through the rod's nodes (arc parameter, clamped tangents)."""
    n = rod.nodes.shape[0] - 1
    n_dense = max(int(np.ceil(rod.length_mm / DENSE_STEP_MM)), 2)
    return clamped_cubic(
        linspace(0.0, rod.length_mm, n + 1),
        rod.nodes,
        start_dir,
        end_dir,
        linspace(0.0, rod.length_mm, n_dense + 1),
    )


def rod_problem(
    pose: HandPose,
    digit: str,
    start: FloatArray,
    start_dir: FloatArray,
    end: FloatArray,
    end_dir: FloatArray,
    walls: FloatArray | None = None,
    entrance: FloatArray | None = None,
) -> RodProblem:
    """The rod problem of ``digit`` between two clamps.

    Loops: the intermediate and (fingers) proximal locators of ``pose``.
    Walls: the bore's centerline points (`RodProblem.walls`; none by
    default). Skin: `digit_skin`, ending at ``entrance`` (default ``end``:
    the clamp at the tunnel's entrance).
    """
    roles = LOOP_ROLES[digit == "thumb"]
    loops = np.array([pose.locators[LOCATOR_INDEX[f"{digit}_{r}"]] for r in roles])
    skin = digit_skin(pose, digit, start, end if entrance is None else entrance)
    return RodProblem(
        start=start,
        start_dir=unit(start_dir),
        end=end,
        end_dir=unit(end_dir),
        loops=loops,
        skin=skin,
        walls=np.zeros((0, 3)) if walls is None else walls,
    )


def spline_guide(
    pose: HandPose,
    digit: str,
    problem: RodProblem,
    entrance: FloatArray | None = None,
    entrance_dir: FloatArray | None = None,
    bore: FloatArray | None = None,
) -> FloatArray:
    """A cold start: the spline the rod replaced (`spline_route`), over loops and knuckles.

    To the problem's end clamp, or (``entrance``, its inward ``entrance_dir``
    and ``bore``, the centerline from the entrance to the clamp) to the
    tunnel's entrance and on along the bore.
    """
    _, knuckles = _loops_and_knuckles(pose, digit)
    end = problem.end if entrance is None else entrance
    end_dir = problem.end_dir if entrance_dir is None else entrance_dir
    guide = _wrapped_spline(
        problem.start,
        problem.start_dir,
        list(problem.loops),
        knuckles,
        end,
        end_dir,
    )
    if bore is None or bore.shape[0] < 2:
        return guide
    return np.vstack([guide, bore[1:]])


def digit_skin(
    pose: HandPose,
    digit: str,
    run_end: FloatArray | None = None,
    entrance: FloatArray | None = None,
) -> Skin:
    """The dorsal skin of ``digit`` that the tube rests on (hub frame), from the pose's locators.

    Heights above each bone's axis (its dorsal z component, so a loop moved
    sideways keeps its height): at each locator, its own; at a joint, the
    joint's skin radius, the mean of the locators on its two bones (at an
    MCP, the proximal phalanx's; at the thumb MCP, its proximal phalanx's),
    linear in between and constant from the distal locator to the tip (from
    ``run_end``, the proximal end of the fixture's straight run, when given:
    the run lies on the skin). Each bone is a tapered capsule of those
    radii about its axis (`Skin`): over a flexed joint the two bones' round
    ends, of the joint's radius about the joint centre, are the knuckle the
    rod wraps. Proximal of the base joint (finger MCP, thumb MCP), the
    metacarpal's dorsal surface at the base joint's radius; with ``entrance``
    (the hub tunnel's entrance, where the rod is clamped) that surface ends
    at the entrance and descends linearly to it, so the skin is never above
    the hub that rests on it (the thumb's entrance lies over its metacarpal,
    below the MCP's radius: without this the clamp was inside the skin and
    every thumb solve failed).
    """
    d = DIGITS.index(digit)
    roles = ["distal", "intermediate"] + ([] if digit == "thumb" else ["proximal"])
    seg_of_role = [2, 1, 0]
    origin, rot = pose.segment_origin[d], pose.segment_rotation[d]
    # Each locator relative to its bone: its height (dorsal z) and its position along x.
    segs = seg_of_role[: len(roles)]
    rel = pose.locators[[LOCATOR_INDEX[f"{digit}_{r}"] for r in roles]] - origin[segs]
    heights = np.einsum("ij,ij->i", rel, rot[segs, :, 2]).tolist()
    # Bone lengths (joint to joint; distal to the tip) and each locator's fraction along its bone.
    length = [
        norm(origin[1] - origin[0]),
        norm(origin[2] - origin[1]),
        norm(pose.tips[d] - origin[2]),
    ]
    at = np.einsum("ij,ij->i", rel, rot[segs, :, 0]).tolist()
    if run_end is not None:
        at[0] = min(at[0], float((run_end - origin[2]) @ rot[2, :, 0]))
    if digit == "thumb":
        # Joints: IP (segment 2), MCP (segment 1); the metacarpal (segment 0) carries no loop.
        r_joint = [0.5 * (heights[0] + heights[1]), heights[1]]
    else:
        r_joint = [0.5 * (heights[0] + heights[1]), 0.5 * (heights[1] + heights[2]), heights[2]]
    # The distal and middle bones (thumb: distal and proximal) are alike for every digit.
    slabs = [
        (origin[2], rot[2], (0.0, length[2]), [0.0, at[0], length[2]],
         [r_joint[0], heights[0], heights[0]]),
        (origin[1], rot[1], (0.0, length[1]), [0.0, at[1], length[1]],
         [r_joint[1], heights[1], r_joint[0]]),
    ]
    if digit == "thumb":
        slabs.append(_base_slab(origin[0], rot[0], (0.0, length[0]), r_joint[1], entrance))
    else:
        slabs += [
            (origin[0], rot[0], (0.0, length[0]), [0.0, at[2], length[0]],
             [r_joint[2], heights[2], r_joint[1]]),
            _base_slab(origin[0], pose.palm_rotation, (-METACARPAL_SKIN_MM, 0.0), r_joint[2],
                       entrance),
        ]
    m = max(len(s[3]) for s in slabs)

    def padded(values: list[float]) -> list[float]:  # repeat the last value up to m
        return list(values) + [values[-1]] * (m - len(values))

    knots = np.array([padded(s[3]) for s in slabs], dtype=np.float64)
    # Pad repeated knots with distinct values so np.interp and the slopes stay defined.
    knots = knots + np.arange(m)[None, :] * 1e-9
    return Skin(
        slab_origin=np.array([s[0] for s in slabs]),
        slab_x=np.array([s[1][:, 0] for s in slabs]),
        slab_z=np.array([s[1][:, 2] for s in slabs]),
        slab_extent=np.array([s[2] for s in slabs]),
        slab_knots=knots,
        slab_height=np.array([padded(s[4]) for s in slabs], dtype=np.float64),
        cyl_centre=np.zeros((0, 3)),
        cyl_axis=np.zeros((0, 3)),
        cyl_x_prox=np.zeros((0, 3)),
        cyl_x_dist=np.zeros((0, 3)),
        cyl_radius=np.zeros(0),
    )


def _base_slab(
    origin: FloatArray,
    rot: FloatArray,
    extent: tuple[float, float],
    radius: float,
    entrance: FloatArray | None,
) -> tuple[FloatArray, FloatArray, tuple[float, float], list[float], list[float]]:
    """The metacarpal's slab (distal end at the base joint), ended at the tunnel entrance.

    From the entrance's position along the bone (when inside ``extent``)
    to the base joint; its radius rises linearly from the entrance's own
    distance from the bone's axis (when below ``radius``) to ``radius``.
    """
    a0, a1 = extent
    h0 = radius
    if entrance is not None:
        a_e = float((entrance - origin) @ rot[:, 0])
        z_e = norm(entrance - origin - a_e * rot[:, 0])
        if a0 < a_e < a1:
            a0, h0 = a_e, min(radius, z_e)
    return origin, rot, (a0, a1), [a0, a1], [h0, radius]


def _rot_y(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
