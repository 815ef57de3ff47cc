"""fiber_to_marker_mm and keypoint_errors against analytic geometry and constructed data."""

from __future__ import annotations

import numpy as np
import pytest

from fiberhand.evaluation import (
    TIP_INDEX,
    closest_point_distance_mm,
    fiber_to_marker_mm,
    keypoint_errors,
)
from fiberhand.handmodel import DIGITS, LANDMARK_INDEX, N_LANDMARKS


def _line_fiber() -> np.ndarray:
    # 251 samples 1 mm apart along a skew direction through an offset origin.
    u = np.array([2.0, -1.0, 0.5])
    u /= np.linalg.norm(u)
    return np.array([10.0, 5.0, -3.0]) + np.arange(251.0)[:, None] * u


def _perp(u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    v -= v.dot(u) * u
    return v / np.linalg.norm(v)


def test_line_perpendicular_offsets_exact() -> None:
    fiber = _line_fiber()
    u = fiber[1] - fiber[0]
    rng = np.random.default_rng(0)
    arcs = np.array([12.37, 80.5, 199.91])  # between samples
    offsets = np.array([2.5, 4.0, 7.25])
    markers = np.array(
        [fiber[0] + s * u + o * _perp(u, rng) for s, o in zip(arcs, offsets, strict=True)]
    )
    np.testing.assert_allclose(closest_point_distance_mm(fiber, markers), offsets, atol=1e-12)
    res = fiber_to_marker_mm({"index": fiber}, {"index": markers})
    assert res.valid.tolist() == [False, True, False, False, False]
    assert res.mean_mm == pytest.approx(offsets.mean(), abs=1e-12)
    np.testing.assert_allclose(res.marker_mm[1], offsets, atol=1e-12)


def test_beyond_the_end_is_distance_to_the_end() -> None:
    fiber = _line_fiber()
    u = fiber[1] - fiber[0]
    marker = fiber[-1] + 3.0 * u + 4.0 * _perp(u, np.random.default_rng(1))
    assert closest_point_distance_mm(fiber, marker[None])[0] == pytest.approx(5.0, abs=1e-12)


def test_circle_fiber() -> None:
    radius, n = 40.0, 2001
    phi = np.linspace(0.0, np.pi, n)
    fiber = np.stack([radius * np.cos(phi), radius * np.sin(phi), np.zeros(n)], axis=1)
    # Radially outward from a vertex: the vertex is the closest point, exactly.
    k = np.array([100, 777, 1500])
    delta = np.array([1.0, 3.5, 6.0])
    at_vertex = fiber[k] * (1.0 + delta / radius)[:, None]
    np.testing.assert_allclose(closest_point_distance_mm(fiber, at_vertex), delta, atol=1e-12)
    # Anywhere else, off the plane too: distance to the circle sqrt((rho-R)^2 + z^2),
    # up to the polygon's sagitta R (1 - cos(dphi / 2)).
    sagitta = radius * (1.0 - np.cos(np.pi / (n - 1) / 2.0))
    a = np.array([0.3, 1.234, 2.9])
    rho = radius + np.array([2.0, -3.0, 5.0])
    z = np.array([1.5, -2.0, 0.0])
    pts = np.stack([rho * np.cos(a), rho * np.sin(a), z], axis=1)
    expect = np.hypot(rho - radius, z)
    got = closest_point_distance_mm(fiber, pts)
    assert np.all(np.abs(got - expect) <= sagitta + 1e-12)
    assert sagitta < 1e-4


def test_exact_against_dense_sampling_on_a_hairpin() -> None:
    # A U-shaped fiber: the nearest sample and its neighbours are on one leg;
    # the closest point lies mid-segment on the other.
    a = np.stack([np.arange(61.0), np.zeros(61), np.zeros(61)], axis=1)  # dense leg, y = 0
    b = np.array([[63.0, 4.0, 0.0], [33.0, 4.0, 0.0], [3.0, 4.0, 0.0]])  # sparse leg, y = 4
    fiber = np.vstack([a, b])
    marker = np.array([[18.0, 2.2, 0.0]])  # nearest sample (18, 0, 0) at 2.2 mm; leg b at 1.8
    dense = np.vstack([np.linspace(p, q, 2001) for p, q in zip(fiber[:-1], fiber[1:], strict=True)])
    oracle = np.min(np.linalg.norm(dense - marker, axis=1))
    assert closest_point_distance_mm(fiber, marker)[0] == pytest.approx(oracle, abs=1e-6)
    assert closest_point_distance_mm(fiber, marker)[0] == pytest.approx(1.8, abs=1e-12)


def test_digit_validity_and_averaging() -> None:
    fiber = _line_fiber()
    u = fiber[1] - fiber[0]
    rng = np.random.default_rng(5)
    fibers: list[np.ndarray | None] = [fiber] * 5
    markers = []
    for d in range(5):
        offs = np.array([1.0, 2.0, 3.0, 4.0][: 4 if d == 0 else 3]) * (d + 1)
        markers.append(np.array([fiber[0] + (20.0 + 30 * i) * u + o * _perp(u, rng)
                                 for i, o in enumerate(offs)]))
    markers[2][1] = np.nan  # middle: one marker occluded -> the digit does not count
    fibers[4] = None  # pinky: registration failed
    res = fiber_to_marker_mm(fibers, markers)
    assert res.valid.tolist() == [True, True, False, True, False]
    per = [2.5, 2.0 * 2, np.nan, 2.0 * 4, np.nan]
    np.testing.assert_allclose(res.per_digit_mm, per, atol=1e-12)
    # Mean over digits of per-digit means (not over all markers pooled).
    assert res.mean_mm == pytest.approx((2.5 + 4.0 + 8.0) / 3.0, abs=1e-12)
    assert np.isfinite(res.marker_mm[2][0]) and np.isnan(res.marker_mm[2][1])
    none = fiber_to_marker_mm([None] * 5, markers)
    assert np.isnan(none.mean_mm) and not none.valid.any()


def test_keypoint_errors_constructed() -> None:
    rng = np.random.default_rng(0)
    ref = rng.normal(0.0, 50.0, (N_LANDMARKS, 3))
    err = np.arange(1.0, N_LANDMARKS + 1.0)  # landmark i off by i + 1 mm
    est = ref + err[:, None] * np.array([0.6, 0.0, 0.8])
    full = keypoint_errors(est, ref)
    np.testing.assert_allclose(full.landmark_mm, err, atol=1e-9)
    assert full.mkpe_mm == pytest.approx(err.mean())
    tips = err[list(TIP_INDEX)]
    assert full.fmkpe_mm == pytest.approx(tips.mean())
    np.testing.assert_allclose(full.per_finger_tip_mm, tips)

    valid = np.array([True, False, True, True, False])  # index and pinky markers occluded
    part = keypoint_errors(est, ref, valid)
    joints = ("mcp", "pip", "dip", "tip")
    drop = [LANDMARK_INDEX[f"{d}_{j}"] for d in ("index", "pinky") for j in joints]
    keep = np.setdiff1d(np.arange(N_LANDMARKS), drop)
    assert part.mkpe_mm == pytest.approx(err[keep].mean())
    assert part.used[LANDMARK_INDEX["wrist"]] and part.used[LANDMARK_INDEX["palm_centre"]]
    assert part.fmkpe_mm == pytest.approx(tips[valid].mean())
    assert np.isnan(part.per_finger_tip_mm[[1, 4]]).all()
    none = keypoint_errors(est, ref, np.zeros(5, dtype=bool))
    assert np.isnan(none.fmkpe_mm)
    assert none.mkpe_mm == pytest.approx(err[:2].mean())  # wrist and palm centre only
    assert DIGITS[0] == "thumb" and TIP_INDEX[0] == LANDMARK_INDEX["thumb_tip"]
