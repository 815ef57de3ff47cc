"""Algorithm 1 on synthetic fibers that contain the tunnel at a known offset."""

from __future__ import annotations

import numpy as np
import pytest

from fiberhand.glove.description import DIGITS, TunnelSpec, load_glove
from fiberhand.registration import (
    TunnelTable,
    build_tunnel_table,
    build_tunnel_tables,
    curvature_match_cost,
    discrete_curvature,
    register_fiber,
    upsample,
)
from fiberhand.registration._synthetic import SyntheticTunnel, extend_polyline, random_rigid

ANGLE_TOL_DEG = 0.05
POS_TOL_MM = 0.05


def _table(tunnel: SyntheticTunnel, m: int, margin: int = 5) -> TunnelTable:
    spec = TunnelSpec("index", tunnel.points_hub(), (margin, 251 - tunnel.n_points - margin))
    return build_tunnel_table(spec, m)


def _angle_deg(r_a: np.ndarray, r_b: np.ndarray) -> float:
    c = (np.trace(r_a.T @ r_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _check_recovery(fiber_hub: np.ndarray, table: TunnelTable, j0: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    r_l, t_l = random_rigid(rng)  # hub -> fiber-local
    fiber_local = fiber_hub @ r_l.T + t_l
    res = register_fiber(fiber_local, table)
    m = table.multiplier
    assert res.ok, res.message
    assert res.start_index == j0 * m
    assert res.start_index_mm == j0
    # expected local -> hub: the inverse of (r_l, t_l)
    assert _angle_deg(res.rotation, r_l.T) < ANGLE_TOL_DEG
    assert np.linalg.norm(res.translation_mm - (-r_l.T @ t_l)) < POS_TOL_MM
    assert res.fiber_hub_mm.shape == fiber_hub.shape
    assert np.max(np.linalg.norm(res.fiber_hub_mm - fiber_hub, axis=1)) < POS_TOL_MM
    assert np.linalg.det(res.rotation) == pytest.approx(1.0, abs=1e-12)
    assert res.rmse_mm == pytest.approx(np.sqrt(res.ssr_mm2 / table.n_points))
    assert res.rmse_mm < 1e-3
    assert j0 * m in res.candidates.tolist()


@pytest.mark.parametrize("m", [1, 3])
@pytest.mark.parametrize("n_tunnel", [30, 70, 110])
def test_recovers_known_offset_and_transform(m: int, n_tunnel: int) -> None:
    tunnel = SyntheticTunnel(n_tunnel, seed=n_tunnel)
    table = _table(tunnel, m)
    lo, hi = 5, 251 - n_tunnel - 5
    for k, j0 in enumerate([lo, lo + 1, (lo + hi) // 2, hi - 7, hi]):
        _check_recovery(tunnel.fiber_hub(j0), table, j0, seed=1000 * m + 10 * n_tunnel + k)


def test_cost_curve_has_its_zero_at_the_true_offset() -> None:
    tunnel = SyntheticTunnel(60, seed=3)
    table = _table(tunnel, 3)
    j0 = 77
    res = register_fiber(tunnel.fiber_hub(j0), table)
    lo, hi = res.searched_range
    assert (lo, hi) == table.search_range and res.cost.shape == (hi - lo + 1,)
    k = j0 * 3 - lo
    assert int(np.argmin(res.cost)) == k
    # not 0: the tunnel spline's not-a-knot ends differ slightly from the fiber's spline
    assert res.cost[k] < 1e-2 * np.median(res.cost)
    # the curve is the sliding RMSE, recomputed by hand on the upsampled fiber
    kf = discrete_curvature(upsample(tunnel.fiber_hub(j0), 3))
    n_k = table.curvature_per_mm.size
    j = lo + 40
    assert res.cost[40] == pytest.approx(
        np.sqrt(np.mean((kf[j : j + n_k] - table.curvature_per_mm) ** 2)), rel=1e-12)
    assert res.candidate_ssr_mm2.shape == res.candidates.shape
    assert res.ssr_mm2 == res.candidate_ssr_mm2.min()


def test_window_containing_the_answer_gives_the_full_answer() -> None:
    tunnel = SyntheticTunnel(50, seed=4)
    table = _table(tunnel, 3)
    fiber = tunnel.fiber_hub(100) @ random_rigid(np.random.default_rng(4))[0].T
    full = register_fiber(fiber, table)
    win = register_fiber(fiber, table, (300 - 15, 300 + 15))
    assert win.ok and win.windowed and not full.windowed
    assert win.searched_range == (285, 315)
    assert win.start_index == full.start_index == 300
    assert np.array_equal(win.rotation, full.rotation)
    assert np.array_equal(win.translation_mm, full.translation_mm)


def test_registers_against_the_quantised_table() -> None:
    tunnel = SyntheticTunnel(80, seed=5)
    table = _table(tunnel, 3).quantized()
    _check_recovery(tunnel.fiber_hub(60), table, 60, seed=5)


@pytest.mark.parametrize(
    ("points", "needle"),
    [
        (np.zeros((251, 2)), "shape"),
        (np.zeros(753), "shape"),
        (np.full((251, 3), np.nan), "non-finite"),
        ("not numbers", "numeric"),
        (np.zeros((3, 3)), "at least 4"),
        (np.zeros((100, 3)), "too short"),
    ],
)
def test_bad_input_fails_with_a_clear_status(points: object, needle: str) -> None:
    table = _table(SyntheticTunnel(40, seed=6), 3)
    res = register_fiber(points, table)  # type: ignore[arg-type]
    assert res.status == "failed" and not res.ok
    assert needle in res.message
    assert res.start_index == -1 and np.all(np.isnan(res.rotation))


def test_one_bad_point_and_empty_window_fail() -> None:
    tunnel = SyntheticTunnel(40, seed=7)
    table = _table(tunnel, 3)
    fiber = tunnel.fiber_hub(50)
    fiber[123, 1] = np.inf
    res = register_fiber(fiber, table)
    assert not res.ok and "1 non-finite" in res.message
    res = register_fiber(tunnel.fiber_hub(50), table, (1000, 1100))
    assert not res.ok and "empty search range" in res.message


@pytest.mark.parametrize("m", [1, 3])
def test_recovers_real_tunnels(m: int) -> None:
    glove = load_glove()
    tables = build_tunnel_tables(glove, m)
    for i, digit in enumerate(DIGITS):
        spec = glove.tunnel(digit)
        lo, hi = spec.search_range
        for k, j0 in enumerate([lo, (lo + hi) // 2, hi]):
            fiber = extend_polyline(spec.points_mm, j0)
            assert np.array_equal(fiber[j0 : j0 + spec.n_points], spec.points_mm)
            _check_recovery(fiber, tables[digit], j0, seed=100 * i + k)


def test_cost_function_is_used_on_the_documented_alignment() -> None:
    # kappa_F[j : j + L - 2] belongs to fiber points j + 1 .. j + L - 2: the
    # interior of segment j .. j + L - 1, matching the template's interior.
    tunnel = SyntheticTunnel(30, seed=8)
    table = _table(tunnel, 1)
    fiber = tunnel.fiber_hub(20)
    c = curvature_match_cost(discrete_curvature(fiber), discrete_curvature(table.points_mm),
                             19, 21)
    assert c[1] < 1e-9 < min(c[0], c[2])
