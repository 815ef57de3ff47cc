"""Analytic Jacobians against central finite differences at random in-limit poses."""

from __future__ import annotations

import numpy as np

from fiberhand.handmodel import (
    LOWER_LIMITS,
    UPPER_LIMITS,
    HandPose,
    HandShape,
    forward,
    forward_and_jacobians,
    point_jacobians,
    scale_hand,
)

STEP = 1e-6
N_POSES = 40
TOL = 1e-6  # max |analytic - FD| / max(1, |FD|) per output block


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    lo = np.where(np.isfinite(LOWER_LIMITS), LOWER_LIMITS, 0.0)
    hi = np.where(np.isfinite(UPPER_LIMITS), UPPER_LIMITS, 0.0)
    theta = rng.uniform(lo, hi, size=(n, 28))
    theta[:, 0:3] = rng.uniform(-np.pi, np.pi, size=(n, 3))
    theta[:, 3:6] = rng.uniform(-300.0, 300.0, size=(n, 3))
    return theta


def _rotvec_of(r: np.ndarray) -> np.ndarray:
    """Vee of the skew part of r (for small rotations r ~ I + [w]x)."""
    return 0.5 * np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                           r[..., 1, 0] - r[..., 0, 1]], axis=-1)


def _fd(shape: HandShape, theta: np.ndarray) -> dict[str, np.ndarray]:
    """Central differences of every block; angular blocks via R+ R-^T."""
    out: dict[str, list[np.ndarray]] = {k: [] for k in (
        "landmarks", "locators", "dorsum", "palm_ang", "seg_ang", "axis")}
    for i in range(28):
        step = STEP * (100.0 if 3 <= i < 6 else 1.0)
        tp, tm = theta.copy(), theta.copy()
        tp[i] += step
        tm[i] -= step
        p: HandPose = forward(shape, tp)
        m: HandPose = forward(shape, tm)
        h = 2.0 * step
        out["landmarks"].append((p.landmarks - m.landmarks) / h)
        out["locators"].append((p.locators - m.locators) / h)
        out["dorsum"].append((p.dorsum_position - m.dorsum_position) / h)
        out["palm_ang"].append(_rotvec_of(p.palm_rotation @ m.palm_rotation.T) / h)
        rel = p.segment_rotation @ np.swapaxes(m.segment_rotation, -1, -2)
        out["seg_ang"].append(_rotvec_of(rel) / h)
        out["axis"].append((p.distal_axis - m.distal_axis) / h)
    return {k: np.stack(v, axis=-1) for k, v in out.items()}


def _rel_err(analytic: np.ndarray, fd: np.ndarray) -> float:
    return float(np.max(np.abs(analytic - fd) / np.maximum(1.0, np.abs(fd))))


def test_jacobians_match_finite_differences() -> None:
    rng = np.random.default_rng(2024)
    shapes = [scale_hand(190.0), scale_hand(165.0, 70.0), scale_hand(215.0)]
    worst: dict[str, float] = {}
    for k, theta in enumerate(_random_poses(rng, N_POSES)):
        shape = shapes[k % len(shapes)]
        _, jac = forward_and_jacobians(shape, theta)
        fd = _fd(shape, theta)
        pairs = {
            "landmarks": (jac.landmarks, fd["landmarks"]),
            "locators": (jac.locators, fd["locators"]),
            "dorsum": (jac.dorsum_position, fd["dorsum"]),
            "palm_ang": (jac.palm_angular, fd["palm_ang"]),
            "seg_ang": (jac.segment_angular, fd["seg_ang"]),
            "distal_ang": (jac.distal_angular, fd["seg_ang"][:, 2]),
            "axis": (jac.distal_axis, fd["axis"]),
        }
        for name, (a, f) in pairs.items():
            assert a.shape == f.shape, name
            worst[name] = max(worst.get(name, 0.0), _rel_err(a, f))
    print("max relative error vs central FD:", {k: f"{v:.1e}" for k, v in worst.items()})
    assert all(v < TOL for v in worst.values()), worst


def test_point_jacobians_shapes_and_structure() -> None:
    shape = scale_hand(190.0)
    theta = _random_poses(np.random.default_rng(1), 1)[0]
    j_lm, j_lc = point_jacobians(shape, theta)
    assert j_lm.shape == (21, 3, 28) and j_lc.shape == (14, 3, 28)
    # Translation columns are the identity for every point.
    np.testing.assert_allclose(j_lm[:, :, 3:6], np.tile(np.eye(3), (21, 1, 1)))
    # The wrist point moves with the root translation only.
    assert np.all(j_lm[0][:, [0, 1, 2, *range(6, 28)]] == 0.0)
    # A finger's points do not depend on another digit's joints.
    index_tip = j_lm[8]
    assert np.all(index_tip[:, 6:10] == 0.0) and np.all(index_tip[:, 14:26] == 0.0)
    # A locator on the proximal phalanx ignores PIP and DIP.
    assert np.all(j_lc[10][:, 12:14] == 0.0)
