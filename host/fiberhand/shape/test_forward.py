"""Forward model (curve -> Bishop curvature -> wavelengths) against analytic curves."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.glove import FiberSpec
from fiberhand.shape import (
    curvature_from_curve,
    integrate_bishop,
    wavelengths_from_curvature,
    wavelengths_from_curve,
)
from fiberhand.shape.analytic import helix, planar_arc, points_at_arclength, random_smooth_curve

RNG_POSE = Rotation.from_euler("zyx", [40.0, -25.0, 70.0], degrees=True).as_matrix()
OFFSET = np.array([12.0, -3.0, 40.0])


def posed(points: np.ndarray) -> np.ndarray:
    """The curve moved to an arbitrary pose (the forward model must not care)."""
    moved: np.ndarray = points @ RNG_POSE.T + OFFSET
    return moved


def test_analytic_helix_oracle_is_consistent() -> None:
    # Unit speed, starts at the origin along +x, initial curvature vector kappa N(0).
    s = np.linspace(0.0, 5.0, 50001)
    pts, k = helix(0.04, 0.01, s, phase_rad=0.7)
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), s[1] - s[0],
                               rtol=1e-8)
    np.testing.assert_allclose(pts[0], 0.0, atol=1e-12)
    h = s[1] - s[0]
    accel = (pts[2] - 2 * pts[1] + pts[0]) / h**2
    np.testing.assert_allclose(accel[1:], k[0], atol=1e-6)


@pytest.mark.parametrize("phase", [0.0, 0.7, -2.0])
def test_helix_curvature_non_arclength_sampling(phase: float) -> None:
    kappa, tau = 0.04, 0.01
    t = np.linspace(0.0, 1.0, 900)
    s_true = 260.0 * (t + 0.05 * np.sin(2 * np.pi * t))  # monotone, non-uniform
    pts, _ = helix(kappa, tau, s_true, phase)
    # In the local frame N1(0) = +y; posing the curve moves N1(0) to RNG_POSE[:, 1].
    cc = curvature_from_curve(posed(pts), RNG_POSE[:, 1])
    s = cc.arclength_mm
    np.testing.assert_allclose(s[cc.input_index], s_true, atol=1e-6)
    theta = tau * s + phase
    ref = kappa * np.column_stack([np.cos(theta), np.sin(theta)])
    assert np.abs(cc.k1k2 - ref).max() < 2e-5  # ~5e-4 of kappa; spline fit of 0.3 mm samples
    inner = (s > 5.0) & (s < 255.0)
    assert np.abs(cc.k1k2[inner] - ref[inner]).max() < 2e-6
    gram = np.stack([cc.tangent, cc.n1, cc.n2], axis=1)
    np.testing.assert_allclose(np.linalg.det(gram), 1.0, atol=1e-12)


@pytest.mark.parametrize("radius", [15.0, 60.0, np.inf])
@pytest.mark.parametrize("bend_deg", [0.0, 120.0, 300.0])
def test_arc_curvature(radius: float, bend_deg: float) -> None:
    s = np.linspace(0.0, 260.0, 521)
    pts, k = planar_arc(radius, np.radians(bend_deg), s)
    cc = curvature_from_curve(posed(pts), RNG_POSE[:, 1])
    err = np.linalg.norm(cc.k1k2 - k[0], axis=1)
    kappa = 1.0 / radius
    # Spline fit of 0.5 mm samples: relative error ~ (kappa h)^2, worst at the ends.
    assert err.max() <= 1e-3 * kappa + 1e-10
    inner = (cc.arclength_mm > 5.0) & (cc.arclength_mm < 255.0)
    assert err[inner].max() <= 2e-4 * kappa + 1e-10


def test_roll_rotates_curvature() -> None:
    samples, _, _ = random_smooth_curve(11)
    base = curvature_from_curve(samples, [0.0, 0.0, 1.0])
    a, b = base.n1[0], base.n2[0]
    alpha = 0.9
    rolled = curvature_from_curve(samples, np.cos(alpha) * a + np.sin(alpha) * b)
    c, s = np.cos(alpha), np.sin(alpha)
    k1, k2 = base.k1k2.T
    np.testing.assert_allclose(rolled.k1k2, np.column_stack([c * k1 + s * k2, -s * k1 + c * k2]),
                               atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dense_integration_of_forward_curvature_reproduces_curve(seed: int) -> None:
    samples, fine, fine_s = random_smooth_curve(seed)
    n1 = np.array([0.3, 1.0, 0.2])
    cc = curvature_from_curve(samples, n1)
    s = np.arange(0.0, 250.0 + 1e-9, 0.1)
    got, _ = integrate_bishop(cc.k1k2_at(s), 0.1)
    ref = points_at_arclength(fine, fine_s, s, n1)
    assert np.linalg.norm(got - ref, axis=1).max() < 0.01


def test_helix_wavelengths_match_analytic(fiber: FiberSpec) -> None:
    s = np.linspace(0.0, 251.0, 1200)
    pts, _ = helix(0.04, 0.01, s, 0.3)
    lam = wavelengths_from_curve(posed(pts), RNG_POSE[:, 1], fiber, temperature_delta_k=5.0,
                                 axial_strain=1e-4)
    _, k = helix(0.04, 0.01, fiber.grating_arclength_mm, 0.3)
    ref = wavelengths_from_curvature(k, fiber, 5.0, 1e-4)
    assert lam.shape == (3, fiber.n_gratings)
    assert np.abs(lam - ref).max() < 0.1  # pm; 1 pm ~ 1 microstrain


def test_thermal_shift_is_common_to_all_cores(fiber: FiberSpec) -> None:
    s = np.linspace(0.0, 251.0, 600)
    pts, _ = planar_arc(30.0, 0.5, s)
    cold = wavelengths_from_curve(pts, [0.0, 1.0, 0.0], fiber)
    warm = wavelengths_from_curve(pts, [0.0, 1.0, 0.0], fiber, temperature_delta_k=20.0)
    np.testing.assert_allclose(warm - cold, np.broadcast_to(
        fiber.thermal_coeff_per_k * fiber.bragg_nominal_pm * 20.0, cold.shape), atol=1e-6)


def test_bad_curves_raise(fiber: FiberSpec) -> None:
    s = np.linspace(0.0, 200.0, 400)
    short, _ = planar_arc(50.0, 0.0, s)
    with pytest.raises(ValueError, match="long"):
        wavelengths_from_curve(short, [0.0, 1.0, 0.0], fiber)
    line, _ = planar_arc(np.inf, 0.0, np.linspace(0.0, 300.0, 400))
    with pytest.raises(ValueError, match="parallel"):
        curvature_from_curve(line, [2.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="distinct"):
        curvature_from_curve(np.vstack([line[:5], line[4:]]), [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        curvature_from_curve(line[:, :2], [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        curvature_from_curve(line[:3], [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        curvature_from_curve(np.where(line == line[7], np.nan, line), [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="initial_n1"):
        curvature_from_curve(line, [0.0, 1.0])
    cc = curvature_from_curve(line, [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="lie in"):
        cc.k1k2_at([301.0])


def test_point_at_follows_the_helix_by_arc_length() -> None:
    # 1 mm samples of an analytic helix; the spline's points at arc s are the helix's
    # points at s to the spline's O(h^4 |x''''|) (kappa 0.04, h = 1: ~1e-7 mm).
    s = np.arange(0.0, 101.0)
    pts, _ = helix(0.04, 0.01, s)
    curve = curvature_from_curve(posed(pts), [0.0, 0.0, 1.0])
    at = np.linspace(0.0, 99.9, 37)
    exact, _ = helix(0.04, 0.01, at)
    np.testing.assert_allclose(curve.point_at(at), posed(exact), atol=1e-5)
    np.testing.assert_allclose(curve.points_mm[curve.input_index], posed(pts), atol=1e-12)
    with pytest.raises(ValueError, match="arc lengths"):
        curve.point_at(101.0)
