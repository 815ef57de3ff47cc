"""Tests of the fiber routing geometry against the hand model it follows."""

from __future__ import annotations

import numpy as np
import pytest

from fiberhand.fiberpath import (
    RouteModel,
    root_for_placement,
    route_fiber,
    route_fiber_rod,
    route_fiber_spline,
)
from fiberhand.fiberpath._common import DISTAL_RUN_MM, FiberRoute
from fiberhand.fiberpath.bend import circumradius_mm
from fiberhand.fiberpath.rod import BORE_PLAY_MM, LOOP_PLAY_MM
from fiberhand.fiberpath.route import BORE_LENGTH_MM, _tunnel_path, rod_problem
from fiberhand.glove import load_glove
from fiberhand.handmodel import (
    DIGITS,
    LOCATOR_INDEX,
    LOWER_LIMITS,
    PARAMETER_INDEX,
    UPPER_LIMITS,
    forward,
    neutral_pose,
    scale_hand,
)


@pytest.fixture(scope="module")
def posed():
    glove = load_glove()
    p = glove.hub.placement
    shape = scale_hand(p.reference_hand_length_mm, p.reference_hand_breadth_mm)
    theta = root_for_placement(p, neutral_pose())
    return glove, forward(shape, theta)


def test_root_puts_the_palm_on_the_placement(posed) -> None:
    glove, pose = posed
    p = glove.hub.placement
    # p_palm = R p_hub + t  <=>  the palm frame in the hub frame is (R^T, -R^T t).
    assert np.allclose(pose.palm_rotation, p.rotation.T, atol=1e-12)
    assert np.allclose(pose.palm_origin, -p.rotation.T @ p.translation_mm, atol=1e-9)


@pytest.mark.parametrize("model", ["rod", "spline"])
@pytest.mark.parametrize("digit", DIGITS)
def test_route_passes_the_loops_and_the_tunnel(posed, digit: str, model: RouteModel) -> None:
    glove, pose = posed
    route = route_fiber(pose, digit, glove.tunnel(digit), glove.fiber, model=model)
    x = route.points_mm
    assert x.shape == (glove.fiber.n_points, 3)
    assert np.allclose(np.linalg.norm(np.diff(x, axis=0), axis=1), 1.0, atol=2e-3)
    # Distal grating on the distal locator, distal direction along the bone.
    d = DIGITS.index(digit)
    assert np.allclose(x[-1], pose.locators[LOCATOR_INDEX[f"{digit}_distal"]], atol=1e-9)
    direction = (x[-1] - x[-6]) / np.linalg.norm(x[-1] - x[-6])
    assert np.allclose(direction, pose.distal_axis[d], atol=1e-9)
    # Every loop lies on the fiber (within the chord of the 1 mm sampling): the
    # spline's on its rest locator; the rod's where the tube pushed it, whose
    # centre is then within the loop's play of the tube's axis.
    roles = ["intermediate"] + ([] if digit == "thumb" else ["proximal"])
    for role in roles:
        if model == "spline":
            loop, allowed = pose.locators[LOCATOR_INDEX[f"{digit}_{role}"]], 0.0
        else:
            assert route.loops_mm is not None
            loop, allowed = route.loops_mm[role], LOOP_PLAY_MM
        gap = np.min(np.linalg.norm(x - loop, axis=1))
        assert gap < allowed + 0.5 + 1e-6
    # The tunnel points lie on the fiber, and the reported start index is where it begins.
    tunnel = glove.tunnel(digit).points_mm
    j = route.tunnel_start_mm
    assert (
        route.complete
        and glove.tunnel(digit).search_range[0] <= j <= glove.tunnel(digit).search_range[1]
    )
    i0 = int(np.floor(j))
    frac = j - i0
    at_start = (1 - frac) * x[i0] + frac * x[i0 + 1]
    assert np.linalg.norm(at_start - tunnel[0]) < 0.01
    for p in tunnel[:: max(len(tunnel) // 8, 1)]:
        assert np.min(np.linalg.norm(x - p, axis=1)) < 0.5 + 1e-6


@pytest.mark.parametrize("digit", DIGITS)
def test_fiber_wraps_flexed_knuckles_instead_of_cutting_through(digit: str) -> None:
    """At full flexion the fiber keeps the loop height over every joint centre.

    Independent of the wrapping rule: the distance of the sampled fiber from
    each joint centre of the digit, against the locator heights (within the
    1 mm chord of the sampling).
    """
    glove = load_glove()
    p = glove.hub.placement
    shape = scale_hand(p.reference_hand_length_mm, p.reference_hand_breadth_mm)
    digits_flexed = np.where(np.arange(len(UPPER_LIMITS)) >= 6, UPPER_LIMITS, 0.0)
    digits_flexed[26:] = 0.0  # wrist straight
    theta = root_for_placement(p, digits_flexed)
    pose = forward(shape, theta)
    x = route_fiber(pose, digit, glove.tunnel(digit), glove.fiber).points_mm
    d = DIGITS.index(digit)
    joints = [2, 1] if digit == "thumb" else [2, 1, 0]
    lowest = min(
        shape.locator_height_mm[LOCATOR_INDEX[f"{digit}_{role}"]]
        for role in (["distal", "intermediate"] + ([] if digit == "thumb" else ["proximal"]))
    )
    for seg in joints:
        gap = np.min(np.linalg.norm(x - pose.segment_origin[d, seg], axis=1))
        assert gap > lowest - 0.5, f"{digit} joint {seg}: {gap:.2f} mm"


@pytest.mark.parametrize("digit", DIGITS)
def test_rod_clamps_lie_outside_the_skin_and_the_rest_pose_solves(posed, digit: str) -> None:
    """Both clamps on or above the skin (the thumb's tunnel entrance lies over its metacarpal)."""
    glove, pose = posed
    d = DIGITS.index(digit)
    axis = pose.distal_axis[d]
    start = pose.locators[LOCATOR_INDEX[f"{digit}_distal"]] - DISTAL_RUN_MM * axis
    tun = _tunnel_path(glove.tunnel(digit))
    problem = rod_problem(pose, digit, start, -axis, tun.entrance, -tun.entrance_dir)
    depth, _ = problem.skin.depth(np.vstack([problem.start, problem.end]))
    assert depth.max() < 1e-9
    route = route_fiber_rod(pose, digit, glove.tunnel(digit), glove.fiber)
    assert route.converged


def test_rod_warm_start_over_a_flexion_matches_cold(posed) -> None:
    """Warm starts from the previous frame over a closing fist (1 s at 60 Hz, every 4th frame).

    Both converge, and agree.
    """
    glove, _ = posed
    p = glove.hub.placement
    shape = scale_hand(p.reference_hand_length_mm, p.reference_hand_breadth_mm)
    flexed = np.where(np.arange(len(UPPER_LIMITS)) >= 6, UPPER_LIMITS, 0.0)
    flexed[26:] = 0.0
    prev: dict[str, FiberRoute | None] = {d: None for d in DIGITS}
    worst = 0.0
    for s in np.linspace(0.0, 1.0, 16):
        pose = forward(shape, root_for_placement(p, s * flexed))
        for digit in DIGITS:
            tunnel = glove.tunnel(digit)
            warm = route_fiber_rod(pose, digit, tunnel, glove.fiber, prev[digit])
            cold = route_fiber_rod(pose, digit, tunnel, glove.fiber)
            assert warm.converged and cold.converged
            worst = max(worst, float(np.abs(warm.points_mm - cold.points_mm).max()))
            prev[digit] = warm
    assert worst < 0.05, worst


@pytest.mark.parametrize("digit", DIGITS)
def test_rod_reports_where_it_pushed_each_loop(posed, digit: str) -> None:
    """Each loop's centre: at rest while the rod is within the play, else dragged along.

    A dragged loop's centre lies exactly the play from the rod (the rod on its
    wall), on the line from its rest locator to the rod, moved by the spring's
    stretch; the spline reports no loops (it passes through the rest locators).
    """
    glove, pose = posed
    route = route_fiber_rod(pose, digit, glove.tunnel(digit), glove.fiber)
    assert route.loops_mm is not None and route.rod_nodes_mm is not None
    assert set(route.loops_mm) == ({"intermediate"} | (set() if digit == "thumb" else {"proximal"}))
    x = route.rod_nodes_mm
    fine = np.vstack([np.linspace(a, b, 200) for a, b in zip(x[:-1], x[1:], strict=True)])
    for role, centre in route.loops_mm.items():
        rest = pose.locators[LOCATOR_INDEX[f"{digit}_{role}"]]
        near = fine[np.argmin(np.linalg.norm(fine - rest, axis=1))]
        gap = float(np.linalg.norm(near - rest))
        moved = float(np.linalg.norm(centre - rest))
        if gap <= LOOP_PLAY_MM:
            assert moved == 0.0
        else:
            assert moved == pytest.approx(gap - LOOP_PLAY_MM, abs=0.01)
            assert float(np.linalg.norm(near - centre)) == pytest.approx(LOOP_PLAY_MM, abs=0.01)
            cos = float((centre - rest) @ (near - rest)) / (moved * gap)
            assert cos > 0.999
    assert route_fiber_spline(pose, digit, glove.tunnel(digit), glove.fiber).loops_mm is None


def test_rod_warm_start_from_a_distant_pose_still_converges(posed) -> None:
    """A warm start from an unrelated pose (a tracking glitch) falls back to the cold start.

    Five random pairs of poses within the joint limits: without the fallback
    the middle finger's warm solve of the fifth pair stalls.
    """
    glove, _ = posed
    p = glove.hub.placement
    shape = scale_hand(p.reference_hand_length_mm, p.reference_hand_breadth_mm)
    rng = np.random.default_rng(0)
    lo, hi = LOWER_LIMITS[6:26], UPPER_LIMITS[6:26]
    for _ in range(5):
        a, b = np.zeros(len(UPPER_LIMITS)), np.zeros(len(UPPER_LIMITS))
        a[6:26] = lo + (hi - lo) * rng.uniform(0, 1, 20)
        b[6:26] = lo + (hi - lo) * rng.uniform(0, 1, 20)
        pose_a, pose_b = (forward(shape, root_for_placement(p, t)) for t in (a, b))
        for digit in DIGITS:
            tunnel = glove.tunnel(digit)
            before = route_fiber_rod(pose_a, digit, tunnel, glove.fiber)
            assert route_fiber_rod(pose_b, digit, tunnel, glove.fiber, before).converged, digit


@pytest.mark.parametrize("flexion", [0.0, 0.6])
def test_rod_tilts_in_the_bore_without_a_curvature_jump_at_the_entrance(flexion: float) -> None:
    """The rod runs on into the hub's bore (clamped deeper along the tunnel): inside, it keeps
    within the bore's play of the centerline (plus the wall's compliance), and its 1 mm
    curvature has no jump at the entrance (measured: at most 7 1/m between 1 mm samples);
    clamped rigidly at the entrance (``bore_mm=0``) the middle finger's jumps
    by about 57 1/m there at rest."""
    glove = load_glove()
    p = glove.hub.placement
    shape = scale_hand(p.reference_hand_length_mm, p.reference_hand_breadth_mm)
    flexed = np.where(np.arange(len(UPPER_LIMITS)) >= 6, UPPER_LIMITS, 0.0)
    flexed[26:] = 0.0
    pose = forward(shape, root_for_placement(p, flexion * flexed))

    def entrance_jump(route: FiberRoute, entrance: np.ndarray) -> float:
        x = route.points_mm
        kappa = 1.0 / circumradius_mm(x)  # 1/mm; sample j is point j + 1
        ie = int(np.argmin(np.linalg.norm(x - entrance, axis=1)))
        return float(np.abs(np.diff(kappa[ie - 9 : ie + 8])).max())

    for digit in DIGITS:
        tunnel = glove.tunnel(digit)
        tun = _tunnel_path(tunnel)
        route = route_fiber_rod(pose, digit, tunnel, glove.fiber, bore_mm=BORE_LENGTH_MM)
        assert route.converged
        bore = tun.bore(BORE_LENGTH_MM)
        # The fiber as routed (1 mm samples: chords within 5 um of the curve here).
        x = route.points_mm
        fine = np.vstack([np.linspace(a, b, 20) for a, b in zip(x[:-1], x[1:], strict=True)])
        off = np.linalg.norm(bore.centre[:, None] - fine[None], axis=2).min(axis=1)
        assert off.max() < BORE_PLAY_MM + 0.01, digit
        assert entrance_jump(route, tun.entrance) < 0.01, digit  # 10 1/m
        if digit == "middle" and flexion == 0.0:
            rigid = route_fiber_rod(pose, digit, tunnel, glove.fiber, bore_mm=0.0)
            assert entrance_jump(rigid, tun.entrance) > 0.03


def fist_theta(fraction: float) -> np.ndarray:
    """``fraction`` of the ROM protocol's full fist (`simulator.rom.FIST`: thumb CMC flexion,
    abduction, MCP, IP 35/25/40/35 deg; fingers MCP 85, PIP 100, DIP 60 deg)."""
    angles = {"thumb_cmc_flex": 35.0, "thumb_cmc_abd": 25.0, "thumb_mcp": 40.0, "thumb_ip": 35.0}
    for f in DIGITS[1:]:
        angles |= {f"{f}_mcp_flex": 85.0, f"{f}_pip": 100.0, f"{f}_dip": 60.0}
    theta = np.zeros(len(UPPER_LIMITS))
    for name, deg in angles.items():
        theta[PARAMETER_INDEX[name]] = fraction * np.radians(deg)
    return theta


def test_bore_solves_converge_warm_and_cold_in_the_rom_fist() -> None:
    """Closing into the ROM protocol's full fist, where the rod rides the curved bore's wall
    over several wall points: every digit's bore solve converges warm from the previous pose
    and cold, the two agree within 0.5 mm, and the rod keeps within the play. (With the wall
    holding the node polyline instead of the rod's smooth curve, the ring's cold solves here
    stalled at the 100-iteration bound: README.md, "The bore".)"""
    glove = load_glove()
    p = glove.hub.placement
    shape = scale_hand(p.reference_hand_length_mm, p.reference_hand_breadth_mm)
    prev: dict[str, FiberRoute | None] = {d: None for d in DIGITS}
    worst = 0.0
    for fraction in (0.85, 0.9, 0.95, 1.0):
        pose = forward(shape, root_for_placement(p, fist_theta(fraction)))
        for digit in DIGITS:
            tunnel = glove.tunnel(digit)
            warm = route_fiber_rod(pose, digit, tunnel, glove.fiber, prev[digit],
                                   bore_mm=BORE_LENGTH_MM)
            cold = route_fiber_rod(pose, digit, tunnel, glove.fiber, bore_mm=BORE_LENGTH_MM)
            assert warm.converged and cold.converged, (digit, fraction)
            worst = max(worst, float(np.linalg.norm(warm.points_mm - cold.points_mm, axis=1).max()))
            x = cold.points_mm
            fine = np.vstack([np.linspace(a, b, 20) for a, b in zip(x[:-1], x[1:], strict=True)])
            centre = _tunnel_path(tunnel).bore(BORE_LENGTH_MM).centre
            off = np.linalg.norm(centre[:, None] - fine[None], axis=2).min(axis=1)
            assert off.max() < BORE_PLAY_MM + 0.01, (digit, fraction)
            prev[digit] = warm
    assert worst < 0.5, worst
