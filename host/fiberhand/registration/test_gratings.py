"""register_gratings on fibers that contain a tunnel at a known start.

Oracles: the Frenet profile (kappa, tau) the synthetic tunnels are integrated
from; fibers built around a tunnel at a known start (``_synthetic``), whose
per-grating curvature comes from the forward model; the rod routes of the
real glove, whose tunnel start ``fiberpath`` reports. The slide error is
|start_index_mm - true start| in 1 mm fiber index units (= mm of arc).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from fiberhand.fiberpath import root_for_placement, route_fiber
from fiberhand.glove import FiberSpec, TunnelSpec
from fiberhand.glove.description import DIGITS, load_glove
from fiberhand.handmodel import forward, neutral_pose, scale_hand
from fiberhand.registration import (
    MIN_GRATINGS,
    GratingRegistration,
    TunnelTable,
    build_tunnel_table,
    register_gratings,
    tunnel_bishop,
)
from fiberhand.registration._synthetic import SyntheticTunnel, extend_polyline
from fiberhand.registration.gratings import END_MARGIN_MM
from fiberhand.shape.forward import curvature_from_curve, grating_curvature_from_curve
from fiberhand.simulator.sensor import with_tip_run

GLOVE = load_glove()
FIBER = GLOVE.fiber
ALL_VALID = np.ones(FIBER.n_gratings, dtype=bool)
# The candidate grid is 0.1 mm: an integer start lies on it, any other within 0.05.
SLIDE_TOL_MM = 0.1
#: `_whole`: the match over the whole tunnel alone. These tests' fibers follow the tunnel
#: to both ends and curve outside it (``extend_polyline``), which the glove's own bore and
#: straight outlet run (the defaults) do not.


def _whole(k: np.ndarray, valid: np.ndarray, tunnel: TunnelSpec | TunnelTable,
           window: tuple[float, float] | None = None) -> GratingRegistration:
    return register_gratings(k, valid, FIBER, tunnel, window=window,
                             entrance_margin_mm=END_MARGIN_MM, outlet_run_mm=0.0)


def _n1(points: np.ndarray, roll_rad: float) -> np.ndarray:
    """The initial N1 at ``points[0]``: a fixed normal rolled by ``roll_rad`` about the tangent.

    The tangent is the forward model's own (its spline's), so that the roll is exact."""
    t = curvature_from_curve(with_tip_run(points), [0.3, -0.5, 0.8], max_step_mm=1.0).tangent[0]
    a = np.cross(t, [0.3, -0.5, 0.8])
    a /= np.linalg.norm(a)
    return math.cos(roll_rad) * a + math.sin(roll_rad) * np.cross(t, a)


def _measure(points: np.ndarray, n1: np.ndarray, fiber: FiberSpec = FIBER) -> np.ndarray:
    # The simulator's curve: one straight sample past the distal grating (with_tip_run).
    return grating_curvature_from_curve(with_tip_run(points), n1, fiber, max_step_mm=0.1)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _synthetic_spec(tunnel: SyntheticTunnel) -> TunnelSpec:
    return TunnelSpec("index", tunnel.points_hub(), (5, 251 - tunnel.n_points - 5))


def test_tunnel_bishop_curvature_follows_the_frenet_profile() -> None:
    # Bishop curvature of a curve with curvature kappa and torsion tau is
    # kappa e^{i theta(s)}, theta' = tau (the Frenet normal turns against N1, N2).
    # Tolerance: the cubic through 1 mm samples errs by O(h^2 kappa''); the 13 mm
    # period term has kappa'' = 0.012 (2 pi / 13)^2 = 2.8e-3 /mm^3.
    tunnel = SyntheticTunnel(90, seed=3)
    curve = tunnel_bishop(tunnel.points_hub())
    s = np.linspace(3.0, 86.0, 60)
    k = curve.k1k2_at(s)
    np.testing.assert_allclose(np.hypot(k[:, 0], k[:, 1]), tunnel.kappa(s), atol=5e-4)
    theta = np.unwrap(np.arctan2(k[:, 1], k[:, 0]))
    fine = np.linspace(3.0, 86.0, 8001)
    turned = np.concatenate([[0.0], np.cumsum(0.5 * (tunnel.tau(fine[1:]) + tunnel.tau(fine[:-1]))
                                              * np.diff(fine))])
    np.testing.assert_allclose(theta - theta[0], np.interp(s, fine, turned), atol=2e-3)
    assert curve.length_mm == pytest.approx(89.0, abs=1e-3)


@pytest.mark.parametrize("n_tunnel", [40, 70, 110])
def test_synthetic_tunnel_start_and_roll_come_back(n_tunnel: int) -> None:
    tunnel = SyntheticTunnel(n_tunnel, seed=n_tunnel)
    spec = _synthetic_spec(tunnel)
    rng = np.random.default_rng(n_tunnel)
    lo, hi = spec.search_range
    for j0 in [lo, (lo + hi) // 2 + 3, hi]:
        fiber_pts = tunnel.fiber_hub(j0)
        roll = rng.uniform(-math.pi, math.pi)
        res = _whole(_measure(fiber_pts, _n1(fiber_pts, roll)), ALL_VALID, spec)
        assert res.ok, res.message
        assert abs(res.start_index_mm - j0) < 1e-9  # on the grid, and the exact answer
        assert res.cost_per_mm < 2e-5
        assert res.n_gratings >= (n_tunnel - 1 - 5) // 10
        # Roll oracle: the angle from the tunnel's N1 to the fiber's N1 at the tunnel start.
        fib = curvature_from_curve(fiber_pts, _n1(fiber_pts, roll), max_step_mm=0.1)
        n1_f = fib.n1[fib.input_index[j0]]
        tb = tunnel_bishop(spec.points_mm)
        expected = math.atan2(n1_f @ tb.n2[0], n1_f @ tb.n1[0])
        assert abs(_wrap(res.roll_rad - expected)) < 1e-3


def test_rolling_the_fiber_frame_moves_the_roll_by_the_same_angle() -> None:
    tunnel = SyntheticTunnel(70, seed=11)
    spec = _synthetic_spec(tunnel)
    fiber_pts = tunnel.fiber_hub(60)
    base = _whole(_measure(fiber_pts, _n1(fiber_pts, 0.0)), ALL_VALID, spec)
    for alpha in np.random.default_rng(5).uniform(-math.pi, math.pi, 6):
        res = _whole(_measure(fiber_pts, _n1(fiber_pts, alpha)), ALL_VALID, spec)
        assert res.start_index_mm == base.start_index_mm == 60.0
        assert abs(_wrap(res.roll_rad - base.roll_rad - alpha)) < 1e-6


@pytest.mark.parametrize("digit", DIGITS)
def test_real_tunnels_at_known_starts_under_random_roll(digit: str) -> None:
    tunnel = GLOVE.tunnel(digit)
    lo, hi = tunnel.search_range
    rng = np.random.default_rng(DIGITS.index(digit))
    for j0 in [lo, (lo + hi) // 2, hi]:
        fiber_pts = extend_polyline(tunnel.points_mm, j0)
        k = _measure(fiber_pts, _n1(fiber_pts, rng.uniform(-math.pi, math.pi)))
        res = _whole(k, ALL_VALID, tunnel)
        assert res.ok, res.message
        assert abs(res.start_index_mm - j0) < SLIDE_TOL_MM, (digit, j0, res.start_index_mm)
        assert res.n_gratings >= MIN_GRATINGS


@pytest.mark.parametrize("digit", DIGITS)
def test_real_glove_rod_route_fractional_start(digit: str) -> None:
    # The route's tunnel start is not an integer; the fiber leaves the bore with a
    # curvature step at both ends (straight outlet run, free rod past the entrance).
    placement = GLOVE.hub.placement
    hand = scale_hand(placement.reference_hand_length_mm, placement.reference_hand_breadth_mm)
    pose = forward(hand, root_for_placement(placement, neutral_pose()))
    route = route_fiber(pose, digit, GLOVE.tunnel(digit), FIBER)
    k = _measure(route.points_mm, _n1(route.points_mm, 1.0))
    res = register_gratings(k, ALL_VALID, FIBER, build_tunnel_table(GLOVE.tunnel(digit), 3))
    assert res.ok, res.message
    assert abs(res.start_index_mm - route.tunnel_start_mm) < SLIDE_TOL_MM


def test_lost_gratings_are_left_out() -> None:
    tunnel = GLOVE.tunnel("thumb")
    j0 = 40
    fiber_pts = extend_polyline(tunnel.points_mm, j0)
    k = _measure(fiber_pts, _n1(fiber_pts, 0.4))
    inside = np.flatnonzero((FIBER.grating_arclength_mm > j0 + 3)
                            & (FIBER.grating_arclength_mm < j0 + tunnel.n_points - 4))
    full = _whole(k, ALL_VALID, tunnel)
    rng = np.random.default_rng(2)
    for n_lost in range(1, inside.size - MIN_GRATINGS + 1):
        valid = ALL_VALID.copy()
        valid[rng.choice(inside, n_lost, replace=False)] = False
        lost = np.where(valid[:, None], k, np.nan)  # a lost peak reads NaN
        res = _whole(lost, valid, tunnel)
        assert res.ok, res.message
        assert abs(res.start_index_mm - j0) < SLIDE_TOL_MM
        assert res.n_gratings == full.n_gratings - n_lost
        assert abs(_wrap(res.roll_rad - full.roll_rad)) < 1e-3


def test_slide_error_grows_smoothly_with_noise() -> None:
    # 3.9e-5 /mm per component is what 2 pm of wavelength noise gives (P = pinv(A)).
    sigmas = [0.0, 2e-5, 5e-5, 1e-4, 2e-4]
    rng = np.random.default_rng(7)
    mean_error = []
    for sigma in sigmas:
        errors = []
        for digit in ("thumb", "middle", "pinky"):
            tunnel = GLOVE.tunnel(digit)
            j0 = sum(tunnel.search_range) // 2
            fiber_pts = extend_polyline(tunnel.points_mm, j0)
            k = _measure(fiber_pts, _n1(fiber_pts, 2.0))
            for _ in range(15):
                noisy = k + rng.normal(0.0, sigma, k.shape)
                res = _whole(noisy, ALL_VALID, tunnel)
                assert res.ok, res.message
                errors.append(abs(res.start_index_mm - j0))
        mean_error.append(float(np.mean(errors)))
        assert max(errors) < 1.0  # no jump to another minimum at these levels
    assert mean_error[0] < 0.02
    # Grows with sigma, and no faster than about linearly (x2.5 steps in sigma).
    assert all(b >= a - 0.01 for a, b in zip(mean_error, mean_error[1:], strict=False))
    assert all(b <= 3.0 * a + 0.03 for a, b in zip(mean_error, mean_error[1:], strict=False))


def test_a_table_gives_the_specs_start_also_after_an_alignment() -> None:
    tunnel = GLOVE.tunnel("middle")
    fiber_pts = extend_polyline(tunnel.points_mm, 30)
    k = _measure(fiber_pts, _n1(fiber_pts, -1.0))
    from scipy.spatial.transform import Rotation

    alignment = (Rotation.from_rotvec([0.02, -0.03, 0.01]).as_matrix(), np.array([0.5, -0.2, 0.3]))
    res_spec = _whole(k, ALL_VALID, tunnel)
    for table in (build_tunnel_table(tunnel, 3), build_tunnel_table(tunnel, 3, alignment)):
        res = _whole(k, ALL_VALID, table)
        assert res.ok and res.start_index_mm == res_spec.start_index_mm == 30.0
        assert res.searched_range == (float(tunnel.search_range[0]), float(tunnel.search_range[1]))


def test_window_narrows_the_search() -> None:
    tunnel = GLOVE.tunnel("index")
    fiber_pts = extend_polyline(tunnel.points_mm, 50)
    k = _measure(fiber_pts, _n1(fiber_pts, 0.0))
    res = _whole(k, ALL_VALID, tunnel, window=(45.0, 55.0))
    assert res.ok and res.windowed and res.start_index_mm == 50.0
    assert res.starts_mm[0] == pytest.approx(45.0) and res.starts_mm[-1] == pytest.approx(55.0)
    assert res.cost.shape == res.starts_mm.shape == res.gratings_used.shape
    off = _whole(k, ALL_VALID, tunnel, window=(60.0, 70.0))
    assert off.ok and off.start_index_mm >= 60.0  # the window's best, not the truth
    assert off.cost_per_mm > 10 * res.cost_per_mm


def _nan_in_valid() -> tuple[np.ndarray, np.ndarray]:
    k = np.full((FIBER.n_gratings, 2), 0.01)
    k[5, 1] = np.nan
    return k, ALL_VALID


def _two_valid() -> tuple[np.ndarray, np.ndarray]:
    valid = np.zeros(FIBER.n_gratings, dtype=bool)
    valid[[10, 11]] = True
    return np.full((FIBER.n_gratings, 2), 0.01), valid


def _valid_only_past_the_tunnel() -> tuple[np.ndarray, np.ndarray]:
    # The index tunnel (93 mm, start <= 76) never reaches the three distal gratings.
    valid = np.zeros(FIBER.n_gratings, dtype=bool)
    valid[:3] = True
    return np.full((FIBER.n_gratings, 2), 0.01), valid


@pytest.mark.parametrize(
    ("make", "kwargs", "needle"),
    [
        (_nan_in_valid, {}, "non-finite"),
        (_two_valid, {}, "2 valid grating(s)"),
        (_valid_only_past_the_tunnel, {}, "no candidate start"),
        (lambda: (np.zeros((25, 2)), ALL_VALID), {}, "need k1k2"),
        (lambda: (np.zeros((26, 2)), ALL_VALID.astype(int)), {}, "need k1k2"),
        (lambda: (np.zeros((26, 2)), ALL_VALID), {"window": (200.0, 210.0)}, "empty search"),
        (lambda: (np.zeros((26, 2)), ALL_VALID), {"step_mm": 0.0}, "step_mm"),
        (lambda: ("k", ALL_VALID), {}, "not a numeric array"),
    ],
)
def test_failures_are_returned_not_raised(
    make: Callable[[], tuple[object, object]], kwargs: dict[str, object], needle: str
) -> None:
    k, valid = make()
    res = register_gratings(k, valid, FIBER, GLOVE.tunnel("index"), **kwargs)  # type: ignore[arg-type]
    assert not res.ok and res.status == "failed"
    assert needle in res.message
    assert math.isnan(res.start_index_mm) and math.isnan(res.roll_rad) and res.n_gratings == 0
