"""Bishop integration against exact arcs and an independent sequential implementation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.shape import integrate_bishop
from fiberhand.shape.analytic import helix, planar_arc
from fiberhand.shape.bishop import SERIES_ANGLE_RAD, arc_coefficients, prefix_products


def sequential_oracle(k1k2: np.ndarray, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """Step-by-step integration with scipy's rotation-vector exponential."""
    frame = np.eye(3)
    p = np.zeros(3)
    points, frames = [p.copy()], [frame.copy()]
    for i in range(len(k1k2) - 1):
        k1, k2 = 0.5 * (k1k2[i] + k1k2[i + 1])
        kappa = np.hypot(k1, k2)
        t, n1, n2 = frame.T
        kvec = k1 * n1 + k2 * n2
        if kappa > 0:
            u = kvec / kappa
            p = p + np.sin(kappa * ds) / kappa * t + (1 - np.cos(kappa * ds)) / kappa * u
        else:
            p = p + ds * t
        rot = Rotation.from_rotvec(np.cross(t, kvec) * ds).as_matrix()
        frame = rot @ frame
        points.append(p.copy())
        frames.append(frame.copy())
    return np.array(points), np.array(frames)


@pytest.mark.parametrize("radius", [5.0, 12.0, 40.0, 300.0, 1e6])
@pytest.mark.parametrize("bend_deg", [0.0, 90.0, 135.0, 250.0])
def test_constant_curvature_is_exact(radius: float, bend_deg: float) -> None:
    s = np.arange(251.0)
    points, k = planar_arc(radius, np.radians(bend_deg), s)
    got, frames = integrate_bishop(k, 1.0)
    np.testing.assert_allclose(got, points, atol=1e-9)
    # The tangent of an arc at s is rotated by s / R towards the bend direction.
    u = np.array([0.0, np.cos(np.radians(bend_deg)), np.sin(np.radians(bend_deg))])
    t_ref = np.cos(s / radius)[:, None] * [1.0, 0.0, 0.0] + np.sin(s / radius)[:, None] * u
    np.testing.assert_allclose(frames[:, :, 0], t_ref, atol=1e-10)


def test_straight_is_exact() -> None:
    points, frames = integrate_bishop(np.zeros((251, 2)), 1.0)
    np.testing.assert_array_equal(points, np.arange(251.0)[:, None] * [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(frames, np.broadcast_to(np.eye(3), (251, 3, 3)))


def test_matches_sequential_rotation_vector_oracle() -> None:
    rng = np.random.default_rng(5)
    k = np.cumsum(rng.normal(scale=0.005, size=(120, 2)), axis=0)
    got_p, got_f = integrate_bishop(k, 0.7)
    ref_p, ref_f = sequential_oracle(k, 0.7)
    np.testing.assert_allclose(got_p, ref_p, atol=1e-10)
    np.testing.assert_allclose(got_f, ref_f, atol=1e-12)


def test_frames_stay_orthonormal_and_right_handed() -> None:
    rng = np.random.default_rng(6)
    k = rng.normal(scale=0.08, size=(2000, 2))
    _, frames = integrate_bishop(k, 1.0)
    gram = np.einsum("nji,njk->nik", frames, frames)
    np.testing.assert_allclose(gram, np.broadcast_to(np.eye(3), gram.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(frames[:, :, 0], frames[:, :, 1]), frames[:, :, 2],
                               atol=1e-12)


def test_helix_from_exact_dense_curvature() -> None:
    s = np.arange(0.0, 250.0 + 1e-9, 0.25)
    points, k = helix(0.04, 0.01, s, phase_rad=1.0)
    got, _ = integrate_bishop(k, 0.25)
    assert np.linalg.norm(got[-1] - points[-1]) < 1e-3


def test_series_branch_is_continuous() -> None:
    t = np.array([0.0, SERIES_ANGLE_RAD * (1 - 1e-9), SERIES_ANGLE_RAD * (1 + 1e-9), 1e-2, 1.0])
    a, b = arc_coefficients(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        a_ref = np.where(t > 0, np.sin(t) / t, 1.0)
        b_ref = np.where(t > 0, (1 - np.cos(t)) / t**2, 0.5)
    np.testing.assert_allclose(a, a_ref, rtol=1e-15)
    np.testing.assert_allclose(b[[0, 1, 2, 4]], b_ref[[0, 1, 2, 4]], rtol=1e-8)  # ref loses digits
    np.testing.assert_allclose(b[3], 0.5 - 1e-4 / 24 + 1e-8 / 720, rtol=1e-14)


@pytest.mark.parametrize("angle_per_step", [0.0, 1e-12, 1e-8, 0.999e-4, 1.001e-4, 1e-3])
def test_tiny_curvature_on_both_sides_of_the_series_switch(angle_per_step: float) -> None:
    s = np.arange(251.0)
    radius = 1.0 / angle_per_step if angle_per_step > 0 else np.inf
    points, k = planar_arc(radius, 0.4, s)
    got, _ = integrate_bishop(k, 1.0)
    np.testing.assert_allclose(got, points, atol=1e-11)


@pytest.mark.parametrize("left", [False, True])
def test_prefix_products_matches_loop(left: bool) -> None:
    rng = np.random.default_rng(7)
    mats = Rotation.random(37, random_state=rng).as_matrix()
    got = prefix_products(mats, left=left)
    acc = np.eye(3)
    for i, m in enumerate(mats):
        acc = m @ acc if left else acc @ m
        np.testing.assert_allclose(got[i], acc, atol=1e-13)


def test_single_sample() -> None:
    points, frames = integrate_bishop([[0.1, 0.2]], 1.0)
    assert points.shape == (1, 3) and frames.shape == (1, 3, 3)


@pytest.mark.parametrize("k, ds", [
    (np.zeros((10, 3)), 1.0),
    (np.zeros(10), 1.0),
    (np.zeros((0, 2)), 1.0),
    (np.full((10, 2), np.nan), 1.0),
    (np.zeros((10, 2)), 0.0),
    (np.zeros((10, 2)), -1.0),
    (np.zeros((10, 2)), np.inf),
])
def test_bad_input_raises(k: np.ndarray, ds: float) -> None:
    with pytest.raises(ValueError):
        integrate_bishop(k, ds)
