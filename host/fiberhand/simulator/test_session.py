"""One simulated session: frames against independent FK and forward-model oracles, C3D, seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fiberhand.evaluation import MARKER_LABELS, marker_positions, resolve_markers
from fiberhand.fiberpath import root_for_placement, route_fiber_rod, route_fiber_spline
from fiberhand.fiberpath.rod import LOOP_PLAY_MM
from fiberhand.glove import DIGITS, load_glove
from fiberhand.handmodel import LOCATOR_INDEX, forward
from fiberhand.recording import read_c3d, read_session
from fiberhand.shape import wavelengths_from_curve
from fiberhand.simulator.motion import truncate
from fiberhand.simulator.rom import rom_motion
from fiberhand.simulator.sensor import (
    FORWARD_STEP_MM,
    ErrorModel,
    glove_instance,
    session_state,
    shifted_loops,
    with_tip_run,
)
from fiberhand.simulator.session import (
    GAP_FRAMES,
    RecordedGeometry,
    gap_mask,
    loop_markers,
    simulate_session,
    world_from_hub,
)
from fiberhand.simulator.subjects import sample_subjects

GLOVE = load_glove()
SUBJECT = sample_subjects(1, 0)[0]
MOTION = truncate(rom_motion(SUBJECT.true_shape), 0.25)  # 15 frames of the protocol's start


def _simulate(path: Path, model: ErrorModel, seed: int = 4):
    instance = glove_instance(GLOVE, 1, model)
    state = session_state(GLOVE, 2, model)
    stats = simulate_session(path, GLOVE, instance, SUBJECT, 0, state, MOTION, model, seed)
    return instance, state, stats, read_session(path)


def test_world_from_hub_carries_the_hub_frame_hand_onto_the_world_hand() -> None:
    rng = np.random.default_rng(3)
    theta = MOTION.theta[5].copy()
    theta[0:3] = rng.normal(size=3)
    theta[3:6] = rng.normal(size=3) * 100.0
    state = session_state(GLOVE, 9, ErrorModel())
    pose_w = forward(SUBJECT.true_shape, theta)
    pose_h = forward(SUBJECT.true_shape, root_for_placement(state.placement, theta))
    w = world_from_hub(pose_w, pose_h)
    np.testing.assert_allclose(pose_h.landmarks @ w[:3, :3].T + w[:3, 3], pose_w.landmarks,
                               atol=1e-9)


def test_loop_markers_move_with_their_loops_not_with_the_dons_loop_offsets() -> None:
    """A loop marker: its model locator plus the loop's displacement by the tube.

    The don's loop offsets (the tube off-centre in its loop) move the loops'
    rest positions the route sees, not the markers; the spline moves none.
    """
    model = ErrorModel()
    state = session_state(GLOVE, 2, model)
    instance = glove_instance(GLOVE, 1, model)
    pose_h = forward(SUBJECT.true_shape, root_for_placement(state.placement, MOTION.theta[5]))
    looped = shifted_loops(pose_h, state)
    for digit in DIGITS:
        tunnel, fiber = instance.tunnels[digit], instance.fibers[digit]
        route = route_fiber_rod(looped, digit, tunnel, fiber)
        moved = loop_markers(pose_h, looped, digit, route)
        assert route.loops_mm is not None and len(moved) == len(route.loops_mm)
        for role, centre in route.loops_mm.items():
            j = LOCATOR_INDEX[f"{digit}_{role}"]
            np.testing.assert_allclose(moved[f"{digit}_{role}"] - pose_h.locators[j],
                                       centre - looped.locators[j], atol=1e-12)
        assert loop_markers(pose_h, looped, digit,
                            route_fiber_spline(looped, digit, tunnel, fiber)) == {}


def test_gaps_have_the_stated_rate_and_lengths() -> None:
    n = 200_000
    dropped = gap_mask(n, 60.0, 6.0, np.random.default_rng(0))
    starts = np.flatnonzero(np.diff(dropped.astype(np.int8)) == 1) + 1
    ends = np.flatnonzero(np.diff(dropped.astype(np.int8)) == -1) + 1
    assert not dropped[0]
    minutes = n / 60.0 / 60.0
    assert abs(starts.size / minutes - 6.0) < 1.0
    lengths = ends[: starts.size] - starts[: ends.size]
    assert lengths.min() >= GAP_FRAMES[0] and lengths.max() <= GAP_FRAMES[1]
    assert not gap_mask(1000, 60.0, 0.0, np.random.default_rng(0)).any()


def test_clean_session_holds_exactly_the_physics(tmp_path: Path) -> None:
    instance, state, stats, s = _simulate(tmp_path / "clean.mcap", ErrorModel.clean())
    assert stats.frames == s.n_frames == MOTION.n_frames and stats.gaps == 0
    assert s.has_wavelengths.all() and s.valid.all()
    resolved = resolve_markers(SUBJECT.true_shape)
    for k in range(s.n_frames):
        pose_w = forward(SUBJECT.true_shape, MOTION.theta[k])
        np.testing.assert_allclose(s.landmarks_mm[k], pose_w.landmarks, atol=1e-9)
        # Hand markers on the true hand; hub markers where world_from_hub puts the hub.
        w = s.world_from_hub[k]
        np.testing.assert_allclose(s.markers_mm[k, : len(MARKER_LABELS)],
                                   marker_positions(pose_w, resolved), atol=1e-9)
        np.testing.assert_allclose(s.markers_mm[k, len(MARKER_LABELS):],
                                   GLOVE.hub.markers_mm @ w[:3, :3].T + w[:3, 3], atol=1e-9)
        # Wavelengths: the forward model of the recorded true fiber, nothing added.
        for d, digit in enumerate(DIGITS):
            x = s.fibers_mm[k, d]
            n1 = np.cross(x[1] - x[0], instance.roll_reference[digit])
            expected = wavelengths_from_curve(with_tip_run(x), n1 / np.linalg.norm(n1),
                                              GLOVE.fiber, max_step_mm=FORWARD_STEP_MM).T
            np.testing.assert_allclose(s.wavelengths_pm[k, d], expected, atol=1e-6)
    c3d = read_c3d(tmp_path / "clean.c3d")
    assert c3d.names == s.marker_names
    np.testing.assert_allclose(c3d.markers_mm, s.markers_mm, atol=1e-3)  # float32 in C3D
    np.testing.assert_array_equal(c3d.t_ns, s.t_ns)


def test_loop_markers_move_with_the_loops_the_tube_pushed(tmp_path: Path) -> None:
    """With ``loop_marker_motion`` on, a marker glued on a fabric loop leaves the hand model.

    It moves with its loop, whose centre (no loop offsets here: the locator
    plus the marker's move) the tube pushed to within the loop's play of its
    axis, the recorded fiber (+ the 1 mm sampling's chord). Every other
    marker stays on the model.
    """
    model = ErrorModel.clean().with_source("loop_marker_motion", enabled=True)
    _, _, _, s = _simulate(tmp_path / "loops.mcap", model)
    resolved = resolve_markers(SUBJECT.true_shape)
    loop_names = [f"{d}_intermediate" for d in DIGITS] + [f"{d}_proximal" for d in DIGITS[1:]]
    fixed = [i for i, n in enumerate(MARKER_LABELS) if n not in loop_names]
    moves = []
    for k in range(s.n_frames):
        pose_w = forward(SUBJECT.true_shape, MOTION.theta[k])
        w = s.world_from_hub[k]
        on_model = marker_positions(pose_w, resolved)
        np.testing.assert_allclose(s.markers_mm[k, fixed], on_model[fixed], atol=1e-9)
        for name in loop_names:
            i = MARKER_LABELS.index(name)
            move = s.markers_mm[k, i] - on_model[i]
            loop = pose_w.locators[LOCATOR_INDEX[name]] + move
            fiber = s.fibers_mm[k, DIGITS.index(name.split("_")[0])] @ w[:3, :3].T + w[:3, 3]
            assert np.min(np.linalg.norm(fiber - loop, axis=1)) < LOOP_PLAY_MM + 0.5, name
            moves.append(np.linalg.norm(move))
    assert np.median(moves) > LOOP_PLAY_MM  # the tube pushed them beyond the play


def test_seeded_sessions_repeat_and_seeds_matter(tmp_path: Path) -> None:
    model = ErrorModel()
    a = _simulate(tmp_path / "a.mcap", model)[3]
    b = _simulate(tmp_path / "b.mcap", model)[3]
    c = _simulate(tmp_path / "c.mcap", model, seed=5)[3]
    for name in ("wavelengths_pm", "markers_mm", "fibers_mm", "t_ns"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.valid & c.valid, a.valid) or not np.allclose(
        np.nan_to_num(a.wavelengths_pm), np.nan_to_num(c.wavelengths_pm))
    # The glove and the don are the same: the true fibers do not depend on the recording seed.
    np.testing.assert_array_equal(a.fibers_mm, c.fibers_mm)


def test_a_sensing_world_on_recorded_geometry_equals_one_simulated_from_scratch(
        tmp_path: Path) -> None:
    """`RecordedGeometry` from the clean world skips the routes and the forward curvature and
    gives the very same recording (wavelengths, flags, truth, markers)."""
    clean = ErrorModel.clean()
    _, _, stats, clean_rec = _simulate(tmp_path / "clean.mcap", clean)
    assert stats.grating_k1k2 is None  # only kept on request
    instance = glove_instance(GLOVE, 1, clean)
    kept_stats = simulate_session(tmp_path / "kept.mcap", GLOVE, instance, SUBJECT, 0,
                                  session_state(GLOVE, 2, clean), MOTION, clean, 4,
                                  keep_curvature=True)
    kept = kept_stats.grating_k1k2
    assert kept is not None and kept.shape == (MOTION.n_frames, 5, GLOVE.fiber.n_gratings, 2)
    assert len(kept_stats.moved_markers_hub) == MOTION.n_frames
    geometry = RecordedGeometry(clean_rec.fibers_mm, clean_rec.tunnel_start_index, kept,
                                kept_stats.moved_markers_hub)
    for source in ("core_offset_um", "wavelength_noise_pm", "peak_loss", "marker_noise_mm"):
        model = clean.with_source(source, enabled=True)
        _, _, _, scratch = _simulate(tmp_path / f"{source}.mcap", model)
        instance = glove_instance(GLOVE, 1, model)
        simulate_session(tmp_path / f"{source}_shared.mcap", GLOVE, instance, SUBJECT, 0,
                         session_state(GLOVE, 2, model), MOTION, model, 4, geometry=geometry)
        shared = read_session(tmp_path / f"{source}_shared.mcap")
        for field in ("wavelengths_pm", "valid", "fibers_mm", "tunnel_start_index",
                      "markers_mm", "landmarks_mm", "world_from_hub"):
            assert np.array_equal(getattr(scratch, field), getattr(shared, field),
                                  equal_nan=field != "valid"), (source, field)
