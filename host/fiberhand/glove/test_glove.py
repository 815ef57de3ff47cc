"""Tests of the glove description file and its loader."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fiberhand.glove import DIGITS, GloveFormatError, load_glove, parse_glove
from fiberhand.glove.description import canonical_checksum, default_glove_path

REPO = Path(__file__).resolve().parents[3]
GENERATOR = REPO / "tools" / "glove_design" / "make_glove_v1.py"


def _document() -> dict:
    return json.loads(default_glove_path().read_text())


def _resealed(document: dict) -> dict:
    document["checksum"] = canonical_checksum(document)
    return document


def test_checked_in_file_matches_its_generator(tmp_path: Path) -> None:
    out = tmp_path / "glove.json"
    subprocess.run(
        [sys.executable, str(GENERATOR), "--out", str(out)], check=True, capture_output=True
    )
    assert out.read_bytes() == default_glove_path().read_bytes(), (
        "glove_v1.json differs from what tools/glove_design/make_glove_v1.py "
        "generates; regenerate it"
    )


def test_fiber_constants_match_the_paper() -> None:
    fiber = load_glove().fiber
    assert fiber.n_points == 251 and fiber.spacing_mm == 1.0
    assert np.allclose(np.degrees(fiber.core_angles_rad), [0, 120, 240])
    assert fiber.core_offset_mm == pytest.approx(0.035)
    assert fiber.n_gratings == 26
    assert fiber.bragg_nominal_pm[0] == 1511e3 and fiber.bragg_nominal_pm[-1] <= 1587e3
    assert np.allclose(np.diff(fiber.bragg_nominal_pm), 3000.0)
    # About 1.2 pm per microstrain at 1550 nm.
    at_1550 = fiber.strain_gauge_factor * 1550e3 * 1e-6
    assert 1.15 < at_1550 < 1.25
    # Grating 0 is distal: last shape index; 10 mm steps towards index 0.
    assert fiber.grating_shape_index[0] == 250 and fiber.grating_shape_index[-1] == 0


def test_tunnels_are_registrable_and_fit_the_fiber() -> None:
    glove = load_glove()
    lengths = {d: glove.tunnel(d).n_points for d in DIGITS}
    assert min(lengths, key=lengths.__getitem__) == "pinky"
    for digit in DIGITS:
        t = glove.tunnel(digit)
        steps = np.linalg.norm(np.diff(t.points_mm, axis=0), axis=1)
        assert np.allclose(steps, 1.0, atol=0.01)
        lo, hi = t.search_range
        assert 0 <= lo < hi and hi + t.n_points <= glove.fiber.n_points
        # Clearly bent: a straight tunnel leaves the roll about its axis and the
        # offset along it unobservable to curvature matching.
        tangents = np.diff(t.points_mm, axis=0)
        tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
        turning_rad = np.sum(
            np.arccos(np.clip(np.sum(tangents[1:] * tangents[:-1], axis=1), -1, 1))
        )
        assert turning_rad > 0.5, digit


def test_left_glove_is_the_mirror_image() -> None:
    right = load_glove()
    left = load_glove(handedness="left")
    assert left.handedness == "left"
    for digit in DIGITS:
        assert np.allclose(left.tunnel(digit).points_mm[:, 1], -right.tunnel(digit).points_mm[:, 1])
    assert np.allclose(left.fiber.core_angles_rad, -right.fiber.core_angles_rad)
    r = left.hub.placement.rotation
    assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    # The mirrored placement maps mirrored hub points to mirrored palm points.
    m = np.diag([1.0, -1.0, 1.0])
    p = np.array([3.0, 5.0, 7.0])
    pr = right.hub.placement
    expected = m @ (pr.rotation @ p + pr.translation_mm)
    assert np.allclose(r @ (m @ p) + left.hub.placement.translation_mm, expected)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["fiber"].pop("core_offset_um"), "fiber.core_offset_um: missing"),
        (
            lambda d: d["fiber"].__setitem__("n_gratings", "26"),
            "fiber.n_gratings: expected an integer",
        ),
        (
            lambda d: d["hub"]["tunnels"]["ring"]["points_mm"][3].pop(),
            "hub.tunnels.ring.points_mm[3]: expected 3",
        ),
        (
            lambda d: d["hub"]["tunnels"]["index"].__setitem__("search_range", [0, 999]),
            "hub.tunnels.index.search_range",
        ),
        (
            lambda d: d["hub"]["placement"].__setitem__("rotation_wxyz", [1, 1, 0, 0]),
            "quaternion norm",
        ),
        (lambda d: d.__setitem__("version", "2.0.0"), "major version '2' is not supported"),
        (lambda d: d["hub"]["markers"].pop(), "hub.markers: expected a list of 7 markers"),
        (
            lambda d: d["fiber"]["bragg_nominal_nm"].__setitem__(4, float("nan")),
            "bragg_nominal_nm[4]",
        ),
    ],
)
def test_bad_fields_are_named(edit, message: str) -> None:
    document = copy.deepcopy(_document())
    edit(document)
    with pytest.raises(GloveFormatError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_glove(_resealed(document), origin="test.json")


def test_edit_without_regeneration_is_caught() -> None:
    document = _document()
    document["fiber"]["core_offset_um"] = 36.0
    with pytest.raises(GloveFormatError, match="checksum"):
        parse_glove(document)


def test_unreadable_files_give_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(GloveFormatError, match="no such glove description file"):
        load_glove(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(GloveFormatError, match="not valid JSON"):
        load_glove(bad)
    with pytest.raises(GloveFormatError, match="handedness"):
        load_glove(handedness="both")
