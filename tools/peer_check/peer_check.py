"""Independent peer check of the hand model and the IK against Meta's Momentum (issue 3 §5).

Builds the hand model of ``fiberhand.handmodel`` as a Momentum character
(skeleton, parameter transform, limits) from the same `HandShape`, then checks:

1. forward kinematics: landmarks, locators and distal axes of random poses
   agree with `fiberhand.handmodel.forward`;
2. the objective: our IK cost and Momentum's error function, built from the
   same fibers, weights and dorsum target, agree at perturbed poses;
3. the solve: Momentum's Gauss-Newton solver, given the same targets as
   `fiberhand.ik.solve_frame`, reaches the same pose (fingertips within
   0.1 mm) on fibers routed from known poses;

and reports the per-frame solve time of both solvers in the same run.

Momentum has no point-to-spline term; it is imitated as the paper describes:
position constraints to the nearest fiber points, re-associated between
Momentum solves until the association stops moving ("position"). A second
variant ("line") puts two plane constraints through each nearest point,
normal to the fiber: the point-to-line model our solver linearises. Both
are checked and timed.

Run ``make peer-check`` (it builds build/peer-venv with pymomentum-core).
Optional, never part of ``make test``. pymomentum is imported inside `main`
so the file lints and imports without it.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import platform
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from fiberhand.fiberpath import root_for_placement, route_fiber
from fiberhand.glove import Glove, load_glove
from fiberhand.handmodel import (
    DIGITS,
    LANDMARKS,
    LOCATOR_INDEX,
    LOCATORS,
    LOWER_LIMITS,
    N_PARAMETERS,
    PARAMETER_INDEX,
    PARAMETER_NAMES,
    UPPER_LIMITS,
    HandShape,
    forward,
    neutral_pose,
    scale_hand,
)
from fiberhand.handmodel.tables import DIGIT_PARAMETER_START, WRIST_DEV_INDEX, WRIST_FLEX_INDEX
from fiberhand.ik import DorsumTarget, IkWeights, build_residuals, dorsum_target, solve_frame
from fiberhand.ik.residuals import DISTAL_DIRECTION_SAMPLES
from fiberhand.ik.solver import free_parameters
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int32]

#: The Momentum character is built in centimetres, the unit the paper's IK
#: weights were tuned in, so our weights carry over unchanged.
CM_PER_MM = 0.1
#: Momentum's LimitErrorFunction multiplies the squared excess by 10
#: (measured: an excess of 0.9 rad costs 8.1 at weight 1); its position,
#: axis, orientation and plane terms are plain squared residuals.
MOMENTUM_LIMIT_SCALE = 10.0

FK_TOLERANCE_MM = 1e-3  # Momentum computes in float32 (~1e-4 mm seen at 500 mm)
AXIS_TOLERANCE_DEG = 1e-3
COST_RTOL = 1e-3  # float32 residuals
TIP_TOLERANCE_MM = 0.1  # issue 3 §5
DIGIT_ANGLES = slice(DIGIT_PARAMETER_START, DIGIT_PARAMETER_START + 20)
# Joint-parameter layout of a Momentum joint: (tx, ty, tz, rx, ry, rz, scale).
_TX, _RX, _RY, _RZ, _PER_JOINT = 0, 3, 4, 5, 7


@dataclass(frozen=True)
class MomentumHand:
    """The hand model as a Momentum character, and where our outputs sit on it.

    One joint per revolute degree of freedom (zero-length links where two
    rotations share a centre): a Momentum joint rotates Rz Ry Rx, and our
    chain needs Rx Ry Rz at the root and flexion-then-abduction at the base
    joints, which one joint cannot express.
    """

    character: Any
    landmark_parent: IntArray  # (21,) joint of each landmark
    landmark_offset_cm: NDArray[np.float32]  # (21, 3) in that joint's frame
    locator_parent: IntArray  # (14,)
    locator_offset_cm: NDArray[np.float32]  # (14, 3)
    distal_joint: IntArray  # (5,) distal phalanx joint of each digit (its x axis is the bone)
    palm_joint: int


def build_momentum_hand(geometry: Any, shape: HandShape) -> MomentumHand:
    """The Momentum character of ``shape``; model parameters are our theta (rad, mm)."""
    joints: list[Any] = []
    identity = np.array([0.0, 0.0, 0.0, 1.0], dtype=np.float32)

    def add(name: str, parent: int, offset_mm: Sequence[float] | FloatArray,
            pre_rotation_xyzw: NDArray[np.float32] = identity) -> int:
        offset_cm = (CM_PER_MM * np.asarray(offset_mm, dtype=np.float64)).astype(np.float32)
        joints.append(geometry.Joint(name, parent, pre_rotation_xyzw, offset_cm))
        return len(joints) - 1

    drive: list[tuple[int, int, int, float]] = []  # (model param, joint, joint dof, scale)
    root = add("root", -1, (0.0, 0.0, 0.0))
    root_ry = add("root_ry", root, (0.0, 0.0, 0.0))
    root_rz = add("root_rz", root_ry, (0.0, 0.0, 0.0))
    wrist_flex = add("wrist_flex", root_rz, (0.0, 0.0, 0.0))
    palm = add("palm", wrist_flex, (0.0, 0.0, 0.0))
    drive += [(0, root, _RX, 1.0), (1, root_ry, _RY, 1.0), (2, root_rz, _RZ, 1.0)]
    drive += [(3 + k, root, _TX + k, CM_PER_MM) for k in range(3)]  # theta in mm, joint in cm
    drive += [(WRIST_FLEX_INDEX, wrist_flex, _RY, 1.0), (WRIST_DEV_INDEX, palm, _RZ, 1.0)]

    chain = np.zeros((5, 4), dtype=np.int32)  # base joint, segment 1, segment 2, tip
    segment = np.zeros((5, 3), dtype=np.int32)
    for d, digit in enumerate(DIGITS):
        pre = Rotation.from_matrix(shape.base_rotation[d]).as_quat().astype(np.float32)  # xyzw
        bone = shape.bone_mm[d]
        flex = add(f"{digit}_base_flex", palm, shape.base_mm[d], pre)
        seg0 = add(f"{digit}_segment0", flex, (0.0, 0.0, 0.0))
        seg1 = add(f"{digit}_segment1", seg0, (bone[0], 0.0, 0.0))
        seg2 = add(f"{digit}_segment2", seg1, (bone[1], 0.0, 0.0))
        tip = add(f"{digit}_tip", seg2, (bone[2], 0.0, 0.0))
        first = DIGIT_PARAMETER_START + 4 * d
        drive += [(first, flex, _RY, 1.0), (first + 1, seg0, _RZ, 1.0)]
        drive += [(first + 2, seg1, _RY, 1.0), (first + 3, seg2, _RY, 1.0)]
        chain[d] = (flex, seg1, seg2, tip)
        segment[d] = (seg0, seg1, seg2)

    skeleton = geometry.Skeleton(joints)
    transform = np.zeros((_PER_JOINT * len(joints), N_PARAMETERS), dtype=np.float32)
    for param, joint, dof, scale in drive:
        transform[_PER_JOINT * joint + dof, param] = scale
    parameter_transform = geometry.ParameterTransform(list(PARAMETER_NAMES), skeleton, transform)
    limits = [
        geometry.ParameterLimit.create_minmax(i, float(LOWER_LIMITS[i]), float(UPPER_LIMITS[i]))
        for i in range(N_PARAMETERS)
        if np.isfinite(LOWER_LIMITS[i])
    ]
    character = geometry.Character("fiberhand", skeleton, parameter_transform)
    character = character.with_parameter_limits(limits)

    lm_parent, lm_offset = [], []
    for lm in LANDMARKS:
        if lm.digit < 0:  # wrist (root) or palm centre (palm body)
            lm_parent.append(root if lm.segment < 0 else palm)
            lm_offset.append(np.zeros(3) if lm.segment < 0 else shape.palm_centre_mm)
        else:  # segment s of a digit landmark is its chain point (0 = base joint .. 3 = tip)
            lm_parent.append(int(chain[lm.digit, lm.segment]))
            lm_offset.append(np.zeros(3))
    lc_parent, lc_offset = [], []
    for i, lc in enumerate(LOCATORS):
        lc_parent.append(int(segment[lc.digit, lc.segment]))
        length = shape.bone_mm[lc.digit, lc.segment]
        lc_offset.append((shape.locator_fraction[i] * length, 0.0, shape.locator_height_mm[i]))
    return MomentumHand(
        character=character,
        landmark_parent=np.array(lm_parent, dtype=np.int32),
        landmark_offset_cm=(CM_PER_MM * np.array(lm_offset)).astype(np.float32),
        locator_parent=np.array(lc_parent, dtype=np.int32),
        locator_offset_cm=(CM_PER_MM * np.array(lc_offset)).astype(np.float32),
        distal_joint=segment[:, 2].copy(),
        palm_joint=palm,
    )


def momentum_forward(
    geometry: Any, hand: MomentumHand, theta: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Landmarks (21, 3) and locators (14, 3) in mm and distal axes (5, 3), by Momentum's FK."""
    params = theta.astype(np.float32)
    parents = np.concatenate([hand.landmark_parent, hand.locator_parent])
    offsets = np.concatenate([hand.landmark_offset_cm, hand.locator_offset_cm])
    points = np.asarray(
        geometry.model_parameters_to_positions(hand.character, params, parents, offsets),
        dtype=np.float64,
    ) / CM_PER_MM
    state = np.asarray(geometry.model_parameters_to_skeleton_state(hand.character, params))
    axes = Rotation.from_quat(state[hand.distal_joint, 3:7]).as_matrix()[:, :, 0]
    n_lm = len(LANDMARKS)
    return points[:n_lm], points[n_lm:], axes


def nearest_on_polyline(points: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Nearest point to ``y`` on the polyline ``points`` (n, 3) and the unit tangent of its
    segment. O(n); written apart from `fiberhand.ik.nearest_on_polyline` on purpose."""
    a, seg = points[:-1], np.diff(points, axis=0)
    u = np.clip(np.einsum("ij,ij->i", y - a, seg) / np.einsum("ij,ij->i", seg, seg), 0.0, 1.0)
    q = a + u[:, None] * seg
    i = int(np.argmin(np.sum((q - y) ** 2, axis=1)))
    return np.asarray(q[i]), np.asarray(seg[i] / np.linalg.norm(seg[i]))


def distal_direction(fiber: FloatArray) -> FloatArray:
    """The paper's distal target direction d = unit(x_N - x_{N-5})."""
    d = fiber[-1] - fiber[-1 - DISTAL_DIRECTION_SAMPLES]
    return np.asarray(d / np.linalg.norm(d))


@dataclass(frozen=True)
class MomentumSolve:
    theta: FloatArray
    associations: int  # Momentum solves run (one per point-to-spline re-association)
    solver_s: float  # time inside Momentum's solver calls
    total_s: float  # the whole frame, association and Python overhead included
    converged: bool  # the association settled before the bound


@dataclass(frozen=True)
class MomentumOptions:
    """How the Momentum side is run.

    spline: "position" (the paper's imitation: a position constraint to the
    nearest fiber point) or "line" (two plane constraints through it, normal
    to the fiber: point-to-line, the model our solver linearises).
    """

    spline: str = "position"
    inner_iterations: int = 10  # Gauss-Newton iterations per Momentum solve
    regularization: float = 1e-4  # added to J^T J's diagonal (Momentum's default 0.05 is slower)
    max_associations: int = 60
    association_tol_mm: float = 1e-4  # stop when no nearest point moved more than this


class MomentumIk:
    """Our IK problem posed with Momentum's error functions and solved by its Gauss-Newton.

    Terms and weights follow `fiberhand.ik.residuals` (no previous-frame term:
    the frames here are independent). The wrist angles are disabled, as in
    our solver. Cost per frame: ``associations`` Momentum solves plus one
    Momentum FK and a nearest-point search over the five fibers after each.
    """

    def __init__(
        self, solver2: Any, hand: MomentumHand, weights: IkWeights, dorsum: DorsumTarget,
        dorsum_point_mm: FloatArray, options: MomentumOptions,
    ) -> None:
        ch = hand.character
        self.hand = hand
        self.options = options
        self.distal = solver2.PositionErrorFunction(ch, weight=weights.distal_position)
        self.axis = solver2.FixedAxisDiffErrorFunction(ch, weight=weights.distal_axis)
        if options.spline == "position":
            self.spline = solver2.PositionErrorFunction(ch, weight=weights.spline)
        else:
            self.spline = solver2.PlaneErrorFunction(ch, weight=weights.spline)
        scale2 = weights.dorsum_position_scale**2  # our residual is 0.01 * (p - target) in cm
        orientation = solver2.OrientationErrorFunction(ch, weight=weights.dorsum_orientation)
        orientation.add_constraint(_quat(dorsum.rotation), hand.palm_joint)
        position = solver2.PositionErrorFunction(ch, weight=weights.dorsum_position * scale2)
        plane = solver2.PlaneErrorFunction(ch, weight=weights.dorsum_plane * scale2)
        offset = _f32(CM_PER_MM * dorsum_point_mm)
        target = _f32(CM_PER_MM * dorsum.position_mm)
        n = _f32(dorsum.plane_normal)
        position.add_constraint(hand.palm_joint, target=target, offset=offset)
        plane.add_constraint(offset, n, float(n @ target), hand.palm_joint)
        limits = solver2.LimitErrorFunction(ch, weight=weights.limits / MOMENTUM_LIMIT_SCALE)
        self.function = solver2.SkeletonSolverFunction(
            ch, [self.distal, self.axis, self.spline, orientation, position, plane, limits]
        )
        gn = solver2.GaussNewtonSolverOptions()
        gn.max_iterations = options.inner_iterations
        gn.min_iterations = 1
        gn.regularization = options.regularization
        gn.do_line_search = True
        self.solver = solver2.GaussNewtonSolver(self.function, gn)
        self.solver.set_enabled_parameters(free_parameters({d: True for d in DIGITS}))
        # Point-to-spline locators: intermediate of all digits, proximal of the fingers.
        self.spline_rows = [(i, lc.digit) for i, lc in enumerate(LOCATORS) if lc.role != "distal"]
        self.distal_rows = [LOCATOR_INDEX[f"{digit}_distal"] for digit in DIGITS]

    def set_fibers(self, fibers: Mapping[str, FloatArray]) -> None:
        """Distal position and axis targets of every digit."""
        self.distal.clear_constraints()
        self.axis.clear_constraints()
        for d, digit in enumerate(DIGITS):
            k = self.distal_rows[d]
            self.distal.add_constraint(
                int(self.hand.locator_parent[k]), target=_f32(CM_PER_MM * fibers[digit][-1]),
                offset=self.hand.locator_offset_cm[k],
            )
            self.axis.add_constraint(
                _f32([1.0, 0.0, 0.0]), _f32(distal_direction(fibers[digit])),
                int(self.hand.distal_joint[d]),
            )

    def associate(
        self, geometry: Any, theta: FloatArray, fibers: Mapping[str, FloatArray]
    ) -> FloatArray:
        """Point-to-spline constraints to the nearest fiber points at ``theta``; returns them."""
        _, locators, _ = momentum_forward(geometry, self.hand, theta)
        nearest = [nearest_on_polyline(fibers[DIGITS[d]], locators[i]) for i, d in self.spline_rows]
        targets = np.array([q for q, _ in nearest])
        rows = [i for i, _ in self.spline_rows]
        parent, offset = self.hand.locator_parent[rows], self.hand.locator_offset_cm[rows]
        self.spline.clear_constraints()
        if self.options.spline == "position":
            self.spline.add_constraints(parent, target=_f32(CM_PER_MM * targets), offset=offset)
            return targets
        normals = np.array([_normals(t) for _, t in nearest]).reshape(-1, 3)  # 2 per locator
        d = np.einsum("ij,ij->i", normals, np.repeat(CM_PER_MM * targets, 2, axis=0))
        self.spline.add_constraints(
            _f32(normals), _f32(d), np.repeat(parent, 2), offset=np.repeat(offset, 2, axis=0)
        )
        return targets

    def solve(
        self, geometry: Any, fibers: Mapping[str, FloatArray], initial: FloatArray
    ) -> MomentumSolve:
        start = time.perf_counter()
        self.set_fibers(fibers)
        theta = initial.copy()
        targets = self.associate(geometry, theta, fibers)
        solver_s, done, settled = 0.0, 0, False
        while done < self.options.max_associations:
            done += 1
            t0 = time.perf_counter()
            theta = np.asarray(self.solver.solve(theta.astype(np.float32)), dtype=np.float64)
            solver_s += time.perf_counter() - t0
            new_targets = self.associate(geometry, theta, fibers)
            moved = float(np.max(np.linalg.norm(new_targets - targets, axis=1)))
            targets = new_targets
            if moved < self.options.association_tol_mm:
                settled = True
                break
        return MomentumSolve(theta, done, solver_s, time.perf_counter() - start, settled)


def _normals(tangent: FloatArray) -> FloatArray:
    """Two unit vectors (2, 3) normal to ``tangent`` and to each other."""
    helper = np.eye(3)[int(np.argmin(np.abs(tangent)))]
    n1 = np.cross(tangent, helper)
    n1 /= np.linalg.norm(n1)
    return np.array([n1, np.cross(tangent, n1)])


def _f32(x: Any) -> NDArray[np.float32]:
    return np.asarray(x, dtype=np.float32)


def _quat(rotation: FloatArray) -> NDArray[np.float32]:
    return Rotation.from_matrix(rotation).as_quat().astype(np.float32)  # (x, y, z, w)


def random_pose(rng: np.random.Generator, placement_root: bool, glove: Glove) -> FloatArray:
    """Digit angles uniform within limits; root either the hub placement's (as the IK
    tests) or random (rotations in ±pi, translations in ±300 mm) with random wrist angles."""
    theta = np.zeros(N_PARAMETERS)
    theta[DIGIT_ANGLES] = rng.uniform(LOWER_LIMITS[DIGIT_ANGLES], UPPER_LIMITS[DIGIT_ANGLES])
    if placement_root:
        return root_for_placement(glove.hub.placement, theta)
    theta[0:3] = rng.uniform(-np.pi, np.pi, 3)
    theta[3:6] = rng.uniform(-300.0, 300.0, 3)
    wrist = [WRIST_FLEX_INDEX, WRIST_DEV_INDEX]
    theta[wrist] = rng.uniform(LOWER_LIMITS[wrist], UPPER_LIMITS[wrist])
    return theta


def fibers_for(shape: HandShape, glove: Glove, theta: FloatArray) -> dict[str, FloatArray]:
    pose = forward(shape, theta)
    return {d: route_fiber(pose, d, glove.tunnel(d), glove.fiber).points_mm for d in DIGITS}


@dataclass
class FrameStats:
    """Per-frame figures of one solver over the IK frames."""

    total_s: list[float] = field(default_factory=list)
    solver_s: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    converged: list[bool] = field(default_factory=list)
    tip_vs_truth_mm: list[FloatArray] = field(default_factory=list)  # (5,) per frame
    tip_vs_ours_mm: list[FloatArray] = field(default_factory=list)


def fk_agreement(geometry: Any, hand: MomentumHand, shape: HandShape, glove: Glove,
                 rng: np.random.Generator, n_poses: int) -> tuple[float, float]:
    """Max landmark/locator distance (mm) and distal-axis angle (deg) between the two FKs."""
    worst_mm, worst_deg = 0.0, 0.0
    for _ in range(n_poses):
        theta = random_pose(rng, placement_root=False, glove=glove)
        ours = forward(shape, theta)
        lm, lc, axes = momentum_forward(geometry, hand, theta)
        worst_mm = max(worst_mm, float(np.max(np.linalg.norm(lm - ours.landmarks, axis=1))),
                       float(np.max(np.linalg.norm(lc - ours.locators, axis=1))))
        cos = np.clip(np.einsum("ij,ij->i", axes, ours.distal_axis), -1.0, 1.0)
        worst_deg = max(worst_deg, float(np.degrees(np.max(np.arccos(cos)))))
    return worst_mm, worst_deg


def objective_agreement(geometry: Any, ik: MomentumIk, shape: HandShape, glove: Glove,
                        dorsum: DorsumTarget, weights: IkWeights, rng: np.random.Generator,
                        n_poses: int) -> float:
    """Max relative difference of our IK cost and Momentum's error off the solution.

    Poses are perturbed from the truth (as test_ik's Jacobian test) with one
    joint limit active, so every term contributes. ``ik`` must use position
    constraints for the spline term: at the association point both costs are
    then |locator - nearest fiber point|^2.
    """
    free = free_parameters({d: True for d in DIGITS})
    worst = 0.0
    for _ in range(n_poses):
        truth = random_pose(rng, placement_root=True, glove=glove)
        fibers = fibers_for(shape, glove, truth)
        theta = truth + rng.normal(0.0, 0.05, N_PARAMETERS)
        theta[[WRIST_FLEX_INDEX, WRIST_DEV_INDEX]] = 0.0
        cmc = PARAMETER_INDEX["thumb_cmc_flex"]
        theta[cmc] = UPPER_LIMITS[cmc] + 0.05
        r, _ = build_residuals(shape, theta, fibers, dorsum, None, free, weights).stacked()
        ik.set_fibers(fibers)
        ik.associate(geometry, theta, fibers)
        theirs = float(ik.function.get_error(theta.astype(np.float32)))
        worst = max(worst, abs(theirs - float(r @ r)) / float(r @ r))
    return worst


def main(argv: Sequence[str] | None = None) -> int:
    defaults = MomentumOptions()
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--fk-poses", type=int, default=2000)
    parser.add_argument("--frames", type=int, default=200, help="IK frames (as test_ik)")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--ours-iterations", type=int, default=30, help="as test_ik")
    parser.add_argument("--inner-iterations", type=int, default=defaults.inner_iterations,
                        help="Momentum Gauss-Newton iterations per association")
    parser.add_argument("--regularization", type=float, default=defaults.regularization)
    parser.add_argument("--max-associations", type=int, default=defaults.max_associations)
    parser.add_argument("--association-tol-mm", type=float, default=defaults.association_tol_mm)
    args = parser.parse_args(argv)
    try:
        import pymomentum.geometry as geometry
        import pymomentum.solver2 as solver2
    except ImportError as exc:
        print(f"peer-check: pymomentum is not importable ({exc}); run `make peer-check`, "
              "which builds build/peer-venv", file=sys.stderr)
        return 2

    glove = load_glove()
    placement = glove.hub.placement
    shape = scale_hand(placement.reference_hand_length_mm, placement.reference_hand_breadth_mm)
    hand = build_momentum_hand(geometry, shape)
    weights = IkWeights()
    dorsum = dorsum_target(shape, placement)
    rng = np.random.default_rng(args.seed)
    variants = {
        spline: MomentumIk(
            solver2, hand, weights, dorsum, shape.dorsum_mm,
            MomentumOptions(spline, args.inner_iterations, args.regularization,
                            args.max_associations, args.association_tol_mm),
        )
        for spline in ("position", "line")
    }

    fk_mm, axis_deg = fk_agreement(geometry, hand, shape, glove, rng, args.fk_poses)
    cost_rel = objective_agreement(
        geometry, variants["position"], shape, glove, dorsum, weights, rng, 20
    )

    # The solve, every frame by every solver in turn, timed in the same run.
    stats = {name: FrameStats() for name in ("ours", *variants)}
    for _ in range(args.frames):
        truth = random_pose(rng, placement_root=True, glove=glove)
        fibers = fibers_for(shape, glove, truth)
        tips_true = forward(shape, truth).tips
        t0 = time.perf_counter()
        ours = solve_frame(shape, fibers, placement=placement, iterations=args.ours_iterations)
        elapsed = time.perf_counter() - t0
        tips_ours = forward(shape, ours.theta).tips
        thetas = {"ours": (ours.theta, elapsed, elapsed, ours.iterations, ours.converged)}
        for name, ik in variants.items():
            m = ik.solve(geometry, fibers, neutral_pose())
            thetas[name] = (m.theta, m.total_s, m.solver_s, m.associations, m.converged)
        for name, (theta, total_s, solver_s, its, converged) in thetas.items():
            tips = forward(shape, theta).tips
            st = stats[name]
            st.total_s.append(total_s)
            st.solver_s.append(solver_s)
            st.iterations.append(its)
            st.converged.append(converged)
            st.tip_vs_truth_mm.append(np.linalg.norm(tips - tips_true, axis=1))
            st.tip_vs_ours_mm.append(np.linalg.norm(tips - tips_ours, axis=1))

    checks = [
        ("FK landmarks + locators, max (mm)", fk_mm, FK_TOLERANCE_MM),
        ("FK distal axes, max angle (deg)", axis_deg, AXIS_TOLERANCE_DEG),
        ("IK objective, max relative difference", cost_rel, COST_RTOL),
    ]
    for name in variants:
        diff = float(np.max(stats[name].tip_vs_ours_mm))
        checks.append((f"fingertips, Momentum ({name}) vs ours, max (mm)", diff, TIP_TOLERANCE_MM))

    version = importlib.metadata.version("pymomentum-core")
    print(f"\npeer check against Momentum: pymomentum-core {version}, "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    print(f"hand L = {shape.hand_length_mm:.0f} mm; {args.fk_poses} FK poses, "
          f"{args.frames} IK frames from neutral, seed {args.seed}\n")
    w = 52
    print(f"{'check':<{w}}{'value':>10}{'limit':>9}  result")
    failed = 0
    for name, value, limit in checks:
        ok = bool(value <= limit)
        failed += not ok
        print(f"{name:<{w}}{value:>10.2e}{limit:>9.0e}  {'ok' if ok else 'FAIL'}")

    columns = ["ours", *(f"M.{n}" for n in variants)]
    print(f"\n{'per frame (M. = Momentum, spline term as)':<{w}}"
          + "".join(f"{c:>13}" for c in columns))
    rows: list[tuple[str, str, Any]] = [
        ("fingertip vs ours, max (mm)", "tip_vs_ours_mm", np.max),
        ("fingertip vs ours, mean (mm)", "tip_vs_ours_mm", np.mean),
        ("fingertip vs truth, max (mm)", "tip_vs_truth_mm", np.max),
        ("solve time, median (ms)", "total_s", np.median),
        ("solve time, mean (ms)", "total_s", np.mean),
        ("solve time, max (ms)", "total_s", np.max),
        ("  of which in Momentum's solver, median (ms)", "solver_s", np.median),
        ("iterations / Momentum solves, median", "iterations", np.median),
        ("iterations / Momentum solves, max", "iterations", np.max),
        ("frames converged (of all)", "converged", np.sum),
    ]
    for label, attr, fn in rows:
        scale = 1e3 if attr.endswith("_s") else 1.0
        cells = []
        for name in stats:
            if attr == "solver_s" and name == "ours":
                cells.append(f"{'-':>13}")
                continue
            value = scale * float(fn(np.asarray(getattr(stats[name], attr))))
            fmt = ".3g" if attr.endswith("mm") else ".0f" if attr == "converged" else ".2f"
            cells.append(f"{value:>13{fmt}}")
        print(f"{label:<{w}}" + "".join(cells))
    print(f"(ours: Gauss-Newton iterations, bound {args.ours_iterations}; Momentum: solves of "
          f"at most {args.inner_iterations} Gauss-Newton iterations each, bound "
          f"{args.max_associations}; converged = association moved < "
          f"{args.association_tol_mm:g} mm)")
    if failed:
        print(f"\npeer-check: {failed} check(s) failed", file=sys.stderr)
        return 1
    print("\npeer-check: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
