"""The marker-set description: the built-in file, a lab's own labels, every error named."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fiberhand.evaluation import MARKER_SET
from fiberhand.glove import load_glove
from fiberhand.station.markerset import DEFAULT_MARKER_SET, MarkerSetError, load_marker_set

GLOVE = load_glove()


def _default() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(DEFAULT_MARKER_SET.read_text())
    return data


def _write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "set.json"
    path.write_text(json.dumps(data))
    return path


def test_builtin_set_covers_every_role() -> None:
    ms = load_marker_set(None, GLOVE)
    assert ms.hand_roles == tuple(MARKER_SET) and ms.hub_roles == GLOVE.hub.marker_names
    assert len(ms.label_of) == 19 + 7


def test_a_labs_own_labels_with_an_asset_prefix(tmp_path: Path) -> None:
    data = _default()
    for section in ("hub", "finger_loops", "hand"):
        data[section] = {f"LAB_{i}_{section}": role
                         for i, role in enumerate(data[section].values())}
    data["asset"], data["ignore"] = "Glove", ["wand_tip"]
    ms = load_marker_set(_write(tmp_path, data), GLOVE)
    labels = [f"Glove:{lab}" for s in ("hub", "finger_loops", "hand") for lab in data[s]]
    labels = labels[::-1] + ["Glove:wand_tip"]  # any order, plus an ignored label
    rng = np.random.default_rng(0)
    markers = rng.normal(size=(4, len(labels), 3))
    hand, hub = ms.select(labels, markers)
    role_to_label = {r: f"Glove:{lab}" for s in ("hub", "finger_loops", "hand")
                     for lab, r in data[s].items()}
    for i, role in enumerate(MARKER_SET):
        np.testing.assert_array_equal(hand[:, i], markers[:, labels.index(role_to_label[role])])
    for i, role in enumerate(GLOVE.hub.marker_names):
        np.testing.assert_array_equal(hub[:, i], markers[:, labels.index(role_to_label[role])])


def test_select_names_every_missing_and_extra_label() -> None:
    ms = load_marker_set(None, GLOVE)
    labels = [*MARKER_SET, *GLOVE.hub.marker_names]
    labels.remove("ring_distal")
    labels.remove("hub_outlet_distal")
    labels += ["RFIN", "Unknown7"]
    with pytest.raises(MarkerSetError) as err:
        ms.select(labels, np.zeros((1, len(labels), 3)), "cap.c3d")
    text = str(err.value)
    assert "cap.c3d" in text and "marker_set_v1.json" in text
    assert "missing 2 label(s) of the marker set: ring_distal, hub_outlet_distal" in text
    assert "2 label(s) not in the marker set: RFIN, Unknown7" in text


@pytest.mark.parametrize(("edit", "message"), [
    (lambda d: d["hub"].pop("hub_thumb_entrance"), "'hub' has no label for hub_thumb_entrance"),
    (lambda d: d["hand"].update(extra="no_such_marker"),
     "'hand' maps to unknown marker(s) no_such_marker"),
    (lambda d: d["finger_loops"].update(index_distal="dorsum_wrist"),
     "'finger_loops' maps to unknown marker(s) dorsum_wrist"),
    (lambda d: d["hand"].update(thumb_distal="thumb_cmc"), "label thumb_distal is used twice"),
    (lambda d: d.update(version=2), "version 2 is not supported"),
    (lambda d: d.update(format="other"), "not a marker-set file"),
    (lambda d: d.update(ignore=["thumb_cmc"]), "both used and ignored: thumb_cmc"),
    (lambda d: d.update(hub=[1, 2]), "'hub' must be an object"),
])
def test_bad_marker_set_files(tmp_path: Path, edit: Any, message: str) -> None:
    data = _default()
    edit(data)
    with pytest.raises(MarkerSetError, match="set.json") as err:
        load_marker_set(_write(tmp_path, data), GLOVE)
    assert message in str(err.value)


def test_not_json(tmp_path: Path) -> None:
    path = tmp_path / "set.json"
    path.write_text("{")
    with pytest.raises(MarkerSetError, match="not a JSON file"):
        load_marker_set(path, GLOVE)
