"""Retargeting: exact recovery of synthesised angles; real recordings fit with small residuals."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.handmodel import (
    MIRROR,
    N_PARAMETERS,
    forward,
    root_rotation,
    scale_hand,
    within_limits,
)
from fiberhand.simulator._synthetic import leap_arrays_from_theta, smooth_trajectory
from fiberhand.simulator.motion import LeapRecording, MotionFlag, leap_files, load_leap, parse_leap
from fiberhand.simulator.retarget import (
    LEAP_TO_WORLD,
    RetargetResult,
    chain_points,
    frame_jacobian,
    frame_residuals,
    hand_frames,
    retarget_recording,
    world_root,
)

LEAP_SHAPE = scale_hand(180.0)  # the "recorded" hand
SUBJECT = scale_hand(215.0, 99.0)  # a bigger subject with another breadth ratio


def _rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(a.T @ b).magnitude()))


@pytest.mark.parametrize("hand", ["right", "left"])
def test_synthetic_recovery_at_60_hz(hand: str) -> None:
    t = np.arange(150) / 60.0
    truth = smooth_trajectory(t, seed=1)
    rec = parse_leap(leap_arrays_from_theta(LEAP_SHAPE, truth, t, hand), "syn")
    res = retarget_recording(rec, scale_hand(215.0))
    m = res.motion
    assert m.n_frames == t.size and m.phase == "manipulation"
    np.testing.assert_allclose(m.t, t, atol=1e-12)
    # Tolerance 1e-3 deg: the input is stored as float32 (measured max 7e-5 deg).
    err = np.degrees(np.abs(m.theta[:, 6:26] - truth[:, 6:26]))
    assert err.max() < 1e-3
    assert np.all(m.theta[:, 26:] == 0.0)
    assert m.residual_mm.max() < 1e-3
    assert not np.any(m.flags)
    assert res.palm_scale == pytest.approx(215.0 / 180.0, rel=1e-5)
    if hand == "right":
        for i in range(0, t.size, 10):
            r_true = LEAP_TO_WORLD @ LEAP_TO_WORLD.T @ root_rotation(*truth[i, :3])
            assert _rotation_error_deg(r_true, root_rotation(*m.theta[i, :3])) < 1e-3
            # Placement: the subject's MCP centroid sits on the recorded MCP centroid.
            ours = forward(scale_hand(215.0), m.theta[i]).segment_origin[1:, 0].mean(axis=0)
            theirs = forward(LEAP_SHAPE, truth[i]).segment_origin[1:, 0].mean(axis=0)
            np.testing.assert_allclose(ours, theirs, atol=1e-2)


def test_synthetic_recovery_resampled_with_dropped_frames() -> None:
    t = np.arange(330) / 110.0
    truth = smooth_trajectory(t, seed=2)
    arrays = leap_arrays_from_theta(LEAP_SHAPE, truth, t)
    arrays["joints"][100:110] = np.nan  # 91 ms of dropped frames
    rec = parse_leap(arrays, "syn")
    assert rec.n_dropped == 10
    m = retarget_recording(rec, SUBJECT).motion
    assert m.n_frames == 180 and np.allclose(np.diff(m.t), 1 / 60)
    gap = (m.flags & MotionFlag.GAP) > 0
    # Output samples strictly inside the dropped span are flagged, none elsewhere.
    inside = (m.t > t[99]) & (m.t < t[110])
    np.testing.assert_array_equal(gap, inside)
    truth_out = np.array([np.interp(m.t, t, truth[:, j]) for j in range(N_PARAMETERS)]).T
    err = np.degrees(np.abs(m.theta[:, 6:26] - truth_out[:, 6:26])).max(axis=1)
    # SUBJECT's breadth ratio differs from LEAP_SHAPE's, so its MCP row is not a
    # scaled copy and the MCP terms pull a little: measured 0.2 deg (0.005 deg
    # with a proportional subject, the interpolation error alone).
    assert err[~gap].max() < 0.5
    assert err[gap].max() < 5.0  # across the 91 ms hole: measured 2.2 deg


def test_frame_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(5)
    theta = smooth_trajectory(np.array([0.37]), seed=4)[0]
    theta[26:] = rng.uniform(-0.2, 0.2, 2)
    u = rng.normal(size=(5, 3, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    target = rng.normal(size=(4, 3)) * 30.0
    pose = forward(SUBJECT, theta)
    jac = frame_jacobian(SUBJECT, theta, pose)
    h = 1e-6
    for k in range(N_PARAMETERS):
        d = np.zeros(N_PARAMETERS)
        d[k] = h
        fd = (frame_residuals(SUBJECT, forward(SUBJECT, theta + d), u, target)
              - frame_residuals(SUBJECT, forward(SUBJECT, theta - d), u, target)) / (2 * h)
        np.testing.assert_allclose(jac[:, k], fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


def test_hand_frames_and_world_root() -> None:
    rng = np.random.default_rng(0)
    rot = Rotation.random(20, random_state=rng).as_matrix()
    f = hand_frames(-rot[:, :, 2], rot[:, :, 0])
    np.testing.assert_allclose(f, rot, atol=1e-12)
    local = np.zeros((20, N_PARAMETERS))
    local[:, 0:3] = rng.uniform(-0.5, 0.5, (20, 3))
    local[:, 3:6] = rng.normal(size=(20, 3)) * 10.0
    palm = rng.normal(size=(20, 3)) * 100.0
    euler, trans = world_root(f, palm, local)
    for i in range(20):
        expect = LEAP_TO_WORLD @ f[i] @ root_rotation(*local[i, :3])
        assert _rotation_error_deg(expect, root_rotation(*euler[i])) < 1e-9
        np.testing.assert_allclose(trans[i], LEAP_TO_WORLD @ (palm[i] + f[i] @ local[i, 3:6]))


@functools.cache
def _real(stem: str) -> tuple[LeapRecording, RetargetResult]:
    rec = load_leap(next(f for f in leap_files() if f.stem == stem))
    return rec, retarget_recording(rec, SUBJECT)


REAL = ["HandSplay-110fps_hand1_right", "confidence2_hand123_left", "pinch-57fps_hand87_right",
        "grab_hand12_right"]


@pytest.mark.parametrize("stem", REAL)
def test_real_recording_fits_with_small_residuals(stem: str) -> None:
    _, res = _real(stem)
    m = res.motion
    # Measured over all 33 files (subject 205 mm): mean 1.9-5.6, max 7.5 mm.
    assert m.residual_mm.mean() < 6.0
    assert m.residual_mm.max() < 10.0
    assert not np.any(m.flags & MotionFlag.NOT_CONVERGED)
    assert all(within_limits(th, 1e-9) for th in m.theta)


@pytest.mark.parametrize("stem", REAL)
def test_real_recording_pip_equals_leap_bend(stem: str) -> None:
    """A finger's PIP is a pure flexion, so its angle is the angle between the
    proximal and middle bones: compare with that angle computed from the raw Leap
    joints at the nearest input frame (not from the fit's targets)."""
    rec, res = _real(stem)
    m = res.motion
    errors = []
    for i in range(m.n_frames):
        k = int(np.argmin(np.abs(rec.t - (m.t[i] + rec.t[0]))))
        b = np.diff(rec.joints[k, 1:, 0:3], axis=1)  # fingers: proximal, middle (4, 2, 3)
        cos = np.sum(b[:, 0] * b[:, 1], -1) / np.prod(np.linalg.norm(b, axis=-1), axis=-1)
        bend = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        errors.append(np.abs(np.degrees(m.theta[i, [12, 16, 20, 24]]) - bend))
    e = np.concatenate(errors)
    # Measured (resampled vs nearest frame included): median 0.03-0.3, p99 0.5-4.3 deg.
    assert np.median(e) < 1.0
    assert np.percentile(e, 99) < 8.0


@pytest.mark.parametrize("stem", REAL)
def test_real_recording_world_bones_follow_leap(stem: str) -> None:
    """Independent of the fit's own residual: the subject's world-frame finger bones,
    by FK from Motion.theta, point where Leap's bones point (nearest input frame)."""
    rec, res = _real(stem)
    m = res.motion
    errors = []
    frames = hand_frames(rec.palm_normal, rec.direction)
    for i in range(0, m.n_frames, 5):
        k = int(np.argmin(np.abs(rec.t - (m.t[i] + rec.t[0]))))
        leap = np.diff(rec.joints[k, 1:4], axis=1)  # index, middle, ring bones (3, 3, 3)
        if rec.hand_type == "left":  # mirror in the hand frame, as the retargeting does
            leap = leap @ (frames[k] @ MIRROR @ frames[k].T).T
        leap = leap @ LEAP_TO_WORLD.T
        ours = np.diff(chain_points(forward(SUBJECT, m.theta[i]))[1:4], axis=1)
        norms = np.linalg.norm(leap, axis=-1) * np.linalg.norm(ours, axis=-1)
        cos = np.sum(leap * ours, -1) / norms
        errors.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).ravel())
    e = np.concatenate(errors)
    # Measured: median 0.3-1.3 deg, p95 1.7-9.2 deg (the left file's snaps are the worst).
    assert np.median(e) < 3.0
    assert np.percentile(e, 95) < 12.0
