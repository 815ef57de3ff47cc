"""Kernels against analytic curves and scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.linalg import orthogonal_procrustes
from scipy.spatial.transform import Rotation

from fiberhand.registration import (
    curvature_match_cost,
    discrete_curvature,
    kabsch,
    relative_minima,
    upsample,
    upsampling_matrix,
)


def _random_frame(rng: np.random.Generator) -> np.ndarray:
    return Rotation.random(random_state=rng).as_matrix()


# --- discrete_curvature ---------------------------------------------------------------


@pytest.mark.parametrize("radius", [0.7, 5.0, 12.5, 300.0])
def test_curvature_of_circle_is_exact(radius: float) -> None:
    rng = np.random.default_rng(1)
    # Any three distinct points on a circle have that circle as circumcircle,
    # whatever their spacing: use irregular angles in a random plane.
    ang = np.cumsum(rng.uniform(0.05, 0.6, 40))
    local = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros_like(ang)], axis=1)
    pts = local @ _random_frame(rng).T + rng.uniform(-50, 50, 3)
    kappa = discrete_curvature(pts)
    assert kappa.shape == (38,)
    np.testing.assert_allclose(kappa, 1.0 / radius, rtol=1e-10)


@pytest.mark.parametrize(("a", "b"), [(10.0, 3.0), (20.0, 8.0), (5.0, 5.0), (30.0, 1.0)])
@pytest.mark.parametrize("h", [2.0, 1.0, 1.0 / 3.0, 0.1])
def test_curvature_of_helix(a: float, b: float, h: float) -> None:
    """Helix (a cos t, a sin t, b t) sampled every h of arc length.

    kappa = a / (a^2 + b^2), tau = b / (a^2 + b^2). For the symmetric triplet
    at rotation step phi = h / c (c^2 = a^2 + b^2) the circumcircle gives
    exactly 4 a sin^2(phi/2) / (4 a^2 sin^2(phi/2) + b^2 phi^2), which
    expands to kappa (1 - tau^2 h^2 / 12 + O(h^4)): second order, an
    underestimate, with leading error kappa tau^2 h^2 / 12.
    """
    c2 = a * a + b * b
    kappa, tau = a / c2, b / c2
    phi = h / np.sqrt(c2)
    t = np.arange(60) * phi
    pts = np.stack([a * np.cos(t), a * np.sin(t), b * t], axis=1)
    kd = discrete_curvature(pts)
    s2 = np.sin(phi / 2) ** 2
    closed = 4 * a * s2 / (4 * a * a * s2 + b * b * phi * phi)
    np.testing.assert_allclose(kd, closed, rtol=1e-10, atol=0)
    lead = kappa * tau**2 * h**2 / 12.0
    err = kappa - kd
    assert np.all(err >= lead * (1.0 - 1e-3) - 1e-12)
    assert np.all(err <= lead * (1.0 + phi**2) + 1e-12)


def test_curvature_helix_converges_at_second_order() -> None:
    a, b = 8.0, 4.0
    errs = []
    for h in (0.8, 0.4, 0.2):
        t = np.arange(3) * h / np.hypot(a, b)
        pts = np.stack([a * np.cos(t), a * np.sin(t), b * t], axis=1)
        errs.append(a / (a * a + b * b) - discrete_curvature(pts)[0])
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=1e-2)
    assert errs[1] / errs[2] == pytest.approx(4.0, rel=1e-2)


def test_curvature_collinear_and_degenerate_is_zero() -> None:
    line = np.array([[0, 0, 0], [1, 2, 3], [2, 4, 6], [5, 10, 15]], dtype=float)
    assert np.all(discrete_curvature(line) == 0.0)
    rng = np.random.default_rng(2)
    d = rng.normal(size=3)
    pts = rng.normal(size=3) + np.sort(rng.uniform(-9, 9, 20))[:, None] * d
    assert np.max(discrete_curvature(pts)) < 1e-9
    repeated = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 1, 0]], dtype=float)
    assert np.all(discrete_curvature(repeated) == 0.0)


def test_curvature_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError):
        discrete_curvature(np.zeros((2, 3)))
    with pytest.raises(ValueError):
        discrete_curvature(np.zeros((5, 2)))


# --- kabsch ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_kabsch_matches_scipy_on_random_data(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 60))
    src = rng.normal(scale=20.0, size=(n, 3))
    r_true = _random_frame(rng)
    tgt = src @ r_true.T + rng.uniform(-50, 50, 3) + rng.normal(scale=0.5, size=(n, 3))
    r, t, ssr = kabsch(src, tgt)
    sc, tc = src - src.mean(0), tgt - tgt.mean(0)
    # scipy align_vectors(a, b) minimises sum |a_i - C b_i|^2 over proper rotations C.
    rot, rssd = Rotation.align_vectors(tc, sc)
    np.testing.assert_allclose(r, rot.as_matrix(), atol=1e-10)
    assert ssr == pytest.approx(rssd**2, rel=1e-9)
    # orthogonal_procrustes(A, B) minimises |A Q - B| over orthogonal Q (rows: Q = R^T).
    q, _ = orthogonal_procrustes(sc, tc)
    assert np.linalg.det(q) > 0  # noisy rotated data: the best orthogonal map is proper
    np.testing.assert_allclose(r, q.T, atol=1e-10)
    np.testing.assert_allclose(t, tgt.mean(0) - r @ src.mean(0), atol=1e-10)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_kabsch_reflection_case_returns_best_rotation(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n = 30
    src = rng.normal(scale=10.0, size=(n, 3)) * np.array([3.0, 2.0, 0.5])
    mirror = _random_frame(rng) @ np.diag([1.0, 1.0, -1.0]) @ _random_frame(rng)
    tgt = src @ mirror.T + rng.normal(scale=0.1, size=(n, 3)) + 7.0
    sc, tc = src - src.mean(0), tgt - tgt.mean(0)
    q, _ = orthogonal_procrustes(sc, tc)
    assert np.linalg.det(q) < 0  # the best orthogonal map is a reflection
    r, _, ssr = kabsch(src, tgt)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    rot, rssd = Rotation.align_vectors(tc, sc)
    np.testing.assert_allclose(r, rot.as_matrix(), atol=1e-9)
    assert ssr == pytest.approx(rssd**2, rel=1e-9)
    # and it is worse than the reflection would be, as it must
    assert ssr > np.sum((sc @ q - tc) ** 2)


def test_kabsch_weights_match_scipy() -> None:
    rng = np.random.default_rng(7)
    src = rng.normal(scale=5.0, size=(25, 3))
    tgt = src @ _random_frame(rng).T + rng.normal(scale=0.3, size=(25, 3)) + 3.0
    w = rng.uniform(0.1, 3.0, 25)
    r, t, ssr = kabsch(src, tgt, w)
    cs, ct = (w @ src) / w.sum(), (w @ tgt) / w.sum()
    rot, rssd = Rotation.align_vectors(tgt - ct, src - cs, weights=w)
    np.testing.assert_allclose(r, rot.as_matrix(), atol=1e-10)
    np.testing.assert_allclose(t, ct - r @ cs, atol=1e-10)
    assert ssr == pytest.approx(rssd**2, rel=1e-9)


def test_kabsch_exact_transform_and_errors() -> None:
    rng = np.random.default_rng(8)
    src = rng.normal(size=(10, 3))
    r0, t0 = _random_frame(rng), np.array([1.0, -2.0, 3.0])
    r, t, ssr = kabsch(src, src @ r0.T + t0)
    np.testing.assert_allclose(r, r0, atol=1e-12)
    np.testing.assert_allclose(t, t0, atol=1e-12)
    assert ssr < 1e-24
    with pytest.raises(ValueError):
        kabsch(src, src[:-1])
    with pytest.raises(ValueError):
        kabsch(src, src, np.zeros(10))
    with pytest.raises(ValueError):
        kabsch(src, src, -np.ones(10))


# --- upsample -------------------------------------------------------------------------


def test_upsample_multiplier_one_is_identity() -> None:
    pts = np.random.default_rng(3).normal(size=(7, 3))
    out = upsample(pts, 1)
    assert out is not pts
    assert np.array_equal(out, pts)


@pytest.mark.parametrize("m", [2, 3, 5])
def test_upsample_reproduces_cubics_exactly(m: int) -> None:
    # A not-a-knot cubic interpolant reproduces any cubic polynomial exactly.
    n = 12
    u = np.arange(n, dtype=float)
    coef = np.random.default_rng(m).normal(size=(4, 3))
    poly = lambda x: np.stack([np.polyval(coef[:, k], x) for k in range(3)], axis=1)  # noqa: E731
    out = upsample(poly(u), m)
    assert out.shape == ((n - 1) * m + 1, 3)
    np.testing.assert_allclose(out, poly(np.arange((n - 1) * m + 1) / m), atol=1e-9)


@pytest.mark.parametrize("m", [2, 3])
def test_upsample_matches_cubicspline_not_a_knot(m: int) -> None:
    rng = np.random.default_rng(4)
    pts = np.cumsum(rng.normal(size=(40, 3)), axis=0)
    out = upsample(pts, m)
    ref = CubicSpline(np.arange(40.0), pts, bc_type="not-a-knot")(np.arange(39 * m + 1) / m)
    np.testing.assert_allclose(out, ref, atol=1e-10)
    assert np.array_equal(out[::m], pts)  # knots are bit-exact
    np.testing.assert_allclose(upsampling_matrix(40, m) @ pts, out, atol=1e-10)


def test_upsample_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        upsample(np.zeros((3, 3)), 3)
    with pytest.raises(ValueError):
        upsample(np.zeros((5, 3)), 0)
    with pytest.raises(ValueError):
        upsample(np.zeros((5, 3)), 1.5)  # type: ignore[arg-type]


# --- cost curve and relative minima ---------------------------------------------------


def test_cost_index_alignment_and_explicit_rmse() -> None:
    rng = np.random.default_rng(5)
    kt = rng.uniform(0, 0.1, 8)
    kf = rng.uniform(0, 0.1, 50)
    kf[17 : 17 + 8] = kt  # template curvature sits at start index 17
    c = curvature_match_cost(kf, kt, 3, 40)
    ref = [np.sqrt(np.mean((kf[j : j + 8] - kt) ** 2)) for j in range(3, 41)]
    np.testing.assert_allclose(c, ref, rtol=1e-14)
    assert c[17 - 3] == 0.0
    with pytest.raises(ValueError):
        curvature_match_cost(kf, kt, 3, 43)  # 43 + 8 > 50


def test_relative_minima_rules() -> None:
    c = np.array([3.0, 1.0, 2.0, 2.0, 0.5, 0.5, 4.0, 5.0])
    assert relative_minima(c).tolist() == [1, 4, 5]  # plateau edges both count
    assert relative_minima(np.array([1.0, 2.0, 3.0])).tolist() == [0]  # fallback argmin
    assert relative_minima(np.array([2.0, 2.0, 2.0])).tolist() == [0]  # flat: argmin
    assert relative_minima(np.array([1.0, 2.0, 3.0]), left=1.5).tolist() == [0]
    assert relative_minima(np.array([3.0, 2.0, 1.0]), right=0.5).tolist() == [2]  # argmin
    assert relative_minima(np.array([3.0, 2.0, 1.0]), right=1.5).tolist() == [2]
    assert relative_minima(np.array([4.0])).tolist() == [0]
