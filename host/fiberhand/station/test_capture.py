"""Captures in both formats land in one lab frame; wrong axes or units are caught by the hub."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fiberhand.glove import load_glove
from fiberhand.recording import read_c3d
from fiberhand.station.capture import TO_LAB, CaptureError, check_axes, read_capture
from fiberhand.station.markerset import load_marker_set
from fiberhand.station.motive import write_motive_csv

GLOVE = load_glove()
MS = load_marker_set(None, GLOVE)


def _hub(cap: object) -> np.ndarray:
    _, hub = MS.select(cap.names, cap.markers_mm)  # type: ignore[attr-defined]
    return hub


def test_c3d_and_motive_give_the_same_lab_markers(captures: dict[str, Path]) -> None:
    c3d = read_capture(captures["a_c3d"])
    csv = read_capture(captures["a_csv"])
    assert (c3d.format, c3d.up, csv.format, csv.up) == ("c3d", "z", "motive-csv", "y")
    np.testing.assert_array_equal(c3d.t_ns, read_c3d(captures["a_c3d"]).t_ns)
    assert np.max(np.abs(c3d.t_ns - csv.t_ns)) < 1000  # Motive's 1 us time column
    np.testing.assert_allclose(csv.markers_mm, c3d.markers_mm, atol=1e-3, equal_nan=True)
    for cap in (c3d, csv):
        check = check_axes(cap, _hub(cap), GLOVE)
        assert abs(check.scale - 1.0) < 0.01 and check.hub_rms_mm < 1.0
        assert check.up_angle_deg < 30.0


def test_a_y_up_file_read_as_z_up_is_refused(captures: dict[str, Path]) -> None:
    cap = read_capture(captures["a_csv"], up="z")
    with pytest.raises(CaptureError, match=r"configured Z up.*file's \+Y axis.*pass --up y"):
        check_axes(cap, _hub(cap), GLOVE)


def test_a_z_up_file_read_as_y_up_is_refused(captures: dict[str, Path]) -> None:
    cap = read_capture(captures["a_c3d"], up="y")
    with pytest.raises(CaptureError, match=r"configured Y up.*file's \+Z axis.*pass --up z"):
        check_axes(cap, _hub(cap), GLOVE)


def _rewrite(src: Path, dst: Path, transform: np.ndarray, scale: float = 1.0) -> Path:
    c = read_c3d(src)
    write_motive_csv(dst, c.rate_hz, c.names, scale * c.markers_mm @ transform.T)
    return dst


def test_a_mirrored_capture_is_refused(captures: dict[str, Path], tmp_path: Path) -> None:
    mirror = TO_LAB["y"].T @ np.diag([-1.0, 1.0, 1.0])  # Y up, then x flipped: left-handed
    cap = read_capture(_rewrite(captures["a_c3d"], tmp_path / "m.csv", mirror))
    with pytest.raises(CaptureError, match="only as a mirror image"):
        check_axes(cap, _hub(cap), GLOVE)


def test_wrong_units_are_refused(captures: dict[str, Path], tmp_path: Path) -> None:
    # Millimetre values in a file whose header says metres: 1000x the hub's spacing.
    cap = read_capture(_rewrite(captures["a_c3d"], tmp_path / "u.csv", TO_LAB["y"].T, 1000.0))
    with pytest.raises(CaptureError, match="1000 times their design spacing"):
        check_axes(cap, _hub(cap), GLOVE)


def test_a_stated_up_axis_must_match(captures: dict[str, Path], tmp_path: Path) -> None:
    text = captures["a_csv"].read_text().replace("Coordinate Space,Global",
                                                 "Coordinate Space,Global,Up Axis,Z", 1)
    path = tmp_path / "stated.csv"
    path.write_text(text)
    with pytest.raises(CaptureError, match="header says Up Axis Z"):
        read_capture(path)
    assert read_capture(path, up="z").up == "z"


def test_unknown_format(tmp_path: Path) -> None:
    with pytest.raises(CaptureError, match="unknown mocap format '.trc'"):
        read_capture(tmp_path / "x.trc")
