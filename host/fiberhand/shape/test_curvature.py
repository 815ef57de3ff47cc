"""Per-grating curvature solve, sign conventions and the spline operator."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from fiberhand.glove import FiberSpec
from fiberhand.shape import (
    curvature_from_wavelengths,
    curvature_lsq_matrix,
    interpolation_matrix,
    reconstruct_shape,
    spline_matrix,
    strain_from_wavelengths,
    wavelengths_from_curvature,
)


def test_lsq_matches_numpy_lstsq_on_random_data(fiber: FiberSpec) -> None:
    rng = np.random.default_rng(1)
    lam = fiber.bragg_nominal_pm + rng.normal(scale=800.0, size=(3, fiber.n_gratings))
    got = curvature_from_wavelengths(lam, fiber)
    # Independent build of the model: eps_i = c - r (k1 cos phi_i + k2 sin phi_i).
    phi = fiber.core_angles_rad
    r = fiber.core_offset_mm
    a = np.column_stack([np.ones(3), -r * np.cos(phi), -r * np.sin(phi)])
    eps = (lam - fiber.bragg_nominal_pm) / (fiber.strain_gauge_factor * fiber.bragg_nominal_pm)
    ref, *_ = np.linalg.lstsq(a, eps, rcond=None)
    np.testing.assert_allclose(got.common_mode_strain, ref[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got.k1k2_per_mm, ref[1:].T, rtol=1e-12, atol=1e-13)
    assert not got.missing.any()


def test_lsq_matrix_with_unequally_spaced_cores(fiber: FiberSpec) -> None:
    fiber = replace(fiber, core_angles_rad=np.radians([10.0, 100.0, 250.0]))
    p = curvature_lsq_matrix(fiber)
    rng = np.random.default_rng(2)
    eps = rng.normal(scale=1e-3, size=(3, 5))
    phi = fiber.core_angles_rad
    a = np.column_stack([np.ones(3), -0.035 * np.cos(phi), -0.035 * np.sin(phi)])
    np.testing.assert_allclose(p @ eps, np.linalg.lstsq(a, eps, rcond=None)[0], rtol=1e-10)


def test_collinear_cores_are_rejected(fiber: FiberSpec) -> None:
    bad = replace(fiber, core_angles_rad=np.radians([0.0, 180.0, 0.0]))
    with pytest.raises(ValueError, match="cannot resolve"):
        curvature_lsq_matrix(bad)


def test_bending_towards_core0_compresses_core0(fiber: FiberSpec) -> None:
    phi0 = fiber.core_angles_rad[0]
    k = np.tile(0.02 * np.array([np.cos(phi0), np.sin(phi0)]), (fiber.n_gratings, 1))
    lam = wavelengths_from_curvature(k, fiber)
    shift = lam - fiber.bragg_nominal_pm
    assert np.all(shift[0] < 0.0)  # core 0 on the inside of the bend: shorter
    assert np.all(shift[1:] > 0.0)
    # Core 0 at -r strain: eps_0 = -r |k|.
    np.testing.assert_allclose(strain_from_wavelengths(lam, fiber)[0], -0.035 * 0.02, rtol=1e-12)


def test_core0_compressed_reconstructs_bend_towards_core0(fiber: FiberSpec) -> None:
    # Build readings by hand: core 0 short, cores 1 and 2 long by half as much.
    eps = 5e-4 * np.array([-1.0, 0.5, 0.5])[:, None] * np.ones(fiber.n_gratings)
    lam = fiber.bragg_nominal_pm * (1.0 + fiber.strain_gauge_factor * eps)
    result = reconstruct_shape(lam, fiber)
    k = result.grating_k1k2
    np.testing.assert_allclose(k[:, 1], 0.0, atol=1e-12)
    assert np.all(k[:, 0] > 0.0)  # towards +N1 = direction of core 0 (phi_0 = 0)
    assert result.points is not None
    tip = result.points[-1]
    assert tip[1] > 1.0 and abs(tip[2]) < 1e-9  # the fiber bends towards +y (N1)


def test_common_mode_removed_exactly(fiber: FiberSpec) -> None:
    rng = np.random.default_rng(3)
    k = rng.normal(scale=0.02, size=(fiber.n_gratings, 2))
    dt = rng.normal(scale=10.0, size=fiber.n_gratings)
    axial = rng.normal(scale=3e-4, size=fiber.n_gratings)
    got = curvature_from_wavelengths(wavelengths_from_curvature(k, fiber, dt, axial), fiber)
    np.testing.assert_allclose(got.k1k2_per_mm, k, atol=1e-12)
    expected_common = axial + fiber.thermal_coeff_per_k * dt / fiber.strain_gauge_factor
    np.testing.assert_allclose(got.common_mode_strain, expected_common, atol=1e-15)


def test_nan_core_marks_grating_missing(fiber: FiberSpec) -> None:
    lam = wavelengths_from_curvature(np.zeros((fiber.n_gratings, 2)), fiber)
    lam[2, 7] = np.nan
    got = curvature_from_wavelengths(lam, fiber)
    assert got.missing.tolist() == [i == 7 for i in range(fiber.n_gratings)]
    assert np.all(np.isnan(got.k1k2_per_mm[7])) and np.isnan(got.common_mode_strain[7])
    assert np.all(np.isfinite(np.delete(got.k1k2_per_mm, 7, axis=0)))


@pytest.mark.parametrize("bad, match", [
    (np.zeros((2, 26)), "shape"),
    (np.zeros((3, 25)), "shape"),
    (np.zeros((26, 3)), "shape"),
    (np.array(["a"] * 78).reshape(3, 26), "numeric"),
    (np.full((3, 26), 1 + 1j), "numeric"),
])
def test_bad_wavelength_arrays_raise(fiber: FiberSpec, bad: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        curvature_from_wavelengths(bad, fiber)


def test_inf_and_wrong_units_raise(fiber: FiberSpec) -> None:
    lam = fiber.bragg_nominal_pm * np.ones((3, 1))
    lam[1, 3] = np.inf
    with pytest.raises(ValueError, match="inf"):
        curvature_from_wavelengths(lam, fiber)
    with pytest.raises(ValueError, match="in pm"):
        curvature_from_wavelengths(fiber.bragg_nominal_pm * np.ones((3, 1)) * 1e-3, fiber)


def test_interpolation_matrix_equals_cubic_spline(fiber: FiberSpec) -> None:
    w = interpolation_matrix(fiber)
    assert w.shape == (fiber.n_points, fiber.n_gratings)
    rng = np.random.default_rng(4)
    values = rng.normal(size=(fiber.n_gratings, 2))
    s = fiber.grating_arclength_mm
    order = np.argsort(s)
    ref = CubicSpline(s[order], values[order], axis=0, bc_type="not-a-knot")(
        np.arange(fiber.n_points) * fiber.spacing_mm)
    np.testing.assert_allclose(w @ values, ref, atol=1e-12)
    # Interpolates: at a grating's shape index the row is that grating's unit vector.
    np.testing.assert_allclose(w[fiber.grating_shape_index], np.eye(fiber.n_gratings), atol=1e-12)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)  # reproduces constants


def test_interpolation_matrix_is_a_private_copy(fiber: FiberSpec) -> None:
    w = interpolation_matrix(fiber)
    w[:] = 0.0
    assert interpolation_matrix(fiber).sum() == pytest.approx(fiber.n_points)


def test_spline_matrix_rejects_repeated_knots() -> None:
    with pytest.raises(ValueError, match="distinct"):
        spline_matrix([0.0, 1.0, 1.0, 2.0], [0.5])
