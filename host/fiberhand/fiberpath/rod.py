"""The fiber's tube as an elastic rod: minimum-energy shape with loops and skin contact.

The kernel of `route_fiber_rod` (no hand model here: points, directions and
surfaces in, a centerline out). A discretised Euler elastica:

    E = sum_i EI/2 kappa_i^2 ds                     bending (kappa_i: below)
      + sum_i EA/2 (|x_{i+1} - x_i| - ds)^2 / ds    axial (the tube does not stretch)
      + sum_j k_loop/2 (dist(loop_j, rod) - play)_+^2   fabric loops
      + sum_j k_wall/2 (s sp((dist(wall_j, rod) - play_b) / s))^2   the hub bore's wall
      + sum_i k_skin/2 depth_i^2 ds                 unilateral skin contact

with kappa_i = |x_{i-1} - 2 x_i + x_{i+1}| / ds^2, over the N - 1 free
nodes and the free length l = N ds. The ends are
clamped: node 0 and a ghost node ds behind it along the start direction
(the fingertip fixture), node N and a ghost ds past it along the end
direction (the hub tunnel). The length is free because the fiber slides
through the tunnel (its natural boundary condition: no axial force there).
The wall points are the bore's centerline sampled where the rod runs
inside the hub: each holds the nearest point of the rod's smooth curve (not
its node polyline, whose corners slide past the contact) within the bore's
radial play of the centerline (the tube tilts in its bore; a stiff spring
beyond the play, softplus-smoothed over s = 5 um, sp(t) = ln(1 + e^t)). The
node matrix carries the wall's exact curvature round the bore's axis, which
Gauss-Newton's J^T J misses (README.md, "The bore").

`solve_rod` is Levenberg-Marquardt on these residuals with the analytic
Jacobian (n = 3 (N - 1) + 1 unknowns; banded normal equations bordered by
the length); cost per iteration O(N), about 0.2 ms at N = 42 on a shared
2-core machine, nearly all numpy's per-call overhead (README.md, "Cost").
`solve_rod_reference` minimises the same energy with scipy's L-BFGS-B from
the analytic gradient, at any resolution: the oracle the fast solve is
checked against.

Skin: a union of pieces in the frames of the digit's bones. A bone is a
tapered capsule: the points nearer its axis segment than its radius profile
(piecewise linear along the bone), with round caps at its ends; over a
flexed joint the caps of the two bones (the joint's radius) make the
knuckle. A cylinder piece (radius about an axis, on a wedge) is also
supported. A node's depth is the largest depth over the pieces; the
capsules' depth is continuous and grows towards the bone's axis from every
side, so no step leaves the finger through its far side.

Physical constants and their sources: README.md in this folder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpbsv
from scipy.optimize import minimize

from fiberhand.fiberpath._common import arc_length, linspace, row_norms

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: Tube outer diameter (mm): the paper, "Each fiber is embedded in a nitinol
#: tube with 0.4 mm outer diameter".
TUBE_OD_MM = 0.40
#: Tube inner diameter (mm): assumed. The paper gives none; Johnson Matthey's
#: nitinol specification guidelines: commercial OD/ID 1.1-1.8, wall above
#: 10 % of the OD; the bore must pass the 125 um multicore fiber in its
#: coating (about 0.2 mm). 0.30 mm: OD/ID 1.33, wall 0.05 mm (12.5 %).
TUBE_ID_MM = 0.30
#: Young's modulus of superelastic nitinol, austenite (MPa): 75 GPa, inside
#: the datasheet range (SMA Inc. "NiTi properties": approx. 83 GPa; Fort
#: Wayne Metals NiTi #1: 41-75 GPa). The superelastic plateau (loading
#: plateau about 400-550 MPa, reached at about 0.6 % strain, i.e. below
#: about 30 mm radius) softens the tube further at tight bends; not modelled
#: (README.md, "Open").
NITINOL_E_MPA = 75_000.0
#: Fused silica (MPa) and the fiber's cladding diameter (mm): the fiber
#: slides inside the tube, so its stiffness adds (about 1 % of the tube's).
SILICA_E_MPA = 72_000.0
FIBER_DIAMETER_MM = 0.125


@lru_cache(maxsize=1)
def tube_bending_stiffness_n_mm2() -> float:
    """EI of the tube plus the loose fiber inside it (N mm^2): about 65."""
    tube = np.pi / 64.0 * (TUBE_OD_MM**4 - TUBE_ID_MM**4) * NITINOL_E_MPA
    fiber = np.pi / 64.0 * FIBER_DIAMETER_MM**4 * SILICA_E_MPA
    return float(tube + fiber)


@lru_cache(maxsize=1)
def tube_axial_stiffness_n() -> float:
    """EA of the tube (N): about 4100; the rod is practically inextensible."""
    return float(np.pi / 4.0 * (TUBE_OD_MM**2 - TUBE_ID_MM**2) * NITINOL_E_MPA)


#: Radial play of the tube in a fabric loop (mm): assumed loop opening 1 mm
#: (the hub's bores for the same tube, tools/glove_design/make_glove_v1.py)
#: around the 0.4 mm tube.
LOOP_PLAY_MM = 0.3
#: Stiffness of a fabric loop beyond its play (N/mm), derived (README.md):
#: glove fabric tension T = p r (Laplace) with p = 2.7 kPa (20 mmHg, the
#: lowest pressure of therapy gloves, Nasir et al. 2019) and r = 9 mm, a
#: tent of the fabric lifted at a 2.5 mm loop over about 10 mm:
#: k = 2 pi T / ln(10 / 2.5) = 0.11 N/mm.
LOOP_STIFFNESS_N_PER_MM = 0.11
#: Diameter of the hub's tunnel bores (mm): the glove design's "1 mm bores for
#: the 0.4 mm nitinol tube" (tools/glove_design/make_glove_v1.py, the outlet's
#: comment; its tunnels are kept 1.2 mm apart for it).
HUB_BORE_DIAMETER_MM = 1.0
#: Radial play of the tube's axis in a hub bore (mm): (bore - tube OD) / 2 = 0.3.
BORE_PLAY_MM = 0.5 * (HUB_BORE_DIAMETER_MM - TUBE_OD_MM)
#: Stiffness of the bore's wall beyond the play (N/mm per wall point), a
#: penalty (the printed hub is treated as rigid): a contact force of 2 N (a
#: bending moment EI kappa = 6.5 N mm at 0.1 1/mm over a lever of about 3 mm)
#: enters the wall by 2 um.
BORE_WALL_N_PER_MM = 1000.0
#: Smoothing length of the bore's wall (mm), numerical: the penalty acts on
#: softplus((d - play) / s) s, as the skin's, so the Gauss-Newton model sees the
#: wall a step before the rod reaches it (with a hard wall a solve could crawl
#: towards a wall point it was about to touch and stop short of it). A contact
#: of F rests at d - play = s ln(exp(F / (k s)) - 1): 23 um inside the play at
#: 0.05 N, 8 um inside at 1 N, 9 um beyond it at 10 N.
BORE_WALL_SMOOTHING_MM = 0.005
#: Skin contact penalty (N/mm^2, per mm of rod): stiff enough that a contact
#: load of 0.1 N/mm sinks 1 um; the dorsal skin over bone is treated as
#: rigid (README.md).
SKIN_STIFFNESS_N_PER_MM2 = 100.0
#: Smoothing length of the skin contact (mm), numerical: the penalty acts on
#: softplus(depth / s) s, so a node carries contact force from about 3 s
#: outside the skin; a loaded rod rests within about s of the surface.
SKIN_SMOOTHING_MM = 0.05
#: Signed depths below -SKIN_SMOOTHING_FLOOR smoothing lengths count as far outside.
SKIN_SMOOTHING_FLOOR = 20.0
#: The same for the bore's wall (numerical): 12 smoothing lengths inside the play the
#: softplus is 6e-6 s (a force of 3e-5 N), and its slope, what the Gauss-Newton model
#: sees of the wall, 6e-6; each wall point nearer the play costs a Newton search.
WALL_SMOOTHING_FLOOR = 12.0


_EYE3 = np.eye(3)
_EYE3.setflags(write=False)

#: Largest Levenberg-Marquardt damping at which a short step counts as convergence
#: (numerical): with more damping the step is short because it is damped.
LM_CONVERGED_LAMBDA = 1e-2


@dataclass(frozen=True)
class Skin:
    """The skin the rod may not enter, as pieces in bone frames (all arrays stacked).

    Slabs (bones; tapered capsules), k = 0..nb-1: origin (nb, 3), axis x
    (nb, 3) unit along the bone, dorsal z (nb, 3) unit (where the heights
    were measured; the depth is radial), extent [a0, a1] along x (nb, 2),
    radius profile: knots (nb, m) along x from a0 to a1 and heights (nb, m)
    (mm). With a the point's position along x clipped to the extent and q
    the axis point there, the depth is height(a) - |p - q|: inside the
    bone's round cross-section, and past its ends inside a sphere of the end
    radius.

    Cylinders (flexed joints), k = 0..nc-1: centre (nc, 3) on the flexion
    axis, axis (nc, 3), proximal bone x (nc, 3), distal bone x (nc, 3),
    radius (nc,). A point in the dorsal wedge ((p - c).x_prox >= 0 and
    (p - c).x_dist <= 0) is inside when nearer the axis than the radius.
    """

    slab_origin: FloatArray
    slab_x: FloatArray
    slab_z: FloatArray
    slab_extent: FloatArray
    slab_knots: FloatArray
    slab_height: FloatArray
    cyl_centre: FloatArray
    cyl_axis: FloatArray
    cyl_x_prox: FloatArray
    cyl_x_dist: FloatArray
    cyl_radius: FloatArray

    @staticmethod
    def empty() -> Skin:
        z3 = np.zeros((0, 3))
        return Skin(
            z3,
            z3,
            z3,
            np.zeros((0, 2)),
            np.zeros((0, 2)),
            np.zeros((0, 2)),
            z3,
            z3,
            z3,
            z3,
            np.zeros(0),
        )

    @cached_property
    def _profile_tables(self) -> tuple[FloatArray, FloatArray, FloatArray, IntArray]:
        """Raveled (nb m) knots, heights, the pieces' slopes (last column unused) and each
        slab's first entry: built once, as the depth is taken at every solver step."""
        kn, hk = self.slab_knots, self.slab_height
        slopes = np.zeros_like(kn)
        slopes[:, :-1] = (hk[:, 1:] - hk[:, :-1]) / (kn[:, 1:] - kn[:, :-1])
        first = np.arange(0, kn.size, kn.shape[1], dtype=np.intp)
        return kn.ravel(), hk.ravel(), slopes.ravel(), first

    def _slab_depths(self, p: FloatArray) -> tuple[FloatArray, ...]:
        """Each point's depth in each slab (n, nb), and what its gradient needs."""
        knots, heights, slopes, first = self._profile_tables
        m = self.slab_knots.shape[1]
        d = p[:, None, :] - self.slab_origin[None]
        a_raw = np.einsum("nkj,kj->nk", d, self.slab_x)
        a = np.minimum(np.maximum(a_raw, self.slab_extent[:, 0]), self.slab_extent[:, 1])
        # Piece of the profile, as an index into the raveled (nb, m) tables.
        if m > 2:
            piece = first + (a > self.slab_knots[:, 1])
        else:
            piece = np.tile(first, (p.shape[0], 1))
        for j in range(2, m - 1):
            piece += a > self.slab_knots[:, j]
        slope = slopes[piece]
        h = heights[piece] + slope * (a - knots[piece])
        perp = d - a[..., None] * self.slab_x[None]
        rho = np.sqrt(np.einsum("nkj,nkj->nk", perp, perp))
        return h - rho, a_raw, a, slope, perp, rho

    def max_depth(self, p: FloatArray) -> float:
        """``depth(p)[0].max()``: the largest depth of points p (n, 3), 0 outside; no gradient."""
        if self.cyl_centre.shape[0] or not self.slab_origin.shape[0]:
            return float(self.depth(p)[0].max())
        return max(0.0, float(self._slab_depths(p)[0].max()))

    def depth(self, p: FloatArray, floor: float = 0.0) -> tuple[FloatArray, FloatArray]:
        """Depth inside the skin (mm) of points p (n, 3), and its gradient (n, 3).

        Outside the skin the depth is negative (minus the distance, for the
        capsules) down to ``floor`` (default 0: outside is 0), below it ``floor``
        with a zero gradient.
        """
        n = p.shape[0]
        if self.slab_origin.shape[0]:
            depth, a_raw, a, slope, perp, rho = self._slab_depths(p)
            nb = depth.shape[1]
            k = np.argmax(depth, axis=1)
            at = np.arange(0, n * nb, nb) + k  # (row, k) in the raveled (n, nb) arrays
            dk = depth.ravel()[at]
            hit = dk > floor
            best = np.where(hit, dk, floor)
            slope = np.where(a_raw == a, slope, 0.0)  # no slope term on the caps
            g = slope.ravel()[at][:, None] * self.slab_x[k] - perp.reshape(-1, 3)[at] / np.maximum(
                rho.ravel()[at], 1e-12
            )[:, None]
            grad = np.where(hit[:, None], g, 0.0)
        else:
            best = np.full(n, floor)
            grad = np.zeros((n, 3))
        if self.cyl_centre.shape[0]:
            d = p[:, None, :] - self.cyl_centre[None]
            along = np.einsum("nkj,kj->nk", d, self.cyl_axis)
            perp = d - along[..., None] * self.cyl_axis[None]
            rho = np.linalg.norm(perp, axis=2)
            wedge = (np.einsum("nkj,kj->nk", d, self.cyl_x_prox) >= 0.0) & (
                np.einsum("nkj,kj->nk", d, self.cyl_x_dist) <= 0.0
            )
            depth = np.where(wedge, self.cyl_radius[None] - rho, -np.inf)
            k = np.argmax(depth, axis=1)
            rows = np.arange(n)
            dk = depth[rows, k]
            hit = dk > best
            best = np.where(hit, dk, best)
            g = -perp[rows, k] / np.maximum(rho[rows, k], 1e-12)[:, None]
            grad = np.where(hit[:, None], g, grad)
        return best, grad


@dataclass(frozen=True)
class RodProblem:
    """A rod clamped at ``start`` (leaving along ``start_dir``) and ``end`` (along ``end_dir``).

    loops (m, 3): loop centres the rod must pass through (within play, then
    a spring; the node polyline's nearest point); walls (k, 3): points of a
    bore's centerline the rod's smooth curve must pass within ``wall_play_mm``
    of (then a stiff spring, softplus-smoothed: the bore's wall); skin: the
    surface it may not enter. Stiffnesses default to the module's physical
    constants.
    """

    start: FloatArray
    start_dir: FloatArray
    end: FloatArray
    end_dir: FloatArray
    loops: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    skin: Skin = field(default_factory=Skin.empty)
    bending_n_mm2: float = field(default_factory=tube_bending_stiffness_n_mm2)
    axial_n: float = field(default_factory=tube_axial_stiffness_n)
    loop_play_mm: float = LOOP_PLAY_MM
    loop_n_per_mm: float = LOOP_STIFFNESS_N_PER_MM
    skin_n_per_mm2: float = SKIN_STIFFNESS_N_PER_MM2
    walls: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    wall_play_mm: float = BORE_PLAY_MM
    wall_n_per_mm: float = BORE_WALL_N_PER_MM
    # Softplus smoothing of the wall (mm, numerical; 0: the hard (dist - play)_+ of a loop).
    wall_smoothing_mm: float = BORE_WALL_SMOOTHING_MM


@dataclass(frozen=True)
class RodSolution:
    """nodes (N + 1, 3) from start to end, equally spaced by length / N; energy (N mm)."""

    nodes: FloatArray
    length_mm: float
    energy_n_mm: float
    iterations: int
    converged: bool


@lru_cache(maxsize=8)
def _second_difference(n: int) -> FloatArray:
    """x_{i-1} - 2 x_i + x_{i+1} at inner nodes 1..N-1 w.r.t. free nodes 1..N-1 (3 (N-1) square)."""
    d1 = np.zeros((n - 1, n - 1))
    idx = np.arange(n - 1)
    d1[idx, idx] = -2.0
    d1[idx[1:], idx[:-1]] = 1.0
    d1[idx[:-1], idx[1:]] = 1.0
    out: FloatArray = np.kron(d1, np.eye(3)).astype(np.float64)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def _bending_blocks(n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Node blocks on diagonals 0, 1, 2 of D^T D for the second difference (N >= 4), 3x3 each."""
    d0 = np.full(n - 1, 6.0)
    d0[[0, -1]] = 5.0
    out = tuple(d[:, None, None] * _EYE3 for d in (d0, np.full(n - 2, -4.0), np.full(n - 3, 1.0)))
    for block in out:
        block.setflags(write=False)
    return out[0], out[1], out[2]


@lru_cache(maxsize=64)
def _band_index(n: int, reach: int = 2) -> tuple[IntArray, IntArray]:
    """Where the node blocks' entries go in banded upper storage, ab[kd + i - j, j] = A[i, j].

    Blocks b0 (N - 1, 3, 3) on the node diagonal, b1 (N - 2, 3, 3), b2
    (N - 3, 3, 3) (and with ``reach`` 3, b3 (N - 4, 3, 3)) one, two (three)
    nodes above it, raveled and concatenated; ``pick`` selects the entries on
    or above the diagonal, ``target`` is where each goes in the raveled
    (kd + 1, 3 (N - 1)) storage, kd = 3 reach + 2 (8; 11 with the bore's wall,
    whose contacts couple four neighbouring nodes).
    """
    kd = 3 * reach + 2
    rows, cols = [], []
    for off in range(reach + 1):
        k, bi, bj = np.meshgrid(np.arange(n - 1 - off), np.arange(3), np.arange(3), indexing="ij")
        rows.append((3 * k + bi).ravel())
        cols.append((3 * (k + off) + bj).ravel())
    i, j = np.concatenate(rows), np.concatenate(cols)
    pick = np.flatnonzero(j >= i)
    target = (kd + i[pick] - j[pick]) * 3 * (n - 1) + j[pick]
    return target.astype(np.intp), pick.astype(np.intp)


#: Largest distance of the walls' curve (`_Rod._walls`) from the node polyline on a
#: segment, per unit of its end nodes' second differences: max over u of
#: u (1 - u) (2 - u) / 6 (and of u (1 - u) (1 + u) / 6), at u = 1 -+ 1/sqrt(3).
_CURVE_BULGE = 0.0642


@dataclass
class _State:
    """One evaluation of the residuals and what their Jacobian needs."""

    x: FloatArray  # (N + 1, 3) all nodes
    ds: float
    w_b: float
    r: FloatArray
    unit: FloatArray  # (N, 3) segment directions
    # Pulled loops: residual block, nearest segment, its parameter, d r / d q.
    loops: list[tuple[int, int, float, FloatArray]]
    depth: FloatArray  # (N - 1,) at the free nodes
    dgrad: FloatArray  # (N - 1, 3)
    w_c: float
    # Pulled wall points: residual block, first free node k0, d r / d x_k (m, 3, 3) and the
    # rows of their part of the node matrix (m, 2, 3) for free nodes k0 .. k0 + m - 1.
    walls: list[tuple[int, int, FloatArray, FloatArray]] = field(default_factory=list)


Vec3 = tuple[float, float, float]


def _curve_at(
    xi: list[float], xj: list[float], di: list[float], dj: list[float], u: float
) -> tuple[Vec3, Vec3, Vec3]:
    """The walls' curve at u on the segment from node xi to xj whose second differences are
    di, dj (`_Rod._walls`), and its first two u-derivatives (Python floats: 3-vectors cost
    more in numpy's per-call overhead than in arithmetic)."""
    uu = 1.0 - u
    a = -u * uu * (2.0 - u) / 6.0
    b = -u * uu * (1.0 + u) / 6.0
    da = -(2.0 - 6.0 * u + 3.0 * u * u) / 6.0
    db = -(1.0 - 3.0 * u * u) / 6.0
    q = (
        uu * xi[0] + u * xj[0] + a * di[0] + b * dj[0],
        uu * xi[1] + u * xj[1] + a * di[1] + b * dj[1],
        uu * xi[2] + u * xj[2] + a * di[2] + b * dj[2],
    )
    q1 = (
        xj[0] - xi[0] + da * di[0] + db * dj[0],
        xj[1] - xi[1] + da * di[1] + db * dj[1],
        xj[2] - xi[2] + da * di[2] + db * dj[2],
    )
    q2 = (uu * di[0] + u * dj[0], uu * di[1] + u * dj[1], uu * di[2] + u * dj[2])
    return q, q1, q2


#: Newton steps of the nearest point on the walls' curve: converged when the parameter moves
#: less than this (numerical; it converges quadratically, in 2-4 steps from the polyline's).
_CURVE_TOL = 1e-13


def _curve_nearest(
    x: list[list[float]], d2: list[list[float]], c: list[float], i: int, u: float
) -> tuple[float, int, Vec3, Vec3]:
    """The nearest point to c of the walls' curve through nodes x (second differences d2),
    by Newton from segment i at u.

    Returns its parameter, its segment, q - c and dq/du. The parameter runs on into
    a neighbouring segment past a node; it stops at the rod's ends.
    """
    n = len(x) - 1
    q, q1, q2 = _curve_at(x[i], x[i + 1], d2[i], d2[i + 1], u)
    for _ in range(30):
        dq = (q[0] - c[0], q[1] - c[1], q[2] - c[2])
        t1 = q1[0] * q1[0] + q1[1] * q1[1] + q1[2] * q1[2]
        fp = max(t1 + dq[0] * q2[0] + dq[1] * q2[1] + dq[2] * q2[2], 0.5 * t1)
        step = -(dq[0] * q1[0] + dq[1] * q1[1] + dq[2] * q1[2]) / fp
        if abs(step) < _CURVE_TOL:
            return u, i, dq, q1
        u_new = u + step
        if u_new < 0.0 and i > 0:
            i, u_new = i - 1, u_new + 1.0
        elif u_new > 1.0 and i < n - 1:
            i, u_new = i + 1, u_new - 1.0
        u_new = min(max(u_new, 0.0), 1.0)
        if u_new == u:  # held at the rod's end
            return u, i, dq, q1
        u = u_new
        q, q1, q2 = _curve_at(x[i], x[i + 1], d2[i], d2[i + 1], u)
    return u, i, (q[0] - c[0], q[1] - c[1], q[2] - c[2]), q1


class _Rod:
    """Residuals r(z), Jacobian and normal equations of one problem; z = (free nodes, length).

    Residual rows: bending 3 (N + 1) (end node a, inner nodes 1..N-1, end
    node b), axial N, loops then walls 3 (m + k), skin N - 1. Clamps: the
    curvature at an end node is that of the rod continued by its reflection
    across the clamp's line (the second-order clamp condition),
    2 (I - t t^T)(x_1 - x_0) / ds^2, with half weight (trapezoid rule).

    A loop holds the node polyline's nearest point; a wall point the nearest
    point of the rod's smooth curve (`_walls`): the polyline's corners, which
    slide past a contact as the rod slides through the bore's mouth, would
    make the wall's distance jump by up to the chord's sagitta (ds^2 kappa / 8,
    tens of um at the mouth, tens of N at the wall's stiffness) and
    Levenberg-Marquardt crawl along the slide (README.md, "The bore").
    """

    def __init__(self, problem: RodProblem, n_segments: int, length0: float) -> None:
        self.p = problem
        self.n = n_segments
        # Axial weight from the starting segment length: a penalty weight, held fixed.
        self.w_axial = float(np.sqrt(problem.axial_n / (length0 / n_segments)))
        self.w_loop = float(np.sqrt(problem.loop_n_per_mm))
        self.w_wall = float(np.sqrt(problem.wall_n_per_mm))
        # Loops then wall points: their residual blocks in this order.
        self.n_loops = problem.loops.shape[0]
        self.n_centres = self.n_loops + problem.walls.shape[0]
        # A wall contact couples four neighbouring nodes: the banded matrix reaches further.
        self.reach = 3 if problem.walls.shape[0] else 2
        self.wall_reach_mm = (
            float(np.sqrt(np.max(np.sum((problem.walls - problem.end) ** 2, axis=1))))
            if problem.walls.shape[0] else 0.0
        )
        ta, tb = problem.start_dir, problem.end_dir
        self.perp_a = np.sqrt(2.0) * (_EYE3 - ta[:, None] * ta[None, :])
        self.perp_b = np.sqrt(2.0) * (_EYE3 - tb[:, None] * tb[None, :])
        # The clamps' blocks of J^T J, up to the bending weight.
        self.perp_aa = self.perp_a.T @ self.perp_a
        self.perp_bb = self.perp_b.T @ self.perp_b
        # An end node's second difference, the rod continued by its reflection: 2 (I - t t^T).
        self.refl_a = np.sqrt(2.0) * self.perp_a
        self.refl_b = np.sqrt(2.0) * self.perp_b

    def nodes(self, z: FloatArray) -> FloatArray:
        x = np.empty((self.n + 1, 3))
        x[0], x[1:-1], x[-1] = self.p.start, z[:-1].reshape(-1, 3), self.p.end
        return x

    def evaluate(self, z: FloatArray) -> _State:
        p, n = self.p, self.n
        nb = 3 * (n + 1)
        n_loops = self.n_loops
        ds = float(z[-1]) / n
        x = self.nodes(z)
        w_b = math.sqrt(p.bending_n_mm2 / ds**3)
        # Residuals written in place: bending, axial, loops, walls, skin.
        r = np.empty(nb + n + 3 * self.n_centres + n - 1)
        r[0:3] = self.perp_a @ (x[1] - x[0])
        r[3 : nb - 3] = (x[:-2] - 2.0 * x[1:-1] + x[2:]).ravel()
        r[nb - 3 : nb] = self.perp_b @ (x[-2] - x[-1])
        r[:nb] *= w_b
        seg = x[1:] - x[:-1]
        seg_len = np.sqrt(np.einsum("ij,ij->i", seg, seg))
        r[nb : nb + n] = self.w_axial * (seg_len - ds)
        # Loops: nearest point of the polyline to each loop centre (all loops at once).
        r_loop = r[nb + n : nb + n + 3 * n_loops]
        r_loop[:] = 0.0
        loops: list[tuple[int, int, float, FloatArray]] = []
        if n_loops:
            c = p.loops[:, None, :]
            u = np.einsum("mij,ij->mi", c - x[:-1], seg) / seg_len**2
            u = np.minimum(np.maximum(u, 0.0), 1.0)
            q = x[:-1] + u[..., None] * seg - c
            dist2 = np.einsum("mij,mij->mi", q, q)
            play, w = p.loop_play_mm, self.w_loop
            for j, i in enumerate(np.argmin(dist2, axis=1).tolist()):
                de = math.sqrt(dist2[j, i])
                if de > play:
                    # 3-vectors in Python floats: the same IEEE operations as numpy's
                    # elementwise ones, without their per-call cost.
                    e = [v / de for v in q[j, i].tolist()]
                    f = w * (de - play)
                    r_loop[3 * j : 3 * j + 3] = [f * v for v in e]
                    g = (de - play) / de
                    # w (e e^T + g (I - e e^T))
                    eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
                    ee = [ea * eb for ea in e for eb in e]
                    dr = np.array([w * (v + g * (d - v)) for v, d in zip(ee, eye, strict=True)])
                    # Within the play the block is zero: only pulled ones are kept.
                    loops.append((j, i, float(u[j, i]), dr.reshape(3, 3)))
        r_wall = r[nb + n + 3 * n_loops : nb + n + 3 * self.n_centres]
        walls = self._walls(x, seg, seg_len, r_wall) if r_wall.size else []
        signed, sgrad = p.skin.depth(x[1:-1], -SKIN_SMOOTHING_FLOOR * SKIN_SMOOTHING_MM)
        # Softplus of the signed depth: the contact force sets in over about
        # SKIN_SMOOTHING_MM instead of at once, so the Gauss-Newton model sees the
        # skin a step before a node reaches it.
        t = signed / SKIN_SMOOTHING_MM
        depth = SKIN_SMOOTHING_MM * np.logaddexp(0.0, t)
        dgrad = (0.5 * (1.0 + np.tanh(0.5 * t)))[:, None] * sgrad
        w_c = math.sqrt(p.skin_n_per_mm2 * ds)
        r[nb + n + 3 * self.n_centres :] = w_c * depth
        return _State(x, ds, w_b, r, seg / seg_len[:, None], loops, depth, dgrad, w_c, walls)

    def _second_differences(self, x: FloatArray) -> FloatArray:
        """x_{i-1} - 2 x_i + x_{i+1} at every node (N + 1, 3), the clamped ends' by reflection."""
        d2 = np.empty((self.n + 1, 3))
        d2[1:-1] = x[:-2] - 2.0 * x[1:-1] + x[2:]
        d2[0] = self.refl_a @ (x[1] - x[0])
        d2[-1] = self.refl_b @ (x[-2] - x[-1])
        return d2

    def _walls(
        self, x: FloatArray, seg: FloatArray, seg_len: FloatArray, r_wall: FloatArray
    ) -> list[tuple[int, int, FloatArray, FloatArray]]:
        """The wall points' residuals (into ``r_wall``) and the pulled ones' node blocks.

        Each wall point holds the nearest point of the rod's curve: on segment
        i, at u in [0, 1], the cubic with the nodes' second differences D as
        its moments (a cubic spline's form, second differences for the
        spline's moments: exact for cubics, continuous, its tangent's jump at a
        node a fourth difference),

            q(u) = (1 - u) x_i + u x_{i+1} + a(u) D_i + b(u) D_{i+1},
            a = -u (1 - u) (2 - u) / 6,  b = -u (1 - u) (1 + u) / 6,

        D at the clamped ends by reflection, as the bending's. Found by Newton
        from the polyline's nearest point; a wall point whose polyline distance
        plus the curve's largest bulge there is within the play (less the
        softplus's reach) is skipped: its residual is zero either way. Cost:
        one polyline search (all wall points at once) and a few Newton steps
        in Python floats for the wall points near the rod's surface.

        A pulled wall point's entry: its residual block j, its first free node
        k0 and, for the m consecutive free nodes k0.. that q moves, d r / d x_k
        (m, 3, 3) and the rows of its part of the node matrix (m, 2, 3).
        """
        p = self.p
        play, sm, w = p.wall_play_mm, p.wall_smoothing_mm, self.w_wall
        floor = play - WALL_SMOOTHING_FLOOR * sm if sm > 0.0 else play
        n = self.n
        d2 = self._second_differences(x)
        d2n = np.sqrt(np.einsum("ij,ij->i", d2, d2))
        # Only the segments near the rod's end can be nearest to a wall point: those within
        # the walls' farthest distance from the end clamp, and two more (the rod is far
        # stiffer than to curl back within a few segments).
        first = max(n - int(self.wall_reach_mm * n / float(seg_len.sum())) - 3, 0)
        xs, ss = x[first:-1], seg[first:]
        c = p.walls[:, None, :]
        u = np.einsum("mij,ij->mi", c - xs, ss) / seg_len[first:] ** 2
        u = np.minimum(np.maximum(u, 0.0), 1.0)
        q = xs + u[..., None] * ss - c
        dist2 = np.einsum("mij,mij->mi", q, q)
        near = np.argmin(dist2, axis=1)
        at = np.arange(near.size)
        near_u = u[at, near].tolist()
        near += first
        reach = np.sqrt(dist2[at, near - first]) + _CURVE_BULGE * (d2n[near] + d2n[near + 1])
        r_wall[:] = 0.0
        out: list[tuple[int, int, FloatArray, FloatArray]] = []
        cand = np.flatnonzero(reach > floor).tolist()
        if not cand:
            return out
        xl, dl, cl, nl = x.tolist(), d2.tolist(), p.walls.tolist(), near.tolist()
        for j in cand:
            uj, i, qv, q1 = _curve_nearest(xl, dl, cl[j], nl[j], near_u[j])
            de = math.sqrt(qv[0] * qv[0] + qv[1] * qv[1] + qv[2] * qv[2])
            if de <= floor or de == 0.0:
                continue
            if sm > 0.0:
                # A softplus of the distance beyond the play (as the skin).
                tw = (de - play) / sm
                h = sm * math.log1p(math.exp(tw)) if tw < 30.0 else de - play
                dh = 0.5 * (1.0 + math.tanh(0.5 * tw))
                ddh = dh * (1.0 - dh) / sm
            else:
                h, dh, ddh = de - play, 1.0, 0.0
            e0, e1, e2 = qv[0] / de, qv[1] / de, qv[2] / de
            f = w * h
            r_wall[3 * j : 3 * j + 3] = (f * e0, f * e1, f * e2)
            # d r / d q = w (h' e e^T + h / d (I - e e^T)).
            g = h / de
            ee = np.array([[e0 * e0, e0 * e1, e0 * e2], [e1 * e0, e1 * e1, e1 * e2],
                           [e2 * e0, e2 * e1, e2 * e2]])
            dr = (w * (dh - g)) * ee + (w * g) * _EYE3
            # The node matrix's part, in place of dr^T dr: the energy's Hessian
            # w^2 ((h'^2 + h h'') e e^T + h h' / d n n^T) in q, n normal to e and to the
            # rod's tangent t. Gauss-Newton's (h / d)^2 across is far too small: moving
            # the contact round the bore's axis stretches the distance by delta^2 / (2 d),
            # a stiffness force / d; along the rod the contact point slides instead.
            te = q1[0] * e0 + q1[1] * e1 + q1[2] * e2
            t0, t1, t2 = q1[0] - te * e0, q1[1] - te * e1, q1[2] - te * e2
            tn = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            wn, wa = w * math.sqrt(dh * dh + h * ddh), w * math.sqrt(h * dh / de) / tn
            rows = np.array([
                [wn * e0, wn * e1, wn * e2],
                [wa * (e1 * t2 - e2 * t1), wa * (e2 * t0 - e0 * t2), wa * (e0 * t1 - e1 * t0)],
            ])
            k0, coef = self._curve_coefficients(i, uj)
            out.append((self.n_loops + j, k0, dr @ coef, rows @ coef))
        return out

    def _curve_coefficients(self, i: int, u: float) -> tuple[int, FloatArray]:
        """d q / d x_k (m, 3, 3) for the m consecutive free nodes k = k0.. that the walls'
        curve moves at u on segment i (nodes i - 1 .. i + 2, the free ones among them)."""
        n = self.n
        a = -u * (1.0 - u) * (2.0 - u) / 6.0
        b = -u * (1.0 - u) * (1.0 + u) / 6.0
        if 2 <= i <= n - 3:  # all four nodes free, D_i and D_{i+1} inner second differences
            w4 = np.array([a, 1.0 - u - 2.0 * a + b, u + a - 2.0 * b, b])
            return i - 1, w4[:, None, None] * _EYE3
        lo, hi = max(i - 1, 1), min(i + 2, n - 1)
        coef = np.zeros((hi - lo + 1, 3, 3))

        def add(k: int, m: FloatArray | float) -> None:
            if lo <= k <= hi:
                coef[k - lo] += m

        add(i, (1.0 - u) * _EYE3)
        add(i + 1, u * _EYE3)
        for node, s in ((i, a), (i + 1, b)):
            if node == 0:
                add(1, s * self.refl_a)
            elif node == n:
                add(n - 1, s * self.refl_b)
            else:
                add(node - 1, s * _EYE3)
                add(node, (-2.0 * s) * _EYE3)
                add(node + 1, s * _EYE3)
        return lo, coef

    def curve_point(self, z: FloatArray, i: int, u: float) -> FloatArray:
        """The walls' curve (`_walls`) at u on segment i, for state z (tests and studies)."""
        x = self.nodes(z)
        d2 = self._second_differences(x).tolist()
        xl = x.tolist()
        return np.array(_curve_at(xl[i], xl[i + 1], d2[i], d2[i + 1], u)[0])

    def _length_column(self, s: _State, length: float, out: FloatArray | None = None) -> FloatArray:
        """d r / d length (into ``out`` when given)."""
        n = self.n
        nb = 3 * (n + 1)
        r0 = nb + n + 3 * self.n_centres
        col = np.empty(s.r.size) if out is None else out
        col[:nb] = -1.5 / length * s.r[:nb]
        col[nb : nb + n] = -self.w_axial / n
        col[nb + n : r0] = 0.0
        col[r0:] = 0.5 * s.r[r0:] / length
        return col

    def jacobian(self, s: _State, length: float) -> FloatArray:
        """Dense Jacobian (rows of r, 3 (N - 1) node columns + length)."""
        n = self.n
        nf = 3 * (n - 1)
        jm = np.zeros((s.r.size, nf + 1))
        nb = 3 * (n + 1)
        jm[0:3, 0:3] = s.w_b * self.perp_a
        jm[3 : nb - 3, :nf] = s.w_b * _second_difference(n)
        jm[nb - 3 : nb, nf - 3 : nf] = s.w_b * self.perp_b
        rows = nb + np.arange(n)
        cols = np.arange(3)
        wu = self.w_axial * s.unit
        jm[rows[1:, None], 3 * np.arange(n - 1)[:, None] + cols] = -wu[1:]
        jm[rows[:-1, None], 3 * np.arange(n - 1)[:, None] + cols] = wu[:-1]
        r0 = nb + n
        for j, i, u, dr in s.loops:
            for node, wgt in ((i, 1.0 - u), (i + 1, u)):
                if 1 <= node <= n - 1:
                    jm[r0 + 3 * j : r0 + 3 * j + 3, 3 * (node - 1) : 3 * node] += wgt * dr
        for j, k0, g, _ in s.walls:
            for node in range(k0, k0 + g.shape[0]):
                jm[r0 + 3 * j : r0 + 3 * j + 3, 3 * (node - 1) : 3 * node] += g[node - k0]
        r0 += 3 * self.n_centres
        act = np.flatnonzero(s.depth > 0.0)
        jm[r0 + act[:, None], 3 * act[:, None] + cols] = s.w_c * s.dgrad[act]
        jm[:, nf] = self._length_column(s, length)
        return jm

    def _apply_jt(self, s: _State, v: FloatArray) -> FloatArray:
        """J_nodes^T v for vectors v over the residual rows, without forming J.

        v (rows,) -> (3 (N - 1),), or k vectors at once (k, rows) -> (k, 3 (N - 1)).
        """
        n = self.n
        nb = 3 * (n + 1)
        vs = v.reshape(-1, v.shape[-1])
        k = vs.shape[0]
        vin = vs[:, 3 : nb - 3].reshape(k, n - 1, 3)  # inner node rows 1..N-1
        # Bending, D^T v: v_{i-1} - 2 v_i + v_{i+1}, summed in that order, without padding.
        out = -2.0 * vin
        out[:, 1:] += vin[:, :-1]
        out[:, :-1] += vin[:, 1:]
        out *= s.w_b
        out[:, 0] += vs[:, 0:3] @ (s.w_b * self.perp_a)
        out[:, -1] += vs[:, nb - 3 : nb] @ (s.w_b * self.perp_b)
        # (k, N, 3), segment s: +node s+1, -node s
        va = vs[:, nb : nb + n, None] * (self.w_axial * s.unit)
        out += va[:, :-1] - va[:, 1:]
        r0 = nb + n
        for j, i, u, dr in s.loops:
            vl = vs[:, r0 + 3 * j : r0 + 3 * j + 3] @ dr  # (k, 3): dr^T v for each vector
            lo, hi = max(i, 1), min(i + 1, n - 1)  # the segment's free end nodes
            if lo <= hi:
                wgt = np.array([1.0 - u, u])[lo - i : hi - i + 1]
                out[:, lo - 1 : hi] += wgt[:, None] * vl[:, None, :]
        for j, k0, g, _ in s.walls:
            vw = vs[:, r0 + 3 * j : r0 + 3 * j + 3]  # (k, 3)
            out[:, k0 - 1 : k0 - 1 + g.shape[0]] += np.einsum("kr,mrc->kmc", vw, g)
        r0 += 3 * self.n_centres
        out += (s.w_c * vs[:, r0:])[:, :, None] * s.dgrad
        return out.reshape(v.shape[:-1] + (3 * (n - 1),))

    def normal_equations(
        self, s: _State, length: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """J^T r, J_nodes^T J_nodes (banded upper storage (kd + 1, 3 (N - 1)), kd 8, or 11
        with wall points), J_nodes^T J_l, J_l^T J_l.

        Cost O(N), no dense matrix: bending is pentadiagonal in nodes, the
        other rows touch one or two neighbouring nodes, a wall point up to four.
        """
        n = self.n
        nf = 3 * (n - 1)
        v = np.empty((2, s.r.size))  # r and the length column, through J^T together
        v[0] = s.r
        col = self._length_column(s, length, out=v[1])
        jt_r, b = self._apply_jt(s, v)
        grad = np.append(jt_r, col @ s.r)
        c = float(col @ col)
        # 3x3 blocks on node diagonals 0, 1, 2.
        d0, d1, d2 = _bending_blocks(n)
        w2 = s.w_b**2
        b0, b1, b2 = w2 * d0, w2 * d1, w2 * d2
        b0[0] += w2 * self.perp_aa
        b0[-1] += w2 * self.perp_bb
        # Segment s joins nodes s, s+1.
        uu = self.w_axial**2 * (s.unit[:, :, None] * s.unit[:, None, :])
        b0 += uu[1:] + uu[:-1]
        b1 -= uu[1:-1]
        for _, i, u, dr in s.loops:
            m = dr.T @ dr
            lo, hi = max(i, 1), min(i + 1, n - 1)  # the segment's free end nodes
            if lo <= hi:
                wgt = np.array([1.0 - u, u])[lo - i : hi - i + 1]
                b0[lo - 1 : hi] += (wgt * wgt)[:, None, None] * m
                if lo < hi:
                    b1[lo - 1] += (wgt[0] * wgt[1]) * m
        bands = [b0, b1, b2]
        if self.reach > 2:
            bands.append(np.zeros((max(n - 4, 0), 3, 3)))
        for _, k0, _, rows in s.walls:
            m = rows.shape[0]
            pairs = np.einsum("ari,brj->abij", rows, rows)  # (m, m, 3, 3): node a by node b
            for off in range(m):
                a = np.arange(m - off)
                bands[off][k0 - 1 : k0 - 1 + m - off] += pairs[a, a + off]
        b0 += s.w_c**2 * (s.dgrad[:, :, None] * s.dgrad[:, None, :])
        kd = 3 * self.reach + 2
        ab = np.zeros((kd + 1, nf))
        target, pick = _band_index(n, self.reach)
        ab.ravel()[target] = np.concatenate([band.ravel() for band in bands])[pick]
        return grad, ab, b, c


def _solve_banded_spd(ab: FloatArray, rhs: FloatArray) -> FloatArray:
    """``solveh_banded(ab, rhs)`` (upper storage; ab is overwritten): the same LAPACK
    pbsv, without scipy's argument checks, which cost as much as the solve here.

    Pass Fortran-ordered arrays: f2py copies any other into that order first.
    """
    _, y, info = dpbsv(ab, rhs, lower=0, overwrite_ab=1, overwrite_b=0)
    if info > 0:
        raise np.linalg.LinAlgError(f"{info}th leading minor not positive definite")
    if info < 0:
        raise ValueError(f"illegal value in {-info}th argument of internal pbsv")
    return np.asarray(y)


def initial_nodes(
    problem: RodProblem, n_segments: int, guide: FloatArray | None = None
) -> FloatArray:
    """N + 1 nodes equally spaced along a guide polyline (default: start, loops, end)."""
    g = guide if guide is not None else np.vstack([problem.start, problem.loops, problem.end])
    arc = np.concatenate([[0.0], np.cumsum(row_norms(g[1:] - g[:-1]))])
    s = linspace(0.0, float(arc[-1]), n_segments + 1)
    out = np.empty((n_segments + 1, 3))
    for k in range(3):
        out[:, k] = np.interp(s, arc, g[:, k])
    return out


def solve_rod(
    problem: RodProblem,
    n_segments: int,
    start_nodes: FloatArray | None = None,
    *,
    max_iterations: int = 100,
    tol_mm: float = 1e-3,
    tol_energy: float = 1e-6,
) -> RodSolution:
    """Minimum-energy rod with ``n_segments`` equal segments (Levenberg-Marquardt).

    ``start_nodes`` (N + 1, 3) from `initial_nodes` (default) or a previous
    solution. Converged when an accepted step moves no node (nor the length)
    more than ``tol_mm`` or lowers the energy by less than ``tol_energy`` of
    it; at ``max_iterations`` the solution says ``converged=False``. Near a
    contact switch the steps crawl (the penalty's Hessian jumps): the
    tolerance bounds the node error there to about 0.02 mm (README.md).
    Cost per iteration O(N): banded normal equations (bandwidth 8; 11 with
    wall points) bordered by the length, two banded Cholesky solves; no
    dense matrix.
    """
    x0 = initial_nodes(problem, n_segments) if start_nodes is None else start_nodes
    length0 = arc_length(x0)
    rod = _Rod(problem, n_segments, length0)
    z = np.concatenate([x0[1:-1].ravel(), [length0]])
    state = rod.evaluate(z)
    energy = 0.5 * float(state.r @ state.r)
    lam = 1e-4
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 - the count is reported
        grad, ab, b, c = rod.normal_equations(state, float(z[-1]))
        diag = np.maximum(ab[-1], 1e-9)
        rhs = np.empty((b.size, 2), order="F")
        rhs[:, 0], rhs[:, 1] = grad[:-1], b
        step = np.empty_like(z)
        while True:
            damped = np.array(ab, order="F")
            damped[-1] += lam * diag
            y = _solve_banded_spd(damped, rhs)
            by = b @ y
            dl = -(grad[-1] - by[0]) / (c * (1.0 + lam) - by[1])
            step[:-1] = -y[:, 0] - y[:, 1] * dl
            step[-1] = dl
            z_trial = z + step
            trial = rod.evaluate(z_trial)
            e_new = 0.5 * float(trial.r @ trial.r)
            if e_new <= energy or lam > 1e10:
                break
            lam *= 10.0
        if e_new <= energy:
            # A damped step is short because of the damping, not because the minimum is near.
            small = lam <= LM_CONVERGED_LAMBDA and (
                float(np.max(np.abs(step))) < tol_mm or energy - e_new < tol_energy * energy
            )
            z, state, energy = z_trial, trial, e_new
            lam = max(lam / 10.0, 1e-9)
            if small:
                converged = True
                break
    return RodSolution(rod.nodes(z), float(z[-1]), energy, it, converged)


def displaced_loops(problem: RodProblem, nodes: FloatArray) -> FloatArray:
    """Where each fabric loop's centre sits (m, 3) once the rod has pushed it.

    A loop is a spring beyond its play: when the rod's nearest point (on the
    node polyline, as in the energy) is farther than ``loop_play_mm`` from
    the loop's rest centre, the loop is dragged along until the rod touches
    its wall, i.e. its centre is that nearest point moved back towards the
    rest centre by the play; within the play the loop stays at rest. The
    spring's displacement is the distance beyond the play, the same as
    `rod_energy`'s loop term stretches.
    """
    x = np.asarray(nodes, dtype=np.float64)
    seg = np.diff(x, axis=0)
    seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-24)
    out = np.array(problem.loops, dtype=np.float64, copy=True)
    if not out.shape[0]:
        return out
    c = out[:, None, :]  # all loops at once (m, N, .)
    u = np.einsum("mij,ij->mi", c - x[:-1], seg) / seg_len2
    near = x[:-1] + np.minimum(np.maximum(u, 0.0), 1.0)[..., None] * seg
    dist = np.sqrt(np.add.reduce((near - c) * (near - c), axis=2))
    for j, i in enumerate(np.argmin(dist, axis=1).tolist()):
        if dist[j, i] > problem.loop_play_mm:
            stretch = (dist[j, i] - problem.loop_play_mm) / dist[j, i]
            out[j] = out[j] + stretch * (near[j, i] - out[j])
    return out


def rod_energy(problem: RodProblem, nodes: FloatArray) -> float:
    """The discrete energy (N mm) of a given node chain (N + 1, 3), its length from its nodes."""
    n = nodes.shape[0] - 1
    length = float(np.sum(np.linalg.norm(np.diff(nodes, axis=0), axis=1)))
    rod = _Rod(problem, n, length)
    r = rod.evaluate(np.concatenate([nodes[1:-1].ravel(), [length]])).r
    return 0.5 * float(r @ r)


def solve_rod_reference(
    problem: RodProblem, n_segments: int, start_nodes: FloatArray | None = None
) -> RodSolution:
    """The same energy minimised by scipy's L-BFGS-B from the analytic gradient J^T r (the oracle).

    Slow (thousands of evaluations at fine resolution); tests and studies only.
    """
    x0 = initial_nodes(problem, n_segments) if start_nodes is None else start_nodes
    length0 = float(np.sum(np.linalg.norm(np.diff(x0, axis=0), axis=1)))
    rod = _Rod(problem, n_segments, length0)
    z0 = np.concatenate([x0[1:-1].ravel(), [length0]])

    def fun(z: FloatArray) -> tuple[float, FloatArray]:
        s = rod.evaluate(z)
        grad = np.concatenate([rod._apply_jt(s, s.r), [rod._length_column(s, float(z[-1])) @ s.r]])
        return 0.5 * float(s.r @ s.r), grad

    res = minimize(
        fun,
        z0,
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": 20000, "maxfun": 40000, "ftol": 1e-15, "gtol": 1e-9},
    )
    return RodSolution(
        rod.nodes(res.x), float(res.x[-1]), float(res.fun), int(res.nit), bool(res.success)
    )
