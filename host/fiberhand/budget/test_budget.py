"""The budget end to end on a short run, and the claims its worlds rest on."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fiberhand.budget import BudgetConfig, budget_worlds
from fiberhand.budget.output import write_budget
from fiberhand.budget.worlds import GEOMETRY_SOURCES, MOCAP_SOURCES
from fiberhand.cli import main
from fiberhand.recording import read_session
from fiberhand.simulator.data import data_file
from fiberhand.simulator.sensor import DEFAULT_ERROR_SOURCES

#: The paper method: the relock counters below are its tracker's (ours has no relock).
SHORT = BudgetConfig((data_file("motion/leap/wave_hand11_right.npz"),), max_seconds=2.0,
                     method="paper")
NAMES = ("clean", "sensing_floor", "sources.marker_noise_mm")


def test_every_source_has_a_world_and_the_geometry_is_known() -> None:
    worlds = {w.name: w for w in budget_worlds()}
    assert set(worlds) == {"clean", "default", "sensing_floor",
                           *(f"sources.{n}" for n in DEFAULT_ERROR_SOURCES)}
    assert MOCAP_SOURCES | GEOMETRY_SOURCES <= set(DEFAULT_ERROR_SOURCES)
    assert worlds["sensing_floor"].recordings == "clean" and worlds["sensing_floor"].dense_truth
    for name in DEFAULT_ERROR_SOURCES:
        w = worlds[f"sources.{name}"]
        on = [n for n, s in w.model.sources.items() if s.enabled]
        assert on == [name] and w.glove == (name not in MOCAP_SOURCES)


@pytest.fixture(scope="module")
def short_budget(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("budget")
    worlds = tuple(w for w in budget_worlds() if w.name in NAMES)
    _, files = write_budget(out, SHORT, workers=1, worlds=worlds)
    assert [f.name for f in files] == ["budget.json", "budget.txt", "budget.png"]
    return out, json.loads((out / "budget.json").read_text())


def test_a_mocap_only_source_leaves_the_glove_data_as_clean(short_budget) -> None:
    out, _ = short_budget
    for phase in ("range_of_motion", "manipulation"):
        stem = f"S00_session0_{phase}.mcap"
        clean = read_session(out / "sessions" / "clean" / stem)
        noisy = read_session(out / "sessions" / "sources.marker_noise_mm" / stem)
        assert np.array_equal(clean.wavelengths_pm, noisy.wavelengths_pm, equal_nan=True)
        assert np.array_equal(clean.fibers_mm, noisy.fibers_mm)
        assert not np.array_equal(clean.markers_mm, noisy.markers_mm, equal_nan=True)


def test_budget_json_holds_every_stage(short_budget) -> None:
    _, b = short_budget
    for phase in ("range_of_motion", "manipulation"):
        clean = b["clean"][phase]
        for section, key in (("shape", "rms_mm"), ("shape", "tip_mm"),
                             ("registration", "slide_mm"), ("registration", "hub_rotation_deg"),
                             ("registration", "tip_mm"), ("ik", "tip_mm"),
                             ("ik", "true_fiber_tip_mm")):
            figure = clean[section][key]
            assert set(figure) == {"thumb", "index", "middle", "ring", "pinky", "all"}
            assert figure["all"]["n"] > 0 and figure["all"]["p95"] >= figure["all"]["median"]
        assert "over_20mm" in clean["ik"]["tip_mm"]["all"]
        assert clean["registration"]["registration_relock_checks"] > 0
        assert "registration_relocks" in clean["registration"]
        assert set(clean["end_to_end"]) == {"truth", "mocap"}
        # Clean world: the mocap's markers are exact on the hand the fit models.
        assert b["mocap_reference"]["clean"][phase]["fmkpe_mm"]["mean"] < 0.05
        # The sensing floor is below the 26 gratings, and both IKs see the same hand.
        floor = b["sensing_floor"][phase]["end_to_end"]["truth"]["fmkpe_mm"]["mean"]
        assert floor < clean["end_to_end"]["truth"]["fmkpe_mm"]["mean"]
        assert clean["ik"]["true_fiber_tip_mm"]["all"]["mean"] < 2.0
    assert b["sources"]["marker_noise_mm"]["mocap_only"]
    # Marker noise moves the mocap reference off the truth; 0.15 mm per axis.
    noisy = b["mocap_reference"]["sources.marker_noise_mm"]["range_of_motion"]
    assert 0.05 < noisy["mkpe_mm"]["mean"] < 2.0
    route = b["route"]["range_of_motion"]["index"]
    assert route["frames"] > 0 and route["min_mm"] <= route["p5_mm"] <= route["p50_mm"]
    tracker = b["tracker"]["true_fibers"]
    assert set(tracker) == {"wrong_minimum_mm", "no_relock", "relock"}


def test_budget_text_names_the_stages(short_budget) -> None:
    out, _ = short_budget
    text = (out / "budget.txt").read_text()
    for needle in ("clean: mean per stage", "sensing_floor: mean per stage",
                   "IK fingertip error, true fibers", "Tracker on true fibers",
                   "touches only the mocap lab", "smallest bend radius"):
        assert needle in text
    assert (out / "budget.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv, message", [
    (["--motion", "/nonexistent.npz"], "does not exist"),
    (["--subjects", "100000"], "hands in the glove's size range"),
])
def test_cli_refuses_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                               argv: list[str], message: str) -> None:
    assert main(["budget", "--out", str(tmp_path), "--quiet", *argv]) == 2
    assert message in capsys.readouterr().err


def test_the_grating_method_slides_less_than_the_papers(tmp_path: Path) -> None:
    """``method="fiberhand"`` runs stage 1 in the gratings' domain: in the clean world its
    slide along the tunnel is far below Algorithm 1's (registration README: 0.02 against
    1.3 mm mean); the sensing floor keeps the paper method."""
    import dataclasses

    worlds = tuple(w for w in budget_worlds() if w.name in ("clean", "sensing_floor"))
    slides = {}
    for method in ("paper", "fiberhand"):
        config = dataclasses.replace(SHORT, method=method)
        _, files = write_budget(tmp_path / method, config, workers=1, worlds=worlds)
        b = json.loads(files[0].read_text())
        assert b["config"]["method"] == method
        slides[method] = b["clean"]["range_of_motion"]["registration"]["slide_mm"]["all"]["mean"]
        floor = b["sensing_floor"]["range_of_motion"]["registration"]["slide_mm"]["all"]["mean"]
        slides[f"{method}_floor"] = floor
    assert slides["fiberhand"] < 0.1 < slides["paper"]
    assert slides["fiberhand_floor"] == slides["paper_floor"]
