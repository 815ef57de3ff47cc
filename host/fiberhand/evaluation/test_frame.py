"""evaluate_frame end to end on a synthetic frame with a known mocap <- hub transform."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from fiberhand.evaluation import EvaluationTable, evaluate_frame
from fiberhand.evaluation._synthetic import markers_for_pose, random_pose
from fiberhand.glove import load_glove
from fiberhand.handmodel import DIGITS, forward, neutral_pose, scale_hand


def test_synthetic_frame() -> None:
    hub = load_glove().hub.markers_mm
    shape = scale_hand(190.0)
    rng = np.random.default_rng(11)
    truth = random_pose(rng, wrist=False, root_mm=50.0)
    markers_hub = markers_for_pose(shape, truth)
    # Fibers through the loop markers (hub frame): once the mocap markers are
    # aligned back into the hub frame, each lies on its fiber (distance 0).
    fibers = {}
    for d in DIGITS:
        pts = [markers_hub[n] for n in (f"{d}_proximal", f"{d}_intermediate", f"{d}_distal")
               if n in markers_hub]
        if d == "thumb":
            pts.insert(0, markers_hub["thumb_metacarpal"])
        fibers[d] = np.array(pts)
    # Mocap frame: p_mocap = R^T (p_hub - t).
    r, t = Rotation.random(random_state=1).as_matrix(), np.array([500.0, -200.0, 900.0])
    to_mocap = {k: (v - t) @ r for k, v in markers_hub.items()}
    to_mocap["middle_intermediate"] = np.full(3, np.nan)
    hub_mocap = (hub - t) @ r
    hub_mocap[[0, 5]] = np.nan
    init = neutral_pose()
    init[0:6] = truth[0:6] + rng.normal(0.0, [0.03] * 3 + [3.0] * 3)
    est = forward(shape, truth).landmarks + np.array([1.0, 0.0, 0.0])  # glove 1 mm off
    ev = evaluate_frame(hub, hub_mocap, to_mocap, fibers, est, shape, init)
    assert ev.status == "ok" and ev.alignment is not None and ev.alignment.n_used == 5
    assert ev.digit_valid.tolist() == [True, True, False, True, True]
    assert ev.fiber is not None and ev.keypoints is not None
    np.testing.assert_allclose(ev.fiber.per_digit_mm[[0, 1, 3, 4]], 0.0, atol=1e-9)
    assert np.isnan(ev.fiber.per_digit_mm[2])
    assert abs(ev.keypoints.mkpe_mm - 1.0) < 1e-3 and abs(ev.keypoints.fmkpe_mm - 1.0) < 1e-3
    table = EvaluationTable()
    table.add_frame("base", "range_of_motion", ev.fiber, ev.keypoints)
    assert table.to_dict()["base"]["range_of_motion"]["per_finger_fmkpe_mm"]["middle"] is None

    hub_mocap[1:4] = np.nan
    none = evaluate_frame(hub, hub_mocap, to_mocap, fibers, est, shape, init)
    assert none.status == "no_alignment" and none.fiber is None
