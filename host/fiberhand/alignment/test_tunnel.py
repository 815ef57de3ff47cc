"""Tunnel alignment recovers an injected manufacturing bias of the tunnels."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.alignment import AlignmentFrame, estimate_tunnel_alignment
from fiberhand.fiberpath import RouteModel, root_for_placement, route_fiber
from fiberhand.fiberpath.rod import LOOP_PLAY_MM
from fiberhand.glove import TunnelSpec, load_glove
from fiberhand.handmodel import (
    DIGITS,
    LOCATOR_INDEX,
    LOWER_LIMITS,
    UPPER_LIMITS,
    forward,
    scale_hand,
)
from fiberhand.registration import build_tunnel_tables, register_fiber

GLOVE = load_glove()
SHAPE = scale_hand(GLOVE.hub.placement.reference_hand_length_mm,
                   GLOVE.hub.placement.reference_hand_breadth_mm)
MULTIPLIER = 3
NOMINAL_TABLES = build_tunnel_tables(GLOVE, MULTIPLIER)


def biases(rng: np.random.Generator, same: bool) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """About 2 degrees and 1 mm per tunnel (rotation about the tunnel's centroid)."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for d in DIGITS:
        if same and out:
            out[d] = next(iter(out.values()))
            continue
        axis = rng.normal(size=3)
        r = Rotation.from_rotvec(np.radians(2.0) * axis / np.linalg.norm(axis)).as_matrix()
        c = GLOVE.tunnel(d).points_mm.mean(axis=0)
        shift = rng.normal(size=3)
        out[d] = (r, c - r @ c + 1.0 * shift / np.linalg.norm(shift))
    return out


def biased_tunnels(bias: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, TunnelSpec]:
    return {
        d: TunnelSpec(d, GLOVE.tunnel(d).points_mm @ r.T + t, GLOVE.tunnel(d).search_range)
        for d, (r, t) in bias.items()
    }


def transform_error(digit: str, estimate: tuple[np.ndarray, np.ndarray],
                    bias: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    """Angle (deg) between the rotations, and the largest displacement (mm) between the
    transforms where they act: over the tunnel's own points."""
    (r, t), (rb, tb) = estimate, bias
    angle = float(np.degrees(Rotation.from_matrix(r @ rb.T).magnitude()))
    moved = np.linalg.norm(GLOVE.tunnel(digit).points_mm @ (r - rb).T + (t - tb), axis=1)
    return angle, float(np.max(moved))


def session(bias: dict[str, tuple[np.ndarray, np.ndarray]], n_frames: int, seed: int,
            registered: bool = False, route_model: RouteModel = "spline") -> list[AlignmentFrame]:
    """Frames of fibers in biased tunnels, as the nominal tables see them.

    ``route_model="spline"`` (default): the fiber passes through the loops,
    where the markers sit, the estimator's own model, so its error is the
    estimator's alone; ``"rod"``: the simulated world, whose tube lifts off
    its loops by their play (the markers on the pushed loops' centres).

    ``registered=False``: each fiber as an exact registration against the CAD
    tunnel would place it (the true fiber moved by the inverse bias), which
    isolates the estimator. ``True``: through ``register_fiber`` at x3, whose
    own slide error (up to ~0.5 mm along a curved tunnel, i.e. a few tenths
    of a degree) then adds to the estimate.
    """
    rng = np.random.default_rng(seed)
    true_tunnels = biased_tunnels(bias)
    frames = []
    for _ in range(n_frames):
        theta = np.zeros(28)
        lo, hi = LOWER_LIMITS[6:26], UPPER_LIMITS[6:26]
        theta[6:26] = lo + (hi - lo) * rng.uniform(0.15, 0.6, 20)
        pose = forward(SHAPE, root_for_placement(GLOVE.hub.placement, theta))
        fibers, markers = {}, {}
        for d in DIGITS:
            route = route_fiber(pose, d, true_tunnels[d], GLOVE.fiber, model=route_model)
            truth = route.points_mm
            if not registered:
                rb, tb = bias[d]
                fibers[d] = (truth - tb) @ rb
            # The fiber as its own shape sensor sees it: in an arbitrary local frame.
            r_local = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
            local = truth @ r_local.T + rng.normal(0, 50, 3)
            if registered:
                reg = register_fiber(local, NOMINAL_TABLES[d])
                assert reg.ok
                fibers[d] = reg.fiber_hub_mm
            # The loop markers sit on the loops, where the tube pushed them (the rest
            # locators for a route without loop displacement); the distal one on the fixture.
            roles = ["distal", "intermediate"] + ([] if d == "thumb" else ["proximal"])
            loops = route.loops_mm or {}
            markers[d] = np.array([loops.get(role, pose.locators[LOCATOR_INDEX[f"{d}_{role}"]])
                                   for role in roles])
        frames.append(AlignmentFrame(fibers, markers))
    return frames


@pytest.mark.parametrize("scope", ["digit", "glove"])
def test_injected_tunnel_bias_is_recovered(scope: str) -> None:
    bias = biases(np.random.default_rng(11), same=(scope == "glove"))
    frames = session(bias, 8, seed=12)
    # One loop marker occluded in a frame: dropped, not used as data.
    frames[0].markers["index"][1] = np.nan
    result = estimate_tunnel_alignment(frames, DIGITS, scope=scope)  # type: ignore[arg-type]
    for d in DIGITS:
        angle, moved = transform_error(d, result.transforms[d], bias[d])
        assert angle < 0.1 and moved < 0.1, f"{d}: {angle:.3f} deg, {moved:.3f} mm"
    assert result.rms_after_mm < 0.05 < result.rms_before_mm


def test_the_loops_play_bounds_the_bias_left_in_the_rod_world() -> None:
    """With the tube lifting off its loops by their play, the estimate keeps a bias.

    A pushed loop rests with its wall on the tube, so its marker sits up to
    the play off the fiber, on the side it was dragged from; the estimator
    fits zero distance. Measured (seed 12, 8 frames): 0.16-0.32 deg and
    0.56-0.77 mm over the tunnel's points (the offset times the tunnel's
    lever), the markers' RMS after 0.11 mm. The bound: that RMS within the
    play, and the tunnel moved by at most three plays. The loop-play-aware
    estimator is the next issue's work.
    """
    bias = biases(np.random.default_rng(11), same=False)
    result = estimate_tunnel_alignment(session(bias, 8, seed=12, route_model="rod"), DIGITS)
    for d in DIGITS:
        angle, moved = transform_error(d, result.transforms[d], bias[d])
        assert angle < 0.5 and moved < 3.0 * LOOP_PLAY_MM, f"{d}: {angle:.3f} deg, {moved:.3f} mm"
    assert result.rms_after_mm < LOOP_PLAY_MM < 0.5 < result.rms_before_mm


def test_registration_outliers_do_not_pull_the_tunnels() -> None:
    bias = biases(np.random.default_rng(11), same=False)
    frames = session(bias, 12, seed=15)
    # Three frames where registration slid to a wrong minimum: 25 mm off and turned.
    turn = Rotation.from_rotvec([0.0, 0.0, np.radians(20.0)]).as_matrix()
    for k in (2, 5, 9):
        slid = {}
        for d in DIGITS:
            f = frames[k].fibers[d]
            assert f is not None
            slid[d] = (f - f[0]) @ turn.T + f[0] + np.array([25.0, -10.0, 5.0])
        frames[k] = AlignmentFrame(slid, frames[k].markers)
    result = estimate_tunnel_alignment(frames, DIGITS)
    for d in DIGITS:
        angle, moved = transform_error(d, result.transforms[d], bias[d])
        assert angle < 0.1 and moved < 0.1, f"{d}: {angle:.3f} deg, {moved:.3f} mm"
    assert result.n_rejected >= 3 * 14 * 0.8  # nearly all of the slid frames' markers


def test_bias_through_registration_is_recovered_to_its_slide_error() -> None:
    """End to end at x3: the estimate carries registration's own slide error.

    Measured (seed 12, 40 frames): 0.07-0.42 deg and 0.14-0.68 mm against the
    injected bias, while the RMS at the markers drops from ~2 mm to a few
    tenths; the bound below is that, with a margin.
    """
    bias = biases(np.random.default_rng(11), same=False)
    result = estimate_tunnel_alignment(session(bias, 40, seed=12, registered=True), DIGITS)
    for d in DIGITS:
        angle, moved = transform_error(d, result.transforms[d], bias[d])
        assert angle < 0.6 and moved < 1.0, f"{d}: {angle:.3f} deg, {moved:.3f} mm"
    assert result.rms_after_mm < 0.4 < 1.5 < result.rms_before_mm


def test_corrected_tables_reproduce_the_precomputation() -> None:
    bias = biases(np.random.default_rng(13), same=False)
    result = estimate_tunnel_alignment(session(bias, 6, seed=14), DIGITS)
    corrected = build_tunnel_tables(GLOVE, MULTIPLIER, alignment=result.transforms)
    biased_glove = dataclasses.replace(
        GLOVE, hub=dataclasses.replace(GLOVE.hub, tunnels=biased_tunnels(bias)))
    direct = build_tunnel_tables(biased_glove, MULTIPLIER)
    for d in DIGITS:
        assert np.max(np.abs(corrected[d].points_mm - direct[d].points_mm)) < 0.1
        assert np.max(np.abs(corrected[d].curvature_per_mm - direct[d].curvature_per_mm)) < 1e-6


def test_too_few_markers_is_a_clear_error() -> None:
    frames = session(biases(np.random.default_rng(1), same=True), 1, seed=2)
    with pytest.raises(ValueError, match="thumb needs at least 6 visible loop markers"):
        estimate_tunnel_alignment(frames, DIGITS)
