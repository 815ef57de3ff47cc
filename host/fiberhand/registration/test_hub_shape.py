"""fiber_in_hub and GratingRegistrar: the fiber placed in the hub frame from its gratings.

Oracles: fibers built around a real tunnel at a known start (``_synthetic``:
the tunnel's own points, a straight run past the outlet as the simulator
lays it, a smooth analytic continuation past the entrance), read through the
forward model at the 26 gratings or at a grating every 1 mm; the rod routes
of the real glove (``fiberpath.route_fiber``), whose hub-frame points and
tunnel start are known; scipy's not-a-knot spline for the lost-grating fill.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from fiberhand.fiberpath import root_for_placement, route_fiber
from fiberhand.glove import HUB_BORE_LENGTH_MM, FiberSpec, TunnelSpec
from fiberhand.glove.description import DIGITS, load_glove
from fiberhand.handmodel import forward, neutral_pose, scale_hand
from fiberhand.registration import (
    GratingRegistrar,
    GratingRegistration,
    HubShape,
    build_tunnel_table,
    fiber_in_hub,
    register_gratings,
    tunnel_bishop,
)
from fiberhand.registration._synthetic import extend_polyline
from fiberhand.registration.gratings import END_MARGIN_MM
from fiberhand.shape import wavelengths_from_curvature
from fiberhand.shape.forward import grating_curvature_from_curve
from fiberhand.simulator.sensor import with_tip_run

GLOVE = load_glove()
FIBER = GLOVE.fiber
#: The same fiber with a grating at every 1 mm sample: "exact curvature, densely".
DENSE = dataclasses.replace(FIBER, n_gratings=FIBER.n_points, grating_spacing_mm=1.0,
                            bragg_nominal_pm=np.full(FIBER.n_points, FIBER.bragg_nominal_pm[0]))
FRAME_S = 1.0 / 60.0


def _all_valid(fiber: FiberSpec = FIBER) -> np.ndarray:
    return np.ones(fiber.n_gratings, dtype=bool)


def _fiber(tunnel: TunnelSpec, j0: int) -> np.ndarray:
    """Hub-frame truth: straight past the outlet, the tunnel at j0, smooth beyond the entrance."""
    points = extend_polyline(tunnel.points_mm, j0)
    t0 = tunnel_bishop(tunnel.points_mm).tangent[0]
    points[:j0] = tunnel.points_mm[0] + np.outer(np.arange(j0) - j0, t0)
    return points


def _measure(points: np.ndarray, roll_rad: float, fiber: FiberSpec = FIBER) -> np.ndarray:
    t = points[1] - points[0]
    a = np.cross(t / np.linalg.norm(t), [0.3, -0.5, 0.8])
    a /= np.linalg.norm(a)
    n1 = math.cos(roll_rad) * a + math.sin(roll_rad) * np.cross(t / np.linalg.norm(t), a)
    return grating_curvature_from_curve(with_tip_run(points), n1, fiber, max_step_mm=0.1)


def _place(k: np.ndarray, valid: np.ndarray, tunnel: TunnelSpec, fiber: FiberSpec = FIBER,
           *, bore: bool = False, **kwargs: float) -> HubShape:
    """``bore=False``: the synthetic fibers, which follow the tunnel to its entrance (no bore);
    True: the glove's defaults (the bore), for the rod routes."""
    if bore:
        return fiber_in_hub(k, valid, fiber, tunnel, register_gratings(k, valid, fiber, tunnel),
                            **kwargs)
    reg = register_gratings(k, valid, fiber, tunnel, entrance_margin_mm=END_MARGIN_MM)
    return fiber_in_hub(k, valid, fiber, tunnel, reg, bore_mm=0.0, **kwargs)


@pytest.mark.parametrize("digit", DIGITS)
def test_exact_dense_curvature_reproduces_the_fiber(digit: str) -> None:
    # A grating every 1 mm and no margin: all that is left is the 1 mm Bishop steps
    # of the free part (mean-of-ends curvature) and the forward model's spline,
    # measured 0.0012-0.0034 mm at worst over these 15 fibers.
    tunnel = GLOVE.tunnel(digit)
    lo, hi = tunnel.search_range
    for j0 in (lo, (lo + hi) // 2, hi):
        truth = _fiber(tunnel, j0)
        k = _measure(truth, 0.7, DENSE)
        res = _place(k, _all_valid(DENSE), tunnel, DENSE, margin_mm=0.0)
        assert res.ok and res.status == "ok", res.message
        assert res.start_index_mm == j0
        error = np.linalg.norm(res.fiber_hub_mm - truth, axis=1)
        assert error.max() < 0.005, (digit, j0, error.max())


@pytest.mark.parametrize("digit", DIGITS)
def test_26_gratings_tunnel_exact_tip_measured(digit: str) -> None:
    # Up to the entrance the fiber is the tunnel and its straight outlet run: exact
    # (the slide is exact on an integer start). Past it the 26 gratings' spline
    # misses the continuation's 12 mm blend and 71 mm wave: tip 0.09-2.3 mm measured.
    tunnel = GLOVE.tunnel(digit)
    lo, hi = tunnel.search_range
    for j0 in (lo, (lo + hi) // 2, hi):
        truth = _fiber(tunnel, j0)
        res = _place(_measure(truth, -2.0), _all_valid(), tunnel)
        assert res.ok, res.message
        n_in = math.floor(res.entrance_index_mm) + 1
        np.testing.assert_allclose(res.fiber_hub_mm[:n_in], truth[:n_in], atol=1e-6)
        assert np.linalg.norm(res.fiber_hub_mm[-1] - truth[-1]) < 2.5
        length = tunnel_bishop(tunnel.points_mm).length_mm
        assert res.entrance_index_mm == pytest.approx(j0 + length)
        # The local frame at index 0 is the outlet run's: T along it, proper rotation.
        r = res.rotation
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_array_equal(res.translation_mm, res.fiber_hub_mm[0])
        if j0 >= 1:
            run = res.fiber_hub_mm[1] - res.fiber_hub_mm[0]
            np.testing.assert_allclose(r[:, 0], run / np.linalg.norm(run), atol=1e-9)


def _rod_route(digit: str) -> tuple[np.ndarray, float]:
    placement = GLOVE.hub.placement
    hand = scale_hand(placement.reference_hand_length_mm, placement.reference_hand_breadth_mm)
    pose = forward(hand, root_for_placement(placement, neutral_pose()))
    route = route_fiber(pose, digit, GLOVE.tunnel(digit), FIBER)
    return route.points_mm, route.tunnel_start_mm


@pytest.mark.parametrize("digit", DIGITS)
def test_rod_route_inside_the_tunnel_is_exact(digit: str) -> None:
    # The simulator's world: the rod, clamped at the entrance, leaves it with a curvature
    # spike (0.05-0.12 /mm over ~2 mm). Up to the entrance the error is the slide's
    # (0.01-0.04 mm here); the tip is measured, not bounded by these tests beyond
    # sanity: 2.5-35 mm at this pose with 26 gratings (Algorithm 1: 3.1-41 mm).
    truth, start = _rod_route(digit)
    table = build_tunnel_table(GLOVE.tunnel(digit), 3)
    res = _place(_measure(truth, 1.0), _all_valid(), table, bore=True)  # type: ignore[arg-type]
    assert res.ok, res.message
    slide = abs(res.start_index_mm - start)
    assert slide < 0.1
    n_in = math.floor(res.held_index_mm) + 1
    error = np.linalg.norm(res.fiber_hub_mm - truth, axis=1)
    assert error[:n_in].max() < slide + 1e-3
    assert error[-1] < 50.0
    # With a grating every 1 mm (and no margin) the spike is sampled: the 1 mm Bishop
    # steps through it leave 0.4-3.1 mm at the tip (measured).
    dense = _place(_measure(truth, 1.0, DENSE), _all_valid(DENSE), table, DENSE,  # type: ignore[arg-type]
                   bore=True, margin_mm=0.0)
    assert np.linalg.norm(dense.fiber_hub_mm[-1] - truth[-1]) < 4.0


@pytest.mark.parametrize("digit", DIGITS)
def test_the_bore_is_measured_not_assumed(digit: str) -> None:
    # The rod tilts in the bore's last 12 mm (fiberpath, "The bore"). Taking the
    # centerline to the entrance (and matching the bore's gratings) turns that tilt into
    # the tip; measured at this pose, tip mm bore-aware / centerline: thumb 1.09 / 12.2,
    # index 3.20 / 5.50, middle 2.96 / 7.31, ring 2.48 / 11.5, pinky 3.99 / 6.86; slide
    # 0.013-0.022 / 0.013-1.08.
    truth, start = _rod_route(digit)
    table = build_tunnel_table(GLOVE.tunnel(digit), 3)
    k = _measure(truth, 1.0)
    aware = _place(k, _all_valid(), table, bore=True)  # type: ignore[arg-type]
    centerline = _place(k, _all_valid(), table)  # type: ignore[arg-type]
    assert aware.ok and centerline.ok
    assert aware.held_index_mm == pytest.approx(
        aware.entrance_index_mm - HUB_BORE_LENGTH_MM / FIBER.spacing_mm, abs=0.05)
    assert abs(aware.start_index_mm - start) < 0.05
    tip = [np.linalg.norm(r.fiber_hub_mm[-1] - truth[-1]) for r in (aware, centerline)]
    assert tip[0] < 0.7 * tip[1], tip


def test_rolling_the_fiber_frame_leaves_the_hub_fiber() -> None:
    tunnel = GLOVE.tunnel("ring")
    truth = _fiber(tunnel, 60)
    base = _place(_measure(truth, 0.0), _all_valid(), tunnel)
    for alpha in np.random.default_rng(3).uniform(-math.pi, math.pi, 5):
        res = _place(_measure(truth, alpha), _all_valid(), tunnel)
        wrapped = (res.roll_rad - base.roll_rad - alpha + math.pi) % (2 * math.pi) - math.pi
        assert abs(wrapped) < 1e-6
        np.testing.assert_allclose(res.fiber_hub_mm, base.fiber_hub_mm, atol=1e-4)
        # The local frame rolls with the fiber about the same tangent.
        np.testing.assert_allclose(res.rotation[:, 0], base.rotation[:, 0], atol=1e-12)


def test_gratings_inside_or_near_the_entrance_do_not_shape_the_free_part() -> None:
    tunnel = GLOVE.tunnel("index")
    truth = _fiber(tunnel, 40)
    k = _measure(truth, 0.3)
    base = _place(k, _all_valid(), tunnel)
    a = FIBER.grating_arclength_mm
    ignored = a <= base.entrance_index_mm + END_MARGIN_MM
    np.testing.assert_array_equal(base.free_gratings, ~ignored)
    garbage = k.copy()
    garbage[ignored] += 0.05  # would wreck a spline through them
    res = fiber_in_hub(garbage, _all_valid(), FIBER, tunnel, base.registration, bore_mm=0.0)  # type: ignore[arg-type]
    np.testing.assert_array_equal(res.fiber_hub_mm, base.fiber_hub_mm)


def test_lost_gratings_are_bridged_like_reconstruct_shape_then_fail() -> None:
    tunnel = GLOVE.tunnel("middle")
    truth = _fiber(tunnel, 42)
    k = _measure(truth, 1.3)
    full = _place(k, _all_valid(), tunnel)
    free = np.flatnonzero(full.free_gratings)  # distal first
    reg = full.registration
    assert reg is not None
    # A lost grating inside the tunnel changes nothing.
    valid = _all_valid()
    valid[20] = False
    inside = fiber_in_hub(np.where(valid[:, None], k, np.nan), valid, FIBER, tunnel, reg,
                          bore_mm=0.0)
    assert inside.status == "ok"
    np.testing.assert_array_equal(inside.fiber_hub_mm, full.fiber_hub_mm)
    # A lost free grating: the same as its value filled by the not-a-knot spline through
    # the other free gratings and the entrance knot (scipy, independently).
    lost = int(free[3])
    valid = _all_valid()
    valid[lost] = False
    res = fiber_in_hub(np.where(valid[:, None], k, np.nan), valid, FIBER, tunnel, reg, bore_mm=0.0)
    assert res.status == "interpolated" and str(lost) in res.message
    np.testing.assert_array_equal(res.missing_gratings, ~valid)
    a = FIBER.grating_arclength_mm
    c, s = math.cos(reg.roll_rad), math.sin(reg.roll_rad)
    entrance = np.array([[c, s], [-s, c]]) @ tunnel_bishop(tunnel.points_mm).k1k2[-1]
    keep = [int(g) for g in free if g != lost]
    x = np.concatenate([[res.entrance_index_mm], a[keep]])
    order = np.argsort(x)
    spline = CubicSpline(x[order], np.vstack([entrance, k[keep]])[order], bc_type="not-a-knot")
    filled = k.copy()
    filled[lost] = spline(a[lost])
    np.testing.assert_allclose(fiber_in_hub(filled, _all_valid(), FIBER, tunnel, reg,
                                            bore_mm=0.0).fiber_hub_mm,
                               res.fiber_hub_mm, atol=1e-9)
    # The policy of reconstruct_shape over the free gratings: two distal ones, 4 adjacent,
    # more than a third.
    for lose, needle in ((free[:2], "two distal"), (free[2:6], "4 adjacent"),
                         (free[::2], "more than 33%")):
        valid = _all_valid()
        valid[lose] = False
        bad = fiber_in_hub(np.where(valid[:, None], k, np.nan), valid, FIBER, tunnel, reg,
                           bore_mm=0.0)
        assert not bad.ok and needle in bad.message
        assert "past the tunnel's held point" in bad.message
        assert np.all(np.isnan(bad.fiber_hub_mm))


def test_failures_are_returned_not_raised() -> None:
    tunnel = GLOVE.tunnel("thumb")
    k = _measure(_fiber(tunnel, 30), 0.0)
    good = register_gratings(k, _all_valid(), FIBER, tunnel)
    failed_reg = register_gratings(k, np.zeros(FIBER.n_gratings, dtype=bool), FIBER, tunnel)
    off = dataclasses.replace(good, start_index_mm=-3.0)
    nan_free = k.copy()
    nan_free[0] = np.nan
    cases: list[tuple[object, object, GratingRegistration, dict[str, float], str]] = [
        (k, _all_valid(), failed_reg, {}, "registration failed"),
        (k[:25], _all_valid(), good, {}, "need k1k2"),
        (k, _all_valid().astype(int), good, {}, "need k1k2"),
        ("k", _all_valid(), good, {}, "not a numeric array"),
        (k, _all_valid(), off, {}, "not on the fiber"),
        (nan_free, _all_valid(), good, {}, "non-finite"),
        (k, _all_valid(), good, {"margin_mm": -1.0}, "margin_mm"),
        (k, _all_valid(), good, {"bore_mm": -1.0}, "bore_mm"),
        (k, _all_valid(), good, {"bore_mm": 500.0}, "tunnel"),
    ]
    for kk, valid, reg, kwargs, needle in cases:
        res = fiber_in_hub(kk, valid, FIBER, tunnel, reg, **kwargs)  # type: ignore[arg-type]
        assert not res.ok and res.status == "failed" and needle in res.message, res.message
        assert res.fiber_hub_mm.shape == (FIBER.n_points, 3) and np.all(np.isnan(res.fiber_hub_mm))
        assert math.isnan(res.start_index_mm) and np.all(np.isnan(res.rotation))


def test_registrar_windows_and_equals_the_full_search() -> None:
    tunnel = GLOVE.tunnel("index")
    reg = GratingRegistrar(tunnel, FIBER)
    for n, j0 in enumerate(range(20, 41)):  # 1 mm of slide per 60 Hz frame
        k = _measure(_fiber(tunnel, j0), 0.5)
        res = reg.register_curvature(k, _all_valid(), n * FRAME_S)
        full = _place(k, _all_valid(), tunnel, bore=True)  # the registrar's defaults
        assert res.ok and res.registration is not None
        assert res.registration.windowed == (n > 0)
        assert res.start_index_mm == full.start_index_mm == j0
        np.testing.assert_array_equal(res.fiber_hub_mm, full.fiber_hub_mm)
        if n > 0:
            assert res.registration.searched_range == (max(0.0, j0 - 9.0), j0 + 7.0)
    assert reg.counters.full_searches == 1 and reg.counters.windowed_searches == 20
    assert reg.previous_index == 40.0


def test_registrar_resets_on_gap_time_backwards_and_failure() -> None:
    tunnel = GLOVE.tunnel("index")
    near, far = _measure(_fiber(tunnel, 20), 0.0), _measure(_fiber(tunnel, 70), 0.0)
    reg = GratingRegistrar(tunnel, FIBER)
    assert reg.register_curvature(near, _all_valid(), 10.0).start_index_mm == 20.0
    assert reg.next_window(10.5) == (12.0, 28.0) and reg.next_window(10.51) is None
    jump = reg.register_curvature(far, _all_valid(), 10.51)  # after a gap: full search
    assert jump.ok and jump.start_index_mm == 70.0 and reg.counters.resets_gap == 1
    back = reg.register_curvature(near, _all_valid(), 10.0)
    assert back.start_index_mm == 20.0 and reg.counters.resets_time_backwards == 1
    lost = _all_valid()
    lost[:2] = False  # the two distal gratings: the free part fails, the frame fails
    failed = reg.register_curvature(np.where(lost[:, None], near, np.nan), lost, 10.01)
    assert not failed.ok and reg.previous_index is None and reg.counters.failures == 1
    assert not reg.register_curvature(near, _all_valid(), math.nan).ok
    assert reg.counters.failures == 2 and reg.counters.frames == 5
    assert reg.counters.relocks == reg.counters.relock_checks == 0


def test_registrar_relocks_when_the_fiber_slides_past_its_window() -> None:
    # 15 mm of slide in one frame (a recorded motion's glitch): the window [12, 28] mm
    # cannot hold the truth; its winner sits on the edge, and the full search moves it.
    tunnel = GLOVE.tunnel("index")
    near, far = _measure(_fiber(tunnel, 20), 0.0), _measure(_fiber(tunnel, 35), 0.0)
    for relock in (True, False):
        reg = GratingRegistrar(tunnel, FIBER, relock=relock)
        assert reg.register_curvature(near, _all_valid(), 0.0).start_index_mm == 20.0
        res = reg.register_curvature(far, _all_valid(), FRAME_S)
        assert res.ok and res.registration is not None
        if relock:
            assert res.start_index_mm == 35.0 and not res.registration.windowed
            assert reg.counters.relocks == reg.counters.relock_checks == 1
        else:
            assert res.start_index_mm <= 28.0 and reg.counters.relock_checks == 0


def test_registrar_from_wavelengths() -> None:
    tunnel = GLOVE.tunnel("pinky")
    table = build_tunnel_table(tunnel, 3)
    k = _measure(_fiber(tunnel, 100), -0.4)
    wl = wavelengths_from_curvature(k, FIBER)
    wl[:, 5] = np.nan  # a lost peak
    res = GratingRegistrar(table, FIBER).register(wl, 0.0)
    valid = _all_valid()
    valid[5] = False
    ref = _place(np.where(valid[:, None], k, np.nan), valid, tunnel, bore=True)
    assert res.status == ref.status == "interpolated"
    assert res.start_index_mm == ref.start_index_mm == 100.0
    np.testing.assert_allclose(res.fiber_hub_mm, ref.fiber_hub_mm, atol=1e-6)
    reg = GratingRegistrar(table, FIBER)
    bad = reg.register(wl * 1e-3, 0.0)  # nm, not pm
    assert not bad.ok and "pm" in bad.message and reg.counters.failures == 1
    with pytest.raises(ValueError):
        GratingRegistrar(table, FIBER, window_half_width_mm=0.0)
