"""Subjects: deterministic, in the glove's range, bones spread as stated."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fiberhand.handmodel import scale_hand
from fiberhand.simulator.data import ENV_VAR, DataNotFoundError, data_dir, data_file
from fiberhand.simulator.subjects import (
    ANSUR_FILE,
    BONE_SD_FRACTION,
    GLOVE_HAND_LENGTH_RANGE_MM,
    load_ansur,
    perturb_bones,
    sample_subjects,
)


def test_ansur_table_loads() -> None:
    hands = load_ansur()
    assert hands.hand_length_mm.size == 6068
    assert set(hands.gender.tolist()) == {"M", "F"}
    assert int(np.count_nonzero(hands.gender == "M")) == 4082


def test_sampling_is_deterministic_and_in_range() -> None:
    a = sample_subjects(12, seed=7)
    b = sample_subjects(12, seed=7)
    c = sample_subjects(12, seed=8)
    prefix = sample_subjects(5, seed=7)
    hands = load_ansur()
    lo, hi = GLOVE_HAND_LENGTH_RANGE_MM
    for x, y, p in zip(a, b, prefix, strict=False):
        assert x.ansur_row == y.ansur_row
        np.testing.assert_array_equal(x.bone_delta_mm, y.bone_delta_mm)
        np.testing.assert_array_equal(x.true_shape.base_mm, y.true_shape.base_mm)
        assert p.ansur_row == x.ansur_row  # subject i does not depend on n
        np.testing.assert_array_equal(p.bone_delta_mm, x.bone_delta_mm)
    assert [s.ansur_row for s in a] != [s.ansur_row for s in c]
    assert len({s.ansur_row for s in a}) == 12  # distinct people
    for s in a:
        assert lo <= s.hand_length_mm <= hi
        assert s.hand_length_mm == hands.hand_length_mm[s.ansur_row]
        assert s.hand_breadth_mm == hands.hand_breadth_mm[s.ansur_row]
        ref = scale_hand(s.hand_length_mm, s.hand_breadth_mm)
        np.testing.assert_array_equal(s.model_shape.bone_mm, ref.bone_mm)
        np.testing.assert_array_equal(s.model_shape.base_mm, ref.base_mm)


def test_range_and_count_errors() -> None:
    with pytest.raises(ValueError, match="only 0 ANSUR hands"):
        sample_subjects(1, seed=0, length_range=(300.0, 310.0))


def test_bone_perturbation_statistics() -> None:
    subjects = sample_subjects(1000, seed=123)
    rel_bone = np.array([s.bone_delta_mm / s.model_shape.bone_mm for s in subjects])
    # Oracle for the metacarpals: lengths measured on the true shape itself.
    rel_mc = np.array([
        s.true_shape.finger_metacarpal_mm / s.model_shape.finger_metacarpal_mm - 1.0
        for s in subjects
    ])
    for s in subjects[:20]:
        np.testing.assert_allclose(s.true_shape.bone_mm - s.model_shape.bone_mm, s.bone_delta_mm,
                                   atol=1e-12)
        np.testing.assert_allclose(rel_mc[s.index] * s.model_shape.finger_metacarpal_mm,
                                   s.metacarpal_delta_mm, atol=1e-9)
    rel = np.concatenate([rel_bone.reshape(1000, 15), rel_mc], axis=1)  # (1000, 19)
    # Pooled SD over 19000 draws: standard error 0.5 % of the SD.
    assert rel.std() == pytest.approx(BONE_SD_FRACTION, rel=0.03)
    assert abs(rel.mean()) < 4 * BONE_SD_FRACTION / np.sqrt(rel.size)
    # Per bone (1000 draws each, SE 2.2 %), and independent bones.
    np.testing.assert_allclose(rel.std(axis=0), BONE_SD_FRACTION, rtol=0.1)
    corr = np.corrcoef(rel.T) - np.eye(19)
    assert np.abs(corr).max() < 0.15
    # Absolute SDs fall in the published 2-6 mm band for the longer bones and
    # just below it for the distal phalanges (README reasoning).
    sd_mm = np.array([np.abs(s.bone_delta_mm) for s in subjects]).std(axis=0)
    assert sd_mm.max() < 6.0


def test_perturb_bones_replaces_only_bones() -> None:
    shape = scale_hand(205.0)
    d = np.full((5, 3), 1.5)
    mc = np.array([2.0, -1.0, 0.0, 3.0])
    out = perturb_bones(shape, d, mc)
    np.testing.assert_allclose(out.bone_mm, shape.bone_mm + 1.5)
    np.testing.assert_allclose(out.finger_metacarpal_mm, shape.finger_metacarpal_mm + mc)
    np.testing.assert_array_equal(out.finger_cmc_mm, shape.finger_cmc_mm)
    np.testing.assert_array_equal(out.base_mm[0], shape.base_mm[0])
    assert out.hand_length_mm == shape.hand_length_mm


def test_data_path_is_configurable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert data_file(ANSUR_FILE).is_file()  # default: <repo>/data
    with pytest.raises(DataNotFoundError, match=f"set {ENV_VAR}"):
        data_dir(tmp_path / "missing")
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert data_dir() == tmp_path
    with pytest.raises(DataNotFoundError, match="is missing"):
        data_file(ANSUR_FILE)
    with pytest.raises(DataNotFoundError):
        load_ansur()
