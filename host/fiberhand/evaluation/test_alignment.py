"""hub_alignment: exact recovery of a known transform, occlusion, too few / collinear markers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.evaluation import apply_rigid, hub_alignment
from fiberhand.glove import load_glove

HUB = load_glove().hub.markers_mm


def _random_transform(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return Rotation.random(random_state=seed).as_matrix(), rng.uniform(-800.0, 800.0, 3)


@pytest.mark.parametrize("seed", range(10))
def test_recovers_random_transform_exactly(seed: int) -> None:
    r, t = _random_transform(seed)
    # mocap = R^-1 (hub - t): then hub = R mocap + t is the answer to recover.
    mocap = (HUB - t) @ r
    res = hub_alignment(HUB, mocap)
    assert res is not None
    rot, trans, rms, n = res
    assert n == 7
    np.testing.assert_allclose(rot, r, atol=1e-12)
    np.testing.assert_allclose(trans, t, atol=1e-9)
    assert rms < 1e-9
    np.testing.assert_allclose(apply_rigid(rot, trans, mocap), HUB, atol=1e-9)


def test_occluded_markers_drop_out() -> None:
    r, t = _random_transform(42)
    mocap = (HUB - t) @ r
    mocap[[1, 4, 6]] = np.nan
    mocap[0] += 1000.0 * np.array([np.nan, 0.0, 0.0])  # one NaN coordinate occludes the row
    res = hub_alignment(HUB, mocap)
    assert res is not None and res.n_used == 3
    np.testing.assert_allclose(res.rotation, r, atol=1e-10)
    np.testing.assert_allclose(res.translation_mm, t, atol=1e-8)


def test_noise_rms_matches_residuals() -> None:
    r, t = _random_transform(3)
    rng = np.random.default_rng(3)
    mocap = (HUB - t) @ r + rng.normal(0.0, 0.3, HUB.shape)
    res = hub_alignment(HUB, mocap)
    assert res is not None
    resid = apply_rigid(res.rotation, res.translation_mm, mocap) - HUB
    assert res.rms_mm == pytest.approx(float(np.sqrt(np.mean(np.sum(resid**2, axis=1)))), rel=1e-9)
    assert np.degrees(Rotation.from_matrix(res.rotation @ r.T).magnitude()) < 2.0


def test_too_few_markers_fail() -> None:
    mocap = HUB.copy()
    mocap[2:] = np.nan
    assert hub_alignment(HUB, mocap) is None
    assert hub_alignment(HUB, np.full_like(HUB, np.nan)) is None


def test_collinear_markers_fail() -> None:
    line = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [25.0, 0.0, 0.0], [40.0, 0.1, 0.0]])
    assert hub_alignment(line, line) is None
    tri = line.copy()
    tri[3] = (20.0, 15.0, 0.0)
    res = hub_alignment(tri, tri)
    assert res is not None
    np.testing.assert_allclose(res.rotation, np.eye(3), atol=1e-12)


def test_shape_mismatch_raises() -> None:
    with pytest.raises(ValueError):
        hub_alignment(HUB, HUB[:5])
