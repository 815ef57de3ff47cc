"""EvaluationTable: JSON contents and the Table I / II text from known inputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fiberhand.evaluation import EvaluationTable, keypoint_errors


def _table() -> EvaluationTable:
    t = EvaluationTable()
    t.add("base", "range_of_motion", 3.0, 5.0, 6.0, [9.0, 5.0, 7.0, 6.0, 9.0])
    t.add("base", "range_of_motion", 3.6, 5.6, 7.0, [9.6, np.nan, 7.2, 5.6, np.nan])
    t.add("base", "range_of_motion", None, None, None, None)  # nothing valid this frame
    t.add("base", "manipulation", 3.4, 5.9, 7.2, [9.0, 5.0, 7.0, 6.0, 9.8])
    t.add("aligned", "range_of_motion", 1.7, 4.4, 4.5, [7.2, 4.0, 4.0, 3.8, 6.2])
    return t


def test_json_contents() -> None:
    d = _table().to_dict()
    rom = d["base"]["range_of_motion"]
    assert rom["n_frames"] == 3
    assert rom["fiber_to_marker_mm"] == pytest.approx(3.3)
    assert rom["mkpe_mm"] == pytest.approx(5.3)
    assert rom["fmkpe_mm"] == pytest.approx(6.5)
    fingers = rom["per_finger_fmkpe_mm"]
    assert fingers["thumb"] == pytest.approx(9.3)
    assert fingers["index"] == pytest.approx(5.0)  # only the frame where it was valid
    assert fingers["pinky"] == pytest.approx(9.0)
    assert list(fingers) == ["thumb", "index", "middle", "ring", "pinky"]
    empty = d["aligned"]["manipulation"]
    assert empty["n_frames"] == 0 and empty["mkpe_mm"] is None
    assert all(v is None for v in empty["per_finger_fmkpe_mm"].values())
    assert json.loads(json.dumps(d)) == d  # plain JSON, no NaN
    pooled = _table().pooled()["base"]
    assert pooled["n_frames"] == 4
    assert pooled["per_finger_fmkpe_mm"]["pinky"] == pytest.approx(9.4)


def test_text_layout() -> None:
    text = _table().render()
    lines = text.splitlines()
    assert lines[0] == "Table I. Pose benchmarking errors"
    assert "Fiber-to-Marker" in lines[1] and "MKPE" in lines[1] and "F.MKPE" in lines[1]
    base = next(ln for ln in lines if ln.startswith("Base"))
    cells = [c.split() for c in base.split("|")[1:]]
    assert cells == [["3.3", "3.4"], ["5.3", "5.9"], ["6.5", "7.2"]]
    aligned = next(ln for ln in lines if ln.startswith("Tunnel Aligned"))
    assert [c.split() for c in aligned.split("|")[1:]] == [["1.7", "-"], ["4.4", "-"], ["4.5", "-"]]
    t2 = text[text.index("Table II"):].splitlines()
    assert t2[1].split() == ["F.MKPE", "(mm)", "Thumb", "Index", "Middle", "Ring", "Pinky"]
    assert t2[3].split() == ["Base", "9.2", "5.0", "7.1", "5.9", "9.4"]
    assert t2[4].split() == ["Tunnel", "Aligned", "7.2", "4.0", "4.0", "3.8", "6.2"]


def test_add_frame_from_metric_results() -> None:
    t = EvaluationTable()
    ref = np.zeros((21, 3))
    est = ref + np.array([0.0, 0.0, 2.0])
    t.add_frame("aligned", "manipulation", None, keypoint_errors(est, ref))
    s = t.to_dict()["aligned"]["manipulation"]
    assert s["mkpe_mm"] == pytest.approx(2.0) and s["fmkpe_mm"] == pytest.approx(2.0)
    assert s["fiber_to_marker_mm"] is None and s["n_frames"] == 1
    assert not math.isnan(s["per_finger_fmkpe_mm"]["ring"])


def test_unknown_cell_raises() -> None:
    with pytest.raises(ValueError):
        EvaluationTable().add("tuned", "range_of_motion", 1.0)
