"""End-to-end checks of the part-1 demo: shape reconstruction + registration vs routed truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fiberhand.demo import FLEXED_DEG, DemoResult, flexed_pose, initial_n1, motion, run_demo
from fiberhand.glove import DIGITS
from fiberhand.handmodel import PARAMETER_INDEX, neutral_pose, within_limits


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> DemoResult:
    out = tmp_path_factory.mktemp("demo")
    return run_demo(out, n_frames=24, seed=1)


def test_motion_stays_in_limits_and_moves_each_digit() -> None:
    thetas = motion(120)
    assert thetas.shape == (120, 28)
    assert all(within_limits(th) for th in thetas)
    assert within_limits(flexed_pose())
    for digit, values in FLEXED_DEG.items():
        i = PARAMETER_INDEX["thumb_mcp" if digit == "thumb" else f"{digit}_pip"]
        span = np.degrees(thetas[:, i].max() - thetas[:, i].min())
        rest = np.degrees(neutral_pose()[i])
        assert span == pytest.approx(values[2] - rest, abs=1.0)  # one full period in 120 frames


def test_initial_n1_is_a_unit_normal() -> None:
    pts = np.cumsum(np.tile([0.0, 0.0, 1.0], (5, 1)), axis=0)  # tangent along z: falls back to x
    n1 = initial_n1(pts)
    assert np.isclose(np.linalg.norm(n1), 1.0) and abs(n1[2]) < 1e-12


def test_summary_written_and_complete(small_run: DemoResult) -> None:
    assert small_run.summary_path is not None
    doc = json.loads(Path(small_run.summary_path).read_text())
    assert doc["dataset"]["frames"] == 24 and doc["dataset"]["seed"] == 1
    assert doc["dataset"]["noise_pm_rms"] == 2.0
    assert list(doc["digits"]) == list(DIGITS)
    for v in doc["digits"].values():
        assert v["failures"] == 0 and v["frames_registered"] == 24
        for key in ("fiber_error_mm", "tip_error_mm", "index_error_mm", "shape_only_error_mm"):
            assert math.isfinite(v[key]["mean"]) and v[key]["max"] >= v[key]["mean"]
        assert 0.0 <= v["index_exact_rate"] <= 1.0
        assert v["reconstruct_ms_per_frame"] > 0 and v["register_ms_per_frame"] > 0


def test_seeded_runs_repeat() -> None:
    a = run_demo(None, n_frames=3, seed=5).digits
    b = run_demo(None, n_frames=3, seed=5).digits
    for d in DIGITS:
        assert a[d]["fiber_error_mm"] == b[d]["fiber_error_mm"]


def test_registration_of_the_true_route_finds_the_tunnel(small_run: DemoResult) -> None:
    # Registration alone (true geometry, no shape error): measured worst 0.43 mm of slide
    # (1.28 upsampled samples, ring) over the 120-frame default; the tip then moves up to
    # 3.8 mm because a short curved tunnel constrains the rotation weakly.
    for v in small_run.digits.values():
        assert v["oracle_registration"]["index_error_max_mm"] < 0.5


@pytest.mark.xfail(strict=True, reason=(
    "knuckle bends (radius ~10 mm at the loop height) are not resolvable by 26 gratings at "
    "10 mm; the smeared curvature next to the hub moves registration's slide by 1.3-2.3 mm "
    "on average. Measured at the default (120 frames, 2 pm, seed 0): mean fiber error "
    "2.8-7.0 mm per digit; shape alone (best rigid fit) 0.9-2.2 mm. See host/README.md."))
def test_registered_fibers_match_the_truth(small_run: DemoResult) -> None:
    for digit, v in small_run.digits.items():
        assert v["fiber_error_mm"]["mean"] < 0.5, digit
        assert v["index_exact_rate"] >= 0.9, digit
