"""The reference over a recording: the stages match the per-frame algorithms run by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fiberhand.glove import DIGITS, load_glove
from fiberhand.reference import (
    RegisteredSession,
    calibrate_placement,
    register_session,
    solve_session,
)
from fiberhand.registration import FiberRegistrar, GratingRegistrar, build_tunnel_tables
from fiberhand.shape import reconstruct_shape
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel, session_state

GLOVE = load_glove()
TABLES = build_tunnel_tables(GLOVE, 3)


def test_register_session_is_the_per_frame_algorithm(tmp_path: Path) -> None:
    _, s = short_session(tmp_path / "s.mcap", ErrorModel(), seconds=0.5)
    reg = register_session(s, GLOVE.fiber, TABLES)
    registrars = {d: FiberRegistrar(TABLES[d]) for d in DIGITS}
    g = 0
    for k in np.flatnonzero(s.has_wavelengths):
        for i, d in enumerate(DIGITS):
            wl = np.where(s.valid[k, i], s.wavelengths_pm[k, i], np.nan)
            shape = reconstruct_shape(wl.T, GLOVE.fiber)
            if not shape.ok or shape.points is None:
                assert not reg.ok[g, i] and reg.shape_failed[g, i]
                registrars[d].reset()
                continue
            r = registrars[d].register(shape.points, s.t_ns[k] / 1e9)
            assert reg.ok[g, i] == r.ok
            if r.ok:
                np.testing.assert_array_equal(reg.fibers_mm[g, i], r.fiber_hub_mm)
        g += 1
    assert g == reg.t_ns.size == int(s.has_wavelengths.sum())


def test_ik_on_the_true_fibers_finds_the_true_pose(tmp_path: Path) -> None:
    # The spline route: the fibers pass through the loop locators, the IK's own model.
    subject, s = short_session(tmp_path / "clean.mcap", ErrorModel.clean(), seconds=0.2,
                               route_model="spline")
    n = s.n_frames
    truth = RegisteredSession(s.t_ns, s.fibers_mm, np.ones((n, 5), dtype=bool),
                              s.tunnel_start_index, np.zeros((n, 5), dtype=bool), 0.0)
    placement = session_state(GLOVE, 2, ErrorModel.clean()).placement
    posed = solve_session(truth, subject.true_shape, placement)
    inv = np.linalg.inv(s.world_from_hub)
    true_hub = np.einsum("tij,tkj->tki", inv[:, :3, :3], s.landmarks_mm) + inv[:, None, :3, 3]
    err = np.linalg.norm(posed.landmarks_mm - true_hub, axis=2)
    assert posed.converged.all()
    assert err.max() < 1.0, err.max()


def test_self_calibration_needs_frames_with_three_fibers(tmp_path: Path) -> None:
    subject, s = short_session(tmp_path / "c.mcap", ErrorModel.clean(), seconds=0.1)
    reg = register_session(s, GLOVE.fiber, TABLES)
    few = RegisteredSession(reg.t_ns, reg.fibers_mm, reg.ok & (np.arange(5) < 2),
                            reg.start_index_mm, reg.shape_failed, 0.0)
    with pytest.raises(ValueError, match="3 registered fibers"):
        calibrate_placement(few, subject.model_shape, GLOVE.hub.placement)


def test_the_grating_method_finds_the_true_tunnel_starts(tmp_path: Path) -> None:
    """method="fiberhand" is each digit's GratingRegistrar, frame by frame; on a clean
    recording its starts are the simulator's true ones (0.017 mm mean in the
    registration README's study)."""
    _, s = short_session(tmp_path / "s.mcap", ErrorModel.clean(), seconds=0.5)
    reg = register_session(s, GLOVE.fiber, TABLES, method="fiberhand")
    frames = np.flatnonzero(s.has_wavelengths)
    assert reg.ok.all() and not reg.shape_failed.any()
    np.testing.assert_allclose(reg.start_index_mm, s.tunnel_start_index[frames], atol=0.2)
    registrars = {d: GratingRegistrar(TABLES[d], GLOVE.fiber) for d in DIGITS}
    for g, k in enumerate(frames):
        for i, d in enumerate(DIGITS):
            wl = np.where(s.valid[k, i], s.wavelengths_pm[k, i], np.nan)
            r = registrars[d].register(wl.T, s.t_ns[k] / 1e9)
            np.testing.assert_array_equal(reg.fibers_mm[g, i], r.fiber_hub_mm)
    with pytest.raises(ValueError, match="expected one of paper, fiberhand"):
        register_session(s, GLOVE.fiber, TABLES, method="grating")  # type: ignore[arg-type]
