"""The simulated glove and interrogator against independent oracles."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fiberhand.fiberpath import RouteModel, root_for_placement, route_fiber
from fiberhand.glove import DIGITS, load_glove
from fiberhand.handmodel import LOCATOR_INDEX, forward, neutral_pose, scale_hand
from fiberhand.shape import reconstruct_shape, wavelengths_from_curve
from fiberhand.simulator.sensor import (
    DEFAULT_ERROR_SOURCES,
    FORWARD_STEP_MM,
    ErrorModel,
    Interrogator,
    glove_instance,
    lost_peaks,
    session_state,
    shifted_loops,
    with_tip_run,
)

GLOVE = load_glove()
SHAPE = scale_hand(GLOVE.hub.placement.reference_hand_length_mm,
                   GLOVE.hub.placement.reference_hand_breadth_mm)


def only(name: str) -> ErrorModel:
    return ErrorModel.clean().with_source(name, enabled=True)


def true_fibers(theta: np.ndarray, route_model: RouteModel = "rod") -> dict[str, np.ndarray]:
    pose = forward(SHAPE, root_for_placement(GLOVE.hub.placement, theta))
    return {d: route_fiber(pose, d, GLOVE.tunnel(d), GLOVE.fiber, model=route_model).points_mm
            for d in DIGITS}


def test_clean_world_changes_nothing_and_reconstructs_the_curve() -> None:
    clean = ErrorModel.clean()
    inst = glove_instance(GLOVE, 7, clean)
    state = session_state(GLOVE, 3, clean)
    for d in DIGITS:
        assert np.array_equal(inst.tunnels[d].points_mm, GLOVE.tunnel(d).points_mm)
        assert np.array_equal(inst.fibers[d].core_angles_rad, GLOVE.fiber.core_angles_rad)
        assert inst.fibers[d].core_offset_mm == GLOVE.fiber.core_offset_mm
        assert np.all(state.loop_shift_mm[d] == 0.0)
    assert np.array_equal(state.placement.rotation, GLOVE.hub.placement.rotation)
    fibers = true_fibers(neutral_pose())
    wl, valid = Interrogator(inst, clean, seed=1).read(fibers, 0.0)
    assert wl.shape == (5, 26, 3) and valid.all()
    for k, digit in enumerate(DIGITS):
        # The nominal forward model with the glove's roll reference: nothing added.
        x = fibers[digit]
        n1 = np.cross(x[1] - x[0], inst.roll_reference[digit])
        expected = wavelengths_from_curve(with_tip_run(x), n1 / np.linalg.norm(n1), GLOVE.fiber,
                                          max_step_mm=FORWARD_STEP_MM).T
        np.testing.assert_array_equal(wl[k], expected)
        # And the reference reconstructs a shape from it (its accuracy is the
        # shape module's business: at neutral, 10 mm gratings leave 1-4 mm).
        assert reconstruct_shape(wl[k].T, GLOVE.fiber).ok


def test_noise_has_the_stated_rms() -> None:
    fibers = true_fibers(neutral_pose())
    inst = glove_instance(GLOVE, 7, ErrorModel.clean())
    clean, _ = Interrogator(inst, ErrorModel.clean(), seed=1).read(fibers, 0.0)
    noisy = Interrogator(inst, only("wavelength_noise_pm"), seed=2)
    diffs = np.array([noisy.read(fibers, k / 60.0)[0] - clean for k in range(40)])
    assert np.std(diffs) == pytest.approx(DEFAULT_ERROR_SOURCES["wavelength_noise_pm"].magnitude,
                                          rel=0.05)
    assert abs(np.mean(diffs)) < 0.05


def test_temperature_drift_is_common_mode_and_thermal() -> None:
    fibers = true_fibers(neutral_pose())
    inst = glove_instance(GLOVE, 7, ErrorModel.clean())
    clean, _ = Interrogator(inst, ErrorModel.clean(), seed=1).read(fibers, 0.0)
    warm = Interrogator(inst, only("temperature_drift_k"), seed=3)
    temps = []
    for k in range(600):
        wl, _ = warm.read(fibers, float(k))  # 1 s steps over 10 min
        temps.append(warm.temperature_k)
        shift = wl - clean
        # lambda_nominal * thermal * dT on every core of every grating.
        f = GLOVE.fiber
        expected = f.bragg_nominal_pm * f.thermal_coeff_per_k * warm.temperature_k
        np.testing.assert_allclose(shift, np.broadcast_to(expected[None, :, None], shift.shape),
                                   atol=1e-6)
    assert 0.3 < np.std(temps) < 2.0  # stationary RMS 1 K, 10 correlation times


def _merged_or_outside(wl: np.ndarray, resolution: float) -> np.ndarray:
    """Brute force: a peak is lost if another peak of its core is within the resolution,
    or it lies more than one 3 nm slot outside the nominal comb."""
    nominal = GLOVE.fiber.bragg_nominal_pm
    lost = (wl < nominal.min() - 3000.0) | (wl > nominal.max() + 3000.0)
    for c in range(wl.shape[1]):
        for k in range(wl.shape[0]):
            others = np.delete(wl[:, c], k)
            lost[k, c] |= bool(np.any(np.abs(others - wl[k, c]) < resolution))
    return lost


def test_lost_peaks_merge_or_leave_the_spectrum() -> None:
    nominal = GLOVE.fiber.bragg_nominal_pm
    assert np.allclose(np.diff(nominal), 3000.0)
    wl = np.repeat(nominal[:, None], 3, axis=1)
    wl[4, 0] = nominal[5] - 100.0  # merges with grating 5 of the same core
    wl[0, 1] = nominal.min() - 3100.0  # beyond the spectrum
    wl[10, 2] = nominal[11] - 250.0  # 250 pm from its neighbour: merged
    wl[20, 2] = nominal[21] - 350.0  # 350 pm: resolved
    lost = lost_peaks(wl, nominal, 300.0)
    assert sorted(zip(*np.nonzero(lost), strict=True)) == [(0, 1), (4, 0), (5, 0), (10, 2),
                                                            (11, 2)]
    assert np.array_equal(lost, _merged_or_outside(wl, 300.0))


def test_interrogator_loses_exactly_the_merged_peaks_of_a_tight_curl() -> None:
    theta = neutral_pose()
    theta[10:14] = np.radians([85.0, 0.0, 100.0, 70.0])  # index in a tight curl
    # The spline's curl (about 6 mm radius at the PIP): tight enough to merge
    # peaks. The rod's stays above 9 mm and merges none in this pose.
    fibers = true_fibers(theta, route_model="spline")
    inst = glove_instance(GLOVE, 7, ErrorModel.clean())
    clean, valid_all = Interrogator(inst, ErrorModel.clean(), seed=1).read(fibers, 0.0)
    assert valid_all.all()
    wl, valid = Interrogator(inst, only("peak_loss"), seed=1).read(fibers, 0.0)
    expected = np.stack([_merged_or_outside(clean[d], 300.0) for d in range(5)])
    assert expected[1].any(), "the curl should merge some index peaks"
    assert np.array_equal(~valid, expected)
    assert np.all(np.isnan(wl[~valid])) and np.array_equal(wl[valid], clean[valid])


def test_glove_bias_is_per_glove_with_the_stated_spread() -> None:
    model = ErrorModel()
    a, b = glove_instance(GLOVE, 5, model), glove_instance(GLOVE, 5, model)
    assert all(np.array_equal(a.tunnels[d].points_mm, b.tunnels[d].points_mm) for d in DIGITS)
    angles = []
    for seed in range(200):
        inst = glove_instance(GLOVE, seed, model)
        for d in DIGITS:
            r, t = inst.tunnel_bias[d]
            angles.append(Rotation.from_matrix(r).as_rotvec())
            # The rotation is about the tunnel's centroid: it moves by t's random part only.
            c = GLOVE.tunnel(d).points_mm.mean(axis=0)
            assert np.linalg.norm(r @ c + t - c) < 6 * 0.3
    rms_deg = np.degrees(np.sqrt(np.mean(np.square(angles))))
    assert rms_deg == pytest.approx(0.8, rel=0.1)


def test_loop_shift_moves_loops_sideways_only() -> None:
    state = session_state(GLOVE, 11, only("loop_shift_mm"))
    pose = forward(SHAPE, root_for_placement(GLOVE.hub.placement, neutral_pose()))
    moved = shifted_loops(pose, state)
    for d, digit in enumerate(DIGITS):
        distal = LOCATOR_INDEX[f"{digit}_distal"]
        assert np.array_equal(moved.locators[distal], pose.locators[distal])
        delta = moved.locators[LOCATOR_INDEX[f"{digit}_intermediate"]] - pose.locators[
            LOCATOR_INDEX[f"{digit}_intermediate"]]
        assert abs(delta @ pose.segment_rotation[d, 1, :, 0]) < 1e-12  # not along the bone
        assert np.linalg.norm(delta) == pytest.approx(abs(state.loop_shift_mm[digit][0]))
    other = session_state(GLOVE, 12, only("loop_shift_mm"))
    assert not np.array_equal(other.loop_shift_mm["index"], state.loop_shift_mm["index"])


def test_error_model_rejects_unknown_and_bad_settings() -> None:
    with pytest.raises(KeyError, match="unknown error source 'humidity'"):
        ErrorModel().with_source("humidity", enabled=True)
    with pytest.raises(ValueError, match="magnitude must be finite"):
        ErrorModel().with_source("wavelength_noise_pm", magnitude=float("nan"))
    assert ErrorModel().with_source("wavelength_noise_pm", enabled=False).magnitude(
        "wavelength_noise_pm") == 0.0


def test_hub_seat_spread_is_flatter_along_the_dorsal_normal() -> None:
    model = ErrorModel()
    nominal = GLOVE.hub.placement
    shifts, turns = [], []
    for seed in range(600):
        p = session_state(GLOVE, seed, model).placement
        shifts.append(p.translation_mm - nominal.translation_mm)
        turns.append(Rotation.from_matrix(p.rotation @ nominal.rotation.T).as_rotvec())
    np.testing.assert_allclose(np.std(shifts, axis=0), [2.0, 2.0, 0.5], rtol=0.1)
    np.testing.assert_allclose(np.degrees(np.std(turns, axis=0)), [1.0, 1.0, 2.0], rtol=0.1)
