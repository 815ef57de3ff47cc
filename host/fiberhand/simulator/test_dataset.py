"""A simulated dataset: plan and seeds, manifest, and the same files whatever the worker count."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fiberhand.recording import read_session
from fiberhand.simulator.data import data_file
from fiberhand.simulator.dataset import MANIFEST, DatasetConfig, plan, simulate_dataset
from fiberhand.simulator.motion import PHASES, concatenate, truncate
from fiberhand.simulator.rom import rom_motion
from fiberhand.simulator.subjects import sample_subjects

SHORT = DatasetConfig(motion_files=(data_file("motion/leap/wave_hand11_right.npz"),),
                      n_subjects=1, n_sessions=2, seed=3, max_seconds=0.2)


def test_plan_seeds_one_don_per_session_and_one_stream_per_recording() -> None:
    recs = plan(DatasetConfig(n_subjects=2, n_sessions=2, seed=1))
    assert [(r.subject, r.session, r.phase) for r in recs] == [
        (s, k, p) for s in range(2) for k in range(2) for p in PHASES]
    assert len({r.seed for r in recs}) == len(recs)
    dons = {(r.subject, r.session): r.session_seed for r in recs}
    assert len(set(dons.values())) == 4
    assert all(r.session_seed == dons[(r.subject, r.session)] for r in recs)
    assert plan(DatasetConfig(n_subjects=2, n_sessions=2, seed=1)) == recs


def test_concatenate_moves_smoothly_between_motions() -> None:
    shape = sample_subjects(1, 0)[0].true_shape
    rom = rom_motion(shape)
    a, b = truncate(rom, 1.0), truncate(rom, 0.5)
    b = type(b)(b.t, b.theta + 0.2, b.source, b.phase, b.rate_hz, b.residual_mm, b.flags)
    both = concatenate([a, b], transition_s=0.5)
    assert both.n_frames == a.n_frames + 30 + b.n_frames
    np.testing.assert_array_equal(both.theta[: a.n_frames], a.theta)
    np.testing.assert_array_equal(both.theta[-b.n_frames:], b.theta)
    steps = np.abs(np.diff(both.theta, axis=0)).max()
    assert steps < 0.2 / 30 * 2.0  # minimum jerk peaks at 1.875 x the mean speed
    with pytest.raises(ValueError, match="nothing"):
        concatenate([])


def test_dataset_manifest_and_files_do_not_depend_on_workers(tmp_path: Path) -> None:
    one = simulate_dataset(tmp_path / "one", SHORT, workers=1)
    two = simulate_dataset(tmp_path / "two", SHORT, workers=2)
    assert json.loads((tmp_path / "one" / MANIFEST).read_text()) == one
    for key in ("recordings", "subjects", "error_sources", "glove", "seed"):
        assert one[key] == two[key]
    assert len(one["recordings"]) == 4
    for r in one["recordings"]:
        a = read_session(tmp_path / "one" / r["path"])
        b = read_session(tmp_path / "two" / r["path"])
        assert (tmp_path / "one" / r["c3d"]).is_file()
        assert a.metadata.phase == r["phase"] and a.n_frames == r["frames"] == 12
        np.testing.assert_array_equal(a.wavelengths_pm, b.wavelengths_pm)
        np.testing.assert_array_equal(a.markers_mm, b.markers_mm)
        assert {e.name for e in a.metadata.error_sources} == set(one["error_sources"])


def test_config_errors() -> None:
    with pytest.raises(ValueError, match="at least one subject"):
        DatasetConfig(n_subjects=0)
    with pytest.raises(ValueError, match="motion file"):
        DatasetConfig(motion_files=())
    with pytest.raises(ValueError, match="max_seconds"):
        DatasetConfig(max_seconds=0.0)
