"""Motive CSV: a hand-typed export as the oracle for the reader, the writer round trip, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fiberhand.station.motive import (
    SUPPORTED_VERSIONS,
    MotiveFormatError,
    read_motive_csv,
    write_motive_csv,
)

# Two labelled markers, a rigid body (skipped), an unlabeled marker (dropped), a
# quality column (skipped); frame 1 has "b" occluded (blank cells). Metres.
EXPORT = """\
Format Version,1.23,Take Name,Take 2024-01-01,Take Notes,,Capture Frame Rate,120.000000,\
Export Frame Rate,120.000000,Capture Start Time,2024-01-01 01.02.03.456 PM,Total Frames in Take,\
3,Total Exported Frames,3,Rotation Type,Quaternion,Length Units,Meters,Coordinate Space,Global

,Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Marker,\
Marker,Marker,Marker,Marker,Marker,Marker,Marker,Marker,Marker
,Name,Hub,Hub,Hub,Hub,Hub,Hub,Hub,Glove:a,Glove:a,Glove:a,Glove:a,Glove:b,Glove:b,Glove:b,\
Unlabeled 2001,Unlabeled 2001,Unlabeled 2001
,ID,1,1,1,1,1,1,1,2,2,2,2,3,3,3,4,4,4
,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Position,Position,Position,\
Marker Quality,Position,Position,Position,Position,Position,Position
Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,X,Y,Z,,X,Y,Z,X,Y,Z
10,0.083333,0,0,0,1,0.1,0.2,0.3,0.010000,0.020000,0.030000,1,-0.1,0.25,0.5,,,
11,0.091667,0,0,0,1,0.1,0.2,0.3,0.011000,0.021000,0.031000,1,,,,0.7,0.7,0.7
12,0.100000,0,0,0,1,0.1,0.2,0.3,0.012000,0.022000,0.032000,1,-0.1,0.26,0.5,,,
"""


def test_reads_a_hand_typed_export(tmp_path: Path) -> None:
    path = tmp_path / "take.csv"
    path.write_text(EXPORT.replace("\n", "\r\n"))
    m = read_motive_csv(path)
    assert m.format_version == "1.23" and m.rate_hz == 120.0
    assert m.names == ("Glove:a", "Glove:b") and m.unlabeled == 1
    assert m.skipped_types == ("Marker Marker Quality", "Rigid Body Position",
                               "Rigid Body Rotation")
    np.testing.assert_array_equal(m.frame, [10, 11, 12])
    np.testing.assert_array_equal(m.t_ns, [83333000, 91667000, 100000000])
    np.testing.assert_allclose(m.markers_mm[:, 0], [[10, 20, 30], [11, 21, 31], [12, 22, 32]])
    np.testing.assert_allclose(m.markers_mm[0, 1], [-100, 250, 500])
    assert np.isnan(m.markers_mm[1, 1]).all()  # blank cells: occluded
    assert m.up_axis is None


@pytest.mark.parametrize("version", SUPPORTED_VERSIONS)
@pytest.mark.parametrize("units", ["Meters", "Centimeters", "Millimeters"])
def test_writer_round_trip(tmp_path: Path, version: str, units: str) -> None:
    rng = np.random.default_rng(3)
    pos = rng.uniform(-900, 900, (20, 3, 3))
    pos[4, 1] = np.nan
    path = tmp_path / "w.csv"
    write_motive_csv(path, 60.0, ["p", "q", "r"], pos, first_frame=7, version=version,
                     units=units, asset="A", unlabeled=1)
    m = read_motive_csv(path)
    assert m.names == ("A:p", "A:q", "A:r") and m.unlabeled == 1 and m.format_version == version
    np.testing.assert_array_equal(m.frame, np.arange(7, 27))
    np.testing.assert_allclose(m.markers_mm, pos, atol=0.5e-6 * 1000 + 1e-9, equal_nan=True)


def _edit(tmp_path: Path, old: str, new: str) -> Path:
    path = tmp_path / "bad.csv"
    assert old in EXPORT
    path.write_text(EXPORT.replace(old, new, 1))
    return path


@pytest.mark.parametrize(("old", "new", "message"), [
    ("Format Version,1.23", "Format Version,1.10", "format version '1.10' is not supported"),
    ("Format Version,1.23", "Version,1.23", "not a Motive CSV export"),
    ("Length Units,Meters", "Length Units,Inches", "Length Units 'Inches'"),
    ("Rotation Type,Quaternion", "Rotation Type,Matrix", "Rotation Type 'Matrix'"),
    ("Coordinate Space,Global", "Coordinate Space,Local", "Global"),
    ("Frame,Time (Seconds)", "Frames,Time (Seconds)", "no 'Frame,Time"),
    ("0.011000,0.021000", "0.011000,abc", "line 9 is not numeric"),
    ("11,0.091667", "11,0.191667", "strictly increase"),
    ("11,0.091667", "11,0.090000", "off the 120 Hz grid"),
    ("Export Frame Rate,120.000000", "Export Frame Rate,-1", "must be positive"),
    (",Glove:b,Glove:b,Glove:b,", ",Glove:b,Glove:c,Glove:b,", "does not have X, Y, Z"),
])
def test_bad_exports_name_the_file_and_the_problem(tmp_path: Path, old: str, new: str,
                                                   message: str) -> None:
    path = _edit(tmp_path, old, new)
    with pytest.raises(MotiveFormatError, match="bad.csv") as err:
        read_motive_csv(path)
    assert message in str(err.value)


def test_a_stated_up_axis_is_read(tmp_path: Path) -> None:
    m = read_motive_csv(_edit(tmp_path, "Coordinate Space,Global",
                              "Coordinate Space,Global,Up Axis,Z"))
    assert m.up_axis == "z"


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no such Motive CSV"):
        read_motive_csv(tmp_path / "none.csv")
