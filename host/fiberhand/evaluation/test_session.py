"""Session evaluation against a clean simulated recording: the truth scores zero, offsets add up."""

from __future__ import annotations

import numpy as np
import pytest

from fiberhand.evaluation import score_against_truth, score_session, session_reference
from fiberhand.glove import load_glove
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

GLOVE = load_glove()


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("eval") / "clean.mcap"
    # The spline route leaves the loop markers on the model and the fiber through
    # them, and the mocap fit has the subject's true bones: the reference is the
    # truth itself.
    subject, s = short_session(path, ErrorModel.clean(), route_model="spline")
    return subject, s, session_reference(s, GLOVE, subject.true_shape)


def _truth_in_hub(s) -> np.ndarray:
    inv = np.linalg.inv(s.world_from_hub)
    return np.einsum("tij,tkj->tki", inv[:, :3, :3], s.landmarks_mm) + inv[:, None, :3, 3]


def test_the_truth_scores_zero(clean) -> None:
    _, s, ref = clean
    assert ref.fit_ok_fraction() == 1.0
    ok = np.ones((s.n_frames, 5), dtype=bool)
    scores = score_session(ref, s.t_ns, s.fibers_mm, ok, _truth_in_hub(s))
    assert np.all(np.isfinite(scores.fmkpe_mm))
    assert np.nanmax(scores.fiber_to_marker_mm) < 0.02  # loops sit on the fiber
    assert np.nanmax(scores.mkpe_mm) < 0.02 and np.nanmax(scores.fmkpe_mm) < 0.02


def test_an_offset_pose_scores_its_offset(clean) -> None:
    _, s, ref = clean
    ok = np.ones((s.n_frames, 5), dtype=bool)
    shifted = _truth_in_hub(s) + np.array([0.0, 3.0, 4.0])
    fibers = s.fibers_mm + np.array([0.0, 0.0, 1.5])
    scores = score_session(ref, s.t_ns, fibers, ok, shifted)
    np.testing.assert_allclose(scores.mkpe_mm, 5.0, atol=0.02)
    np.testing.assert_allclose(scores.per_finger_tip_mm, 5.0, atol=0.02)
    assert np.all((scores.fiber_to_marker_mm > 1.0) & (scores.fiber_to_marker_mm <= 1.52))


def test_failed_fibers_and_missing_mocap_frames_are_not_scored(clean) -> None:
    _, s, ref = clean
    ok = np.ones((s.n_frames, 5), dtype=bool)
    ok[:, 1] = False
    fibers = s.fibers_mm.copy()
    fibers[:, 1] += 50.0  # would dominate if it were scored
    scores = score_session(ref, s.t_ns, fibers, ok, _truth_in_hub(s))
    assert np.nanmax(scores.fiber_to_marker_mm) < 0.02
    late = score_session(ref, s.t_ns + 1, fibers, ok, _truth_in_hub(s))  # no mocap at t + 1 ns
    assert np.isnan(late.fmkpe_mm).all() and np.isnan(late.fiber_to_marker_mm).all()


def test_a_recording_without_the_marker_set_is_refused(clean) -> None:
    subject, s, _ = clean
    import dataclasses

    meta = dataclasses.replace(s.metadata, marker_names=tuple(
        "x_" + n if n == "index_distal" else n for n in s.metadata.marker_names))
    with pytest.raises(ValueError, match="index_distal"):
        session_reference(dataclasses.replace(s, metadata=meta), GLOVE, subject.true_shape)


def test_against_the_truth_an_offset_scores_its_offset_and_missing_frames_are_nan(clean) -> None:
    _, s, _ = clean
    truth = _truth_in_hub(s)  # the oracle: the 4x4 inverse, not the library's R^T (p - t)
    exact = score_against_truth(s, s.t_ns, truth)
    assert np.nanmax(exact.mkpe_mm) < 1e-9 and np.nanmax(exact.fmkpe_mm) < 1e-9
    shifted = score_against_truth(s, s.t_ns, truth + np.array([0.0, 3.0, 4.0]))
    np.testing.assert_allclose(shifted.mkpe_mm[s.has_pose], 5.0, atol=1e-9)
    np.testing.assert_allclose(shifted.fmkpe_mm[s.has_pose], 5.0, atol=1e-9)
    lost = truth.copy()
    lost[0, 3] = np.nan  # an unsolved frame
    missing = score_against_truth(s, s.t_ns + 1, truth)  # no pose at t + 1 ns
    assert np.isnan(score_against_truth(s, s.t_ns, lost).mkpe_mm[0])
    assert np.isnan(missing.mkpe_mm).all()
