"""Loading and validating Leap recordings: good files load, malformed ones name the field."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fiberhand.handmodel import scale_hand
from fiberhand.simulator._synthetic import leap_arrays_from_theta, smooth_trajectory
from fiberhand.simulator.motion import (
    LEAP_JOINTS,
    Motion,
    MotionFormatError,
    leap_files,
    load_leap,
    parse_leap,
)


def _arrays(n: int = 20) -> dict[str, Any]:
    t = np.arange(n) / 60.0
    return leap_arrays_from_theta(scale_hand(190.0), smooth_trajectory(t, 3), t)


def test_synthetic_arrays_parse() -> None:
    rec = parse_leap(_arrays(), "syn")
    assert rec.joints.shape == (20, 5, 4, 3)
    assert rec.hand_type == "right" and rec.n_dropped == 0


def test_all_real_files_load() -> None:
    files = leap_files()
    assert len(files) == 33
    total = 0.0
    for f in files:
        rec = load_leap(f)
        assert rec.joints.shape[1:] == (5, 4, 3)
        assert rec.hand_type in ("left", "right")
        total += float(rec.t[-1] - rec.t[0])
    assert 150.0 < total < 200.0  # data README: about 3 minutes


def test_carp_file_selects_the_four_joints() -> None:
    path = next(f for f in leap_files() if f.stem.startswith("pinch-57fps"))
    with np.load(path) as npz:
        raw = npz["joints"].astype(np.float64)
        keys = [str(k) for k in npz["joint_keys"]]
    assert keys[0] == "carpPosition"
    rec = load_leap(path)
    np.testing.assert_array_equal(rec.joints, raw[:, :, 1:, :])
    assert LEAP_JOINTS == ("mcp", "pip", "dip", "tip")


@pytest.mark.parametrize("key", ["t", "joints", "joint_keys", "palm", "palm_normal",
                                 "direction", "hand_type"])
def test_missing_key_names_it(key: str) -> None:
    a = _arrays()
    del a[key]
    with pytest.raises(MotionFormatError, match=f"field '{key}': missing"):
        parse_leap(a, "syn")


def test_wrong_shapes_name_the_field() -> None:
    a = _arrays()
    a["joints"] = a["joints"][:, :4]
    with pytest.raises(MotionFormatError, match="field 'joints': must have shape"):
        parse_leap(a, "syn")
    a = _arrays()
    a["palm"] = a["palm"][:-1]
    with pytest.raises(MotionFormatError, match="field 'palm': must have shape"):
        parse_leap(a, "syn")
    a = _arrays()
    a["t"] = a["t"][:, None]
    with pytest.raises(MotionFormatError, match="field 't'"):
        parse_leap(a, "syn")
    a = _arrays()
    a["direction"] = np.array(["x"] * 20)
    with pytest.raises(MotionFormatError, match="field 'direction': must be numeric"):
        parse_leap(a, "syn")


def test_time_must_increase() -> None:
    a = _arrays()
    a["t"][7] = a["t"][6]
    with pytest.raises(MotionFormatError, match="field 't': not strictly increasing at index 7"):
        parse_leap(a, "syn")
    a = _arrays()
    a["t"][3] = np.nan
    with pytest.raises(MotionFormatError, match="field 't': non-finite time at index 3"):
        parse_leap(a, "syn")


def test_joint_keys_hand_type_and_finger_order() -> None:
    a = _arrays()
    a["joint_keys"] = np.array(["mcpPosition", "pipPosition", "dipPosition", "nail"])
    with pytest.raises(MotionFormatError, match=r"field 'joint_keys'.*missing \['tip'\]"):
        parse_leap(a, "syn")
    a = _arrays()
    a["hand_type"] = np.array("both")
    with pytest.raises(MotionFormatError, match="field 'hand_type'"):
        parse_leap(a, "syn")
    a = _arrays()
    a["finger_order"] = np.array(["index", "thumb", "middle", "ring", "pinky"])
    with pytest.raises(MotionFormatError, match="field 'finger_order'"):
        parse_leap(a, "syn")


def test_nan_rows_are_flagged_not_fatal() -> None:
    a = _arrays()
    a["joints"][4, 2, 1, 0] = np.nan
    a["palm"][9] = np.inf
    a["palm_normal"][12] = 0.0  # degenerate: not a unit vector
    rec = parse_leap(a, "syn")
    assert np.flatnonzero(~rec.valid).tolist() == [4, 9, 12]
    a = _arrays()
    a["joints"][:] = np.nan
    with pytest.raises(MotionFormatError, match="only 0 of 20 frames are usable"):
        parse_leap(a, "syn")


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(MotionFormatError, match="no such motion file"):
        load_leap(tmp_path / "nope.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip archive")
    with pytest.raises(MotionFormatError, match="junk.npz: not a readable .npz"):
        load_leap(junk)
    a = _arrays()
    del a["palm"]
    np.savez(tmp_path / "nopalm.npz", **a)
    with pytest.raises(MotionFormatError, match="nopalm: field 'palm': missing"):
        load_leap(tmp_path / "nopalm.npz")


def test_motion_checks_its_shapes() -> None:
    t = np.arange(3) / 60.0
    with pytest.raises(ValueError, match="mismatch"):
        Motion(t, np.zeros((2, 28)), "x", "manipulation", 60.0, np.zeros(3),
               np.zeros(3, dtype=np.uint8))
    with pytest.raises(ValueError, match="phase"):
        Motion(t, np.zeros((3, 28)), "x", "other", 60.0, np.zeros(3),  # type: ignore[arg-type]
               np.zeros(3, dtype=np.uint8))
