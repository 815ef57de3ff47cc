"""The rod kernel against analytic cases and against an independent minimiser of its energy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fiberhand.fiberpath.bend import circumradius_mm
from fiberhand.fiberpath.rod import (
    BORE_WALL_SMOOTHING_MM,
    RodProblem,
    Skin,
    _Rod,
    initial_nodes,
    solve_rod,
    solve_rod_reference,
)

X, Y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])


def corner(radius: float) -> Skin:
    """A joint flexed 90 deg about z at the origin: bone along +x up to it, then along -y.

    Two capsules of radius r; their round ends make the knuckle, a cylinder of
    radius r about z in the rod's plane.
    """
    r = radius
    return Skin(
        slab_origin=np.array([[-40.0, 0, 0], [0, 0, 0]]), slab_x=np.array([X, -Y]),
        slab_z=np.array([Y, X]), slab_extent=np.array([[0.0, 40], [0, 40]]),
        slab_knots=np.array([[0.0, 40], [0, 40]]), slab_height=np.array([[r, r], [r, r]]),
        cyl_centre=np.zeros((0, 3)), cyl_axis=np.zeros((0, 3)),
        cyl_x_prox=np.zeros((0, 3)), cyl_x_dist=np.zeros((0, 3)), cyl_radius=np.zeros(0))


def corner_problem(radius: float = 8.0) -> tuple[RodProblem, np.ndarray]:
    r = radius
    p = RodProblem(np.array([-25, r + 1, 0.0]), X, np.array([r + 1, -25, 0.0]), -Y,
                   skin=corner(r), loops=np.array([[-10, r + 0.5, 0.3]]))
    guide = np.array([[-25, r + 1, 0.0], [0, r + 3, 0], [r + 3, 0, 0], [r + 1, -25, 0.0]])
    return p, guide


def test_straight_rod_stays_straight() -> None:
    p = RodProblem(np.zeros(3), X, np.array([100.0, 0, 0]), X)
    s = solve_rod(p, 40)
    assert s.converged
    assert np.abs(s.nodes[:, 1:]).max() < 1e-9
    assert abs(s.length_mm - 100.0) < 1e-6


def test_clamped_beam_under_a_loop_matches_beam_theory() -> None:
    """Clamped-clamped beam, centre load F = k (offset - play - w): w = F L^3 / (192 EI)."""
    length, offset = 60.0, 2.0
    p = RodProblem(np.zeros(3), X, np.array([length, 0, 0]), X,
                   loops=np.array([[length / 2, offset, 0.0]]))
    s = solve_rod(p, 80)
    a = p.loop_n_per_mm * length**3 / (192 * p.bending_n_mm2)
    w = (offset - p.loop_play_mm) * a / (1 + a)
    assert s.converged
    assert abs(s.nodes[40, 1] - w) < 0.005 * w  # linear theory; 0.15 % measured
    force = p.loop_n_per_mm * (offset - p.loop_play_mm - w)
    x = s.nodes[:41, 0]
    shape = force * x**2 * (3 * length - 4 * x) / (48 * p.bending_n_mm2)
    assert np.abs(s.nodes[:41, 1] - shape).max() < 0.01


def test_rod_wraps_a_cylinder_no_tighter_than_it() -> None:
    for radius in (6.0, 8.0, 10.0):
        p, guide = corner_problem(radius)
        s = solve_rod(p, 40, initial_nodes(p, 40, guide))
        assert s.converged
        depth, _ = p.skin.depth(s.nodes)
        assert depth.max() < 0.01  # contact respected (penalty: about 1 um per 0.1 N/mm)
        assert circumradius_mm(s.nodes).min() > radius * 0.99


def test_fast_solve_agrees_with_lbfgs_on_the_same_energy() -> None:
    p, guide = corner_problem()
    s = solve_rod(p, 30, initial_nodes(p, 30, guide), tol_mm=1e-7, tol_energy=0.0)
    ref = solve_rod_reference(p, 30, initial_nodes(p, 30, guide))
    assert abs(ref.energy_n_mm - s.energy_n_mm) < 1e-6 * s.energy_n_mm
    assert np.abs(ref.nodes - s.nodes).max() < 0.01


def test_normal_equations_and_gradient_are_exact() -> None:
    p, guide = corner_problem()
    n = 12
    rod = _Rod(p, n, 60.0)
    z = np.concatenate([initial_nodes(p, n, guide)[1:-1].ravel(), [58.0]])
    z[:-1] += np.random.default_rng(1).normal(0, 1.0, z.size - 1)
    s = rod.evaluate(z)
    jm = rod.jacobian(s, z[-1])
    grad, ab, b, c = rod.normal_equations(s, z[-1])
    a = jm[:, :-1].T @ jm[:, :-1]
    kd = ab.shape[0] - 1
    for j in range(a.shape[0]):
        for i in range(max(0, j - kd), j + 1):
            assert abs(ab[kd + i - j, j] - a[i, j]) < 1e-9 * np.abs(a).max()
    assert np.abs(a - a.T).max() < 1e-12 * np.abs(a).max()
    assert np.count_nonzero(np.abs(np.triu(a, kd + 1)) > 0.0) == 0  # nothing outside the band
    assert np.allclose(b, jm[:, :-1].T @ jm[:, -1]) and np.isclose(c, jm[:, -1] @ jm[:, -1])
    assert np.allclose(grad, jm.T @ s.r)

    def energy(zz: np.ndarray) -> float:
        r = rod.evaluate(zz).r
        return 0.5 * float(r @ r)

    fd = np.array([(energy(z + e) - energy(z - e)) / 2e-6 for e in np.eye(z.size) * 1e-6])
    assert np.abs(fd - grad).max() < 1e-4 * np.abs(grad).max()


def bore_problem(offset: float, free: float = 40.0, bore: float = 12.0) -> RodProblem:
    """A straight bore along +x from its mouth at the origin, the rod clamped ``bore`` mm in
    on its axis; the other clamp ``free`` mm outside, ``offset`` mm sideways (y), along x."""
    walls = np.outer(np.arange(0.0, bore, 1.0), X)  # wall points every 1 mm, mouth to clamp
    return RodProblem(np.array([-free, offset, 0.0]), X, bore * X, X, walls=walls)


def gap_beam(offset: float, gap: float, free: float, bore: float, ei: float):
    """Linear beam theory: clamped at (-free, offset) and (bore, 0), both along x, resting at
    x = 0 on the bore's mouth edge at y = gap (a point support: deflection, slope and moment
    continuous). Returns y(x) for x in [-free, bore] and the support's force (N)."""
    # y = sum c_k x^k on each span; unknowns c (span 1: 0..3, span 2: 4..7).
    def row(x: float, der: int, span: int) -> np.ndarray:
        r = np.zeros(8)
        for k in range(der, 4):
            r[4 * span + k] = np.prod(np.arange(k - der + 1, k + 1)) * x ** (k - der)
        return r

    a = np.array([row(-free, 0, 0), row(-free, 1, 0), row(0, 0, 0), row(0, 0, 1),
                  row(bore, 0, 1), row(bore, 1, 1), row(0, 1, 0) - row(0, 1, 1),
                  row(0, 2, 0) - row(0, 2, 1)])
    c = np.linalg.solve(a, np.array([offset, 0, gap, gap, 0, 0, 0, 0]))

    def y(x: np.ndarray) -> np.ndarray:
        p = np.where(x < 0.0, 0, 1)[:, None] * 4 + np.arange(4)
        return np.sum(c[p] * x[:, None] ** np.arange(4), axis=1)

    # The shear EI y''' jumps at the support by the contact force.
    return y, ei * 6.0 * abs(c[3] - c[7])


def test_rod_without_sideways_load_stays_on_the_bore_axis() -> None:
    s = solve_rod(bore_problem(0.0), 52)
    assert s.converged
    assert np.abs(s.nodes[:, 1:]).max() < 1e-9
    assert abs(s.length_mm - 52.0) < 1e-6


def test_fast_solve_agrees_with_lbfgs_in_the_bore() -> None:
    """Resting on the mouth's edge, offset in y and z (the walls' smooth curve and softplus):
    the same minimum as L-BFGS-B on the same energy (measured: nodes within 5e-6 mm)."""
    p = RodProblem(np.array([-40.0, 2.0, 2.2]), X, 12.0 * X, X,
                   walls=np.outer(np.arange(0.0, 12.0, 1.0), X))
    s = solve_rod(p, 20, tol_mm=1e-7, tol_energy=0.0)
    ref = solve_rod_reference(p, 20)
    assert s.converged
    assert abs(ref.energy_n_mm - s.energy_n_mm) < 1e-6 * s.energy_n_mm
    assert np.abs(ref.nodes - s.nodes).max() < 0.001


def test_rod_forced_sideways_tilts_in_the_bore_as_beam_theory_says() -> None:
    """A clamp 3 mm sideways 40 mm outside the mouth: without the wall the rod would cross
    the mouth 0.41 mm off the axis; with it, it rests on the mouth's edge (0.3 mm, the play)
    and tilts there, as a two-span beam on a point support (linear theory: slopes up to 0.1).
    Its curvature is continuous at the mouth (no clamp's jump), no node leaves the play by
    more than the wall's compliance (force / stiffness), and it stays off the far wall."""
    offset, free, bore = 3.0, 40.0, 12.0
    p = bore_problem(offset, free, bore)
    s = solve_rod(p, 104, tol_mm=1e-7, tol_energy=0.0)
    assert s.converged
    y, force = gap_beam(offset, p.wall_play_mm, free, bore, p.bending_n_mm2)
    x = s.nodes[:, 0]
    assert np.abs(s.nodes[:, 1] - y(x)).max() < 0.02  # geometric nonlinearity: about 1 %
    assert np.abs(s.nodes[:, 2]).max() < 1e-9
    inside = x >= 0.0
    assert np.abs(s.nodes[inside, 1]).max() <= p.wall_play_mm + force / p.wall_n_per_mm + 1e-4
    assert s.nodes[inside, 1].min() > -p.wall_play_mm
    # Tilt at the mouth: the theory's slope, not the bore's direction.
    fine = np.linspace(-1.0, 1.0, 201)
    slope_theory = float(np.gradient(y(fine), fine)[100])
    i = int(np.searchsorted(x, 0.0))
    slope_rod = (s.nodes[i, 1] - s.nodes[i - 1, 1]) / (x[i] - x[i - 1])
    assert abs(slope_rod - slope_theory) < 0.05 * abs(slope_theory)
    # Curvature on both sides of the mouth: the same (beam theory: y'' continuous there),
    # within what 0.5 mm segments resolve.
    kappa = 1.0 / circumradius_mm(s.nodes)  # sample j: node j + 1
    before, after = kappa[i - 3], kappa[i + 1]  # nodes i - 2 and i + 2, about 1 mm each side
    y2 = float(np.gradient(np.gradient(y(fine), fine), fine)[100])
    assert abs(before - after) < 0.1 * abs(y2)
    assert abs(0.5 * (before + after) - abs(y2)) < 0.1 * abs(y2)


def unbanded(ab: np.ndarray) -> np.ndarray:
    """The symmetric matrix of banded upper storage ab[kd + i - j, j] = A[i, j]."""
    kd, n = ab.shape[0] - 1, ab.shape[1]
    a = np.zeros((n, n))
    for j in range(n):
        for i in range(max(0, j - kd), j + 1):
            a[i, j] = a[j, i] = ab[kd + i - j, j]
    return a


def wall_hessians(p: RodProblem, n: int, z: np.ndarray) -> tuple[np.ndarray, ...]:
    """At z: the wall rows' part of the node matrix (the node matrix less the other rows'
    J^T J), the wall energy's Hessian (finite differences of its exact gradient) and the
    wall rows' Gauss-Newton J^T J."""
    rod = _Rod(p, n, float(z[-1]))
    st = rod.evaluate(z)
    jm = rod.jacobian(st, z[-1])
    ab = rod.normal_equations(st, z[-1])[1]
    m = p.loops.shape[0]
    rows = np.arange(3 * (n + 1) + n + 3 * m, 3 * (n + 1) + n + 3 * (m + p.walls.shape[0]))
    other = np.setdiff1d(np.arange(jm.shape[0]), rows)
    model = unbanded(ab) - jm[other, :-1].T @ jm[other, :-1]

    def wall_grad(zz: np.ndarray) -> np.ndarray:
        s = rod.evaluate(zz)
        return rod.jacobian(s, zz[-1])[rows, :-1].T @ s.r[rows]

    h = 1e-7
    hess = np.array([(wall_grad(z + e) - wall_grad(z - e)) / (2 * h)
                     for e in np.eye(z.size)[:-1] * h])
    jw = jm[rows, :-1]
    return model, 0.5 * (hess + hess.T), jw.T @ jw


def test_the_wall_contact_stiffens_round_the_bore_as_its_energy_says() -> None:
    """A rod resting on the mouth's edge (its clamp offset sideways in y and z): the node
    matrix's wall part is the wall energy's Hessian (finite differences of the exact
    gradient) along the contact's normal and round the bore's axis, where the contact force
    over the distance to the axis stiffens it; Gauss-Newton's J^T J misses the latter by
    four orders of magnitude (what made Levenberg-Marquardt crawl in the ROM's fist)."""
    p = RodProblem(np.array([-40.0, 2.0, 2.2]), X, 12.0 * X, X,
                   walls=np.outer(np.arange(0.0, 12.0, 1.0), X), wall_smoothing_mm=0.0)
    n = 20
    s = solve_rod(p, n, tol_mm=1e-9, tol_energy=0.0)
    z = np.concatenate([s.nodes[1:-1].ravel(), [s.length_mm]])
    model, hess, gauss_newton = wall_hessians(p, n, z)
    w, v = np.linalg.eigh(hess)
    normal, hoop = v[:, -1], v[:, -2]
    assert normal @ model @ normal == pytest.approx(w[-1], rel=1e-4)
    assert hoop @ model @ hoop == pytest.approx(w[-2], rel=0.01)
    assert hoop @ gauss_newton @ hoop < 1e-3 * w[-2]
    # Left out: the contact sliding along the tilting rod (measured a fifth of the hoop's).
    assert np.abs(model - hess).max() < 0.25 * w[-2]


@pytest.mark.parametrize("smoothing", [0.0, BORE_WALL_SMOOTHING_MM])
def test_normal_equations_with_the_bore_wall_in_contact(smoothing: float) -> None:
    """Pressed into the wall (every node moved sideways): J^T r, J_l exact against the dense
    Jacobian and finite differences; the node matrix banded (a wall contact couples four
    nodes), positive semi-definite, and close to the exact Hessian in its wall rows."""
    p = dataclasses.replace(bore_problem(3.0), wall_smoothing_mm=smoothing)
    n = 20
    s0 = solve_rod(p, n)
    rod = _Rod(p, n, s0.length_mm)
    z = np.concatenate([s0.nodes[1:-1].ravel(), [s0.length_mm]])
    z[:-1] += np.random.default_rng(2).normal(0, 0.05, z.size - 1)
    z[1:-1:3] += 0.1  # every node sideways: into the wall at the mouth
    st = rod.evaluate(z)
    assert len(st.walls) > 1  # some wall points pulled
    jm = rod.jacobian(st, z[-1])
    grad, ab, b, c = rod.normal_equations(st, z[-1])
    assert ab.shape[0] == 12  # bandwidth 11
    assert np.abs(np.tril(jm[:, :-1].T @ jm[:, :-1], -12)).max() == 0.0
    assert np.linalg.eigvalsh(unbanded(ab)).min() > -1e-9 * np.abs(ab).max()
    assert np.allclose(b, jm[:, :-1].T @ jm[:, -1]) and np.isclose(c, jm[:, -1] @ jm[:, -1])
    assert np.allclose(grad, jm.T @ st.r)
    model, hess, gauss_newton = wall_hessians(p, n, z)
    scale = np.abs(hess).max()
    assert np.abs(model - hess).max() < 0.03 * scale  # measured 1.1 %
    assert np.abs(gauss_newton - hess).max() > 0.05 * scale  # measured 6 %

    def energy(zz: np.ndarray) -> float:
        r = rod.evaluate(zz).r
        return 0.5 * float(r @ r)

    fd = np.array([(energy(z + e) - energy(z - e)) / 2e-6 for e in np.eye(z.size) * 1e-6])
    assert np.abs(fd - grad).max() < 1e-4 * np.abs(grad).max()
