"""End-to-end reconstruction against analytic curves, missing-grating policy, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from fiberhand.glove import FiberSpec
from fiberhand.glove.description import load_glove
from fiberhand.shape import (
    MAX_CONSECUTIVE_MISSING,
    ShapeResult,
    reconstruct_shape,
    wavelengths_from_curvature,
    wavelengths_from_curve,
)
from fiberhand.shape.analytic import helix, planar_arc, points_at_arclength, random_smooth_curve

KAPPA, TAU = 0.04, 0.01  # helix of the brief: 250 mm, curvature 0.04 /mm, torsion 0.01 /mm


def helix_case(fiber: FiberSpec, phase: float = 0.0,
               **env: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact wavelengths from the analytic Bishop curvature, and the true points."""
    s = np.arange(fiber.n_points) * fiber.spacing_mm
    points, _ = helix(KAPPA, TAU, s, phase)
    _, k = helix(KAPPA, TAU, fiber.grating_arclength_mm, phase)
    return wavelengths_from_curvature(k, fiber, **env), points


def shape(result: ShapeResult) -> np.ndarray:
    assert result.points is not None, result.message
    return result.points


@pytest.mark.parametrize("phase", [0.0, 1.3, -2.5])
def test_helix_tip_error(fiber: FiberSpec, phase: float) -> None:
    lam, truth = helix_case(fiber, phase)
    result = reconstruct_shape(lam, fiber)
    assert result.status == "ok" and result.ok
    err = np.linalg.norm(shape(result) - truth, axis=1)
    assert err[-1] < 0.05
    assert err.max() < 0.05
    np.testing.assert_allclose(shape(result)[0], 0.0, atol=0.0)


@pytest.mark.parametrize("radius", [12.0, 25.0, 60.0, 150.0, 1000.0])
@pytest.mark.parametrize("bend_deg", [0.0, 60.0, 180.0, 275.0])
def test_planar_arcs(fiber: FiberSpec, radius: float, bend_deg: float) -> None:
    s = np.arange(fiber.n_points) * fiber.spacing_mm
    truth, _ = planar_arc(radius, np.radians(bend_deg), s)
    _, k = planar_arc(radius, np.radians(bend_deg), fiber.grating_arclength_mm)
    result = reconstruct_shape(wavelengths_from_curvature(k, fiber), fiber)
    err = np.linalg.norm(shape(result) - truth, axis=1)
    assert err.max() < 1e-6  # constant curvature: exact up to rounding
    assert abs(truth[:, 2] * np.cos(np.radians(bend_deg))
               - truth[:, 1] * np.sin(np.radians(bend_deg))).max() < 1e-9  # oracle is planar


def test_straight_is_exact(fiber: FiberSpec) -> None:
    lam = fiber.bragg_nominal_pm * np.ones((3, 1))
    result = reconstruct_shape(lam, fiber)
    np.testing.assert_array_equal(shape(result),
                                  np.arange(fiber.n_points)[:, None] * [1.0, 0.0, 0.0])


def test_temperature_and_axial_strain_do_not_move_the_shape(fiber: FiberSpec) -> None:
    lam, _ = helix_case(fiber, 0.4)
    base = shape(reconstruct_shape(lam, fiber))
    warm, _ = helix_case(fiber, 0.4, temperature_delta_k=20.0)
    stretched, _ = helix_case(fiber, 0.4, axial_strain=1e-3)
    assert np.abs(warm - lam).min() > 100.0  # 20 K really shifts every peak (~200 pm)
    r_warm = reconstruct_shape(warm, fiber)
    r_stretched = reconstruct_shape(stretched, fiber)
    assert np.linalg.norm(shape(r_warm) - base, axis=1).max() < 0.01
    assert np.linalg.norm(shape(r_stretched) - base, axis=1).max() < 0.01
    expected = fiber.thermal_coeff_per_k * 20.0 / fiber.strain_gauge_factor
    np.testing.assert_allclose(r_warm.common_mode_strain, expected, rtol=1e-9)
    np.testing.assert_allclose(r_stretched.common_mode_strain, 1e-3, rtol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_forward_then_reconstruct_random_curve(fiber: FiberSpec, seed: int) -> None:
    samples, fine, fine_s = random_smooth_curve(seed)
    n1 = np.array([0.3, 1.0, 0.2])
    lam = wavelengths_from_curve(samples, n1, fiber, temperature_delta_k=7.0)
    result = reconstruct_shape(lam, fiber)
    truth = points_at_arclength(fine, fine_s, np.arange(fiber.n_points) * fiber.spacing_mm, n1)
    # Limited by the 10 mm grating spacing (cubic spline of curvature), not by the kernels.
    assert np.linalg.norm(shape(result) - truth, axis=1).max() < 0.2


def test_frames_on_request(fiber: FiberSpec) -> None:
    lam, _ = helix_case(fiber)
    assert reconstruct_shape(lam, fiber).frames is None
    result = reconstruct_shape(lam, fiber, with_frames=True)
    assert result.frames is not None and result.frames.shape == (fiber.n_points, 3, 3)
    np.testing.assert_array_equal(result.frames[0], np.eye(3))
    chords = np.diff(shape(result), axis=0)
    mid_t = result.frames[:-1, :, 0] + result.frames[1:, :, 0]
    cos = np.sum(chords * mid_t, axis=1) / np.linalg.norm(chords, axis=1) / np.linalg.norm(
        mid_t, axis=1)
    assert cos.min() > 1.0 - 1e-9  # the chord of an arc bisects its end tangents


@pytest.mark.parametrize("lost", [[7], [0], [25], [3, 12, 20], [9, 10, 11]])
def test_missing_gratings_are_interpolated(fiber: FiberSpec, lost: list[int]) -> None:
    lam, truth = helix_case(fiber, 0.8)
    for j, g in enumerate(lost):
        lam[j % 3, g] = np.nan
    result = reconstruct_shape(lam, fiber)
    assert result.status == "interpolated" and result.ok
    assert np.flatnonzero(result.missing_gratings).tolist() == lost
    assert all(str(g) in result.message for g in lost)
    assert np.all(np.isfinite(result.grating_k1k2))
    assert np.all(np.isnan(result.common_mode_strain[lost]))
    assert np.linalg.norm(shape(result) - truth, axis=1).max() < 0.05


@pytest.mark.parametrize("lost, why", [
    (list(range(0, 26, 3)), "of 26 gratings missing"),  # 9 > 26/3
    ([0, 1], "distal"),
    ([24, 25], "proximal"),
    (list(range(5, 5 + MAX_CONSECUTIVE_MISSING + 1)), "adjacent"),
])
def test_too_many_missing_fails(fiber: FiberSpec, lost: list[int], why: str) -> None:
    lam, _ = helix_case(fiber)
    lam[1, lost] = np.nan
    result = reconstruct_shape(lam, fiber)
    assert result.status == "failed" and not result.ok
    assert why in result.message
    assert result.points is None and result.curvature_k1k2 is None and result.frames is None
    assert result.missing_gratings.sum() == len(lost)


def test_all_missing_fails(fiber: FiberSpec) -> None:
    result = reconstruct_shape(np.full((3, fiber.n_gratings), np.nan), fiber)
    assert result.status == "failed"


@pytest.mark.parametrize("bad", [
    np.zeros((3, 25)),
    np.zeros((4, 26)),
    np.zeros(78),
    np.full((3, 26), np.inf),
    np.full((3, 26), -np.inf),
    np.full((3, 26), 1550.0),  # nm
    np.full((3, 26), "1550000"),
])
def test_bad_input_raises(fiber: FiberSpec, bad: np.ndarray) -> None:
    with pytest.raises(ValueError):
        reconstruct_shape(bad, fiber)


def test_result_shapes(fiber: FiberSpec) -> None:
    lam, _ = helix_case(fiber)
    r = reconstruct_shape(lam, fiber)
    assert shape(r).shape == (fiber.n_points, 3)
    assert r.curvature_k1k2 is not None and r.curvature_k1k2.shape == (fiber.n_points, 2)
    assert r.grating_k1k2.shape == (fiber.n_gratings, 2)
    assert r.common_mode_strain.shape == (fiber.n_gratings,)
    assert r.missing_gratings.dtype == np.bool_ and not r.missing_gratings.any()
    np.testing.assert_allclose(r.curvature_k1k2[fiber.grating_shape_index], r.grating_k1k2,
                               atol=1e-15)


@pytest.mark.parametrize("handedness", ["right", "left"])
def test_helix_with_the_glove_file(handedness: str) -> None:
    fiber = load_glove(handedness=handedness).fiber  # left: mirrored (negated) core angles
    lam, truth = helix_case(fiber)
    assert np.linalg.norm(shape(reconstruct_shape(lam, fiber))[-1] - truth[-1]) < 0.05
