#!/usr/bin/env python3
"""Generate host/fiberhand/glove/glove_v1.json, the glove description (right glove).

This script is the design record of the glove: the fiber's physical
constants with their sources, and the hub's tunnel centerlines laid out from
a few design points each. It writes the one data file everything else reads.
Run it with the project's venv; a test regenerates the file and fails if the
checked-in copy differs.

    build/venv/bin/python tools/glove_design/make_glove_v1.py [--out PATH]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from fiberhand.fiberpath import root_for_placement, route_fiber
from fiberhand.glove.description import (
    DIGITS,
    FiberSpec,
    HubPlacement,
    TunnelSpec,
    canonical_checksum,
)
from fiberhand.handmodel import LOWER_LIMITS, UPPER_LIMITS, forward, neutral_pose, scale_hand
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "host" / "fiberhand" / "glove" / "glove_v1.json"

# Reference hand the hub placement is designed for (large glove size;
# ANSUR II men's hand length 75th-90th percentile is about 200-210 mm).
REFERENCE_HAND_LENGTH_MM = 205.0
REFERENCE_HAND_BREADTH_MM = 92.0

# Hub frame origin on the palm (dorsum) frame: over the middle of the
# metacarpals, at the hub's base. The dorsum slopes down distally by a few
# degrees, so the hub is pitched about the palm's y axis.
HUB_ORIGIN_IN_PALM_MM = (55.0, 0.0, 16.0)
HUB_PITCH_DEG = 4.0

# Shared ulnar outlet (hub frame): the five tunnels leave side by side,
# stacked in z at a 2 mm pitch (1 mm bores for the 0.4 mm nitinol tube, 1 mm walls).
OUTLET_MM = np.array([-26.0, -50.0, -1.0])
OUTLET_DIRECTION = np.array([-1.0, -0.5, 0.0])  # leaving towards the ulnar wrist
OUTLET_PITCH_MM = 2.0

# Design points of each tunnel, hub frame, from the outlet to the entrance,
# with the entrance's direction (pointing out of the hub, towards the digit).
# Each finger's entrance sits on its own ray (the MCP's y), 8-18 mm proximal of
# the MCP knuckle at dorsal height, and points within 25 degrees of the finger
# so the free fiber reaches its first loop without a tight bend: bends the
# 10 mm gratings cannot resolve next to the tunnel would corrupt the very
# curvature registration matches. The thumb's leaves the radial edge of the
# hub heading down towards the thumb. Each tunnel's curvature profile must be
# distinctive (a straight tunnel cannot be registered by curvature); the
# pinky's is the shortest, as in the paper. The via points, entrance offsets
# and directions were found by minimising the curvature above 1/38 mm per
# tunnel (pinky first, each kept 1.8 mm from those before it) with a penalty
# on tunnels too long for the 250 mm sensed length at full flexion, then
# rounded (0.1 mm, 0.001).
TUNNEL_DESIGN: dict[str, dict[str, Any]] = {
    "thumb": {
        "via": [(-5.5, -23.3, -5.7), (-14.4, 33.6, -7.3)],
        "entrance": (-13.8, 46.3, -14.4),
        "entrance_direction": (0.186, 0.785, -0.591),
    },
    "index": {
        "via": [(-8.4, -32.8, -3.6), (3.2, 1.5, -4.9)],
        "entrance": (26.8, 21.5, -3.9),
        "entrance_direction": (0.948, 0.312, 0.061),
    },
    "middle": {
        "via": [(-1.1, -32.6, -2.2), (12.5, -12.2, -1.7)],
        "entrance": (29.0, 0.0, -3.7),
        "entrance_direction": (0.927, 0.368, -0.073),
    },
    "ring": {
        "via": [(-12.0, -39.9, -0.7), (-0.6, -29.2, -3.3)],
        "entrance": (17.3, -21.5, -4.6),
        "entrance_direction": (0.984, 0.175, 0.032),
    },
    "pinky": {
        "via": [(-13.1, -44.8, 0.7), (-4.9, -43.1, -2.5)],
        "entrance": (7.5, -42.9, -5.2),
        "entrance_direction": (0.998, -0.021, -0.064),
    },
}


# The tunnels must bend gently enough that no grating inside the hub leaves its
# interrogator window: a 1.4 nm window at 1.21 pm/ue allows about 1150 ue,
# i.e. a curvature of 1150e-6 / 0.035 mm = 0.033 /mm. 1/32 mm keeps a 6 %
# margin (about 80 pm, 8 K of common-mode drift); the thumb's dive to the
# radial edge is the one tunnel that needs it, the others stay below 1/37 mm.
MAX_TUNNEL_CURVATURE_PER_MM = 1.0 / 32.0

GLOVE_HAND_LENGTHS_MM = (195.0, 220.0)  # large / XL
# Registration search ranges come from routing the fiber (fiberhand.fiberpath's
# route_fiber: the elastic rod, solved cold for each pose) through each tunnel
# for hands at both ends of the size range and the reference, over the joint
# limits' corners and a seeded sample inside them: the fiber slides through
# the hub as the digit flexes. A margin covers between-person bone spread
# (about 7 % of each bone) and the tube off-centre in the fabric loops (the
# simulator's loop shift); the loops' play and give are in the rod's route.
SEARCH_POSES_SEED = 20261213
SEARCH_POSES_RANDOM = 40
SEARCH_MARGIN_MM = 8.0

N_FIBER_POINTS = 251
FIBER: dict[str, Any] = {
    "n_points": N_FIBER_POINTS,
    "spacing_mm": 1.0,
    "core_angles_deg": [0.0, 120.0, 240.0],
    "core_offset_um": 35.0,
    "n_gratings": 26,
    "grating_spacing_mm": 10.0,
    "first_grating_from_tip_mm": 10.0,
    "bragg_nominal_nm": [1511.0 + 3.0 * k for k in range(26)],
    "strain_gauge_factor": 0.78,
    "thermal_coeff_per_k": 6.7e-6,
    "channel_half_width_pm": 1400.0,
}

SOURCES = {
    "fiber.core_offset_um": "Typical outer-core pitch of 125 um multicore shape-sensing fibre "
    "(7-core fibres with outer cores 35 um from the axis, as offered by FBGS); "
    "confirm against the fibre's certificate, which the calibration record carries per glove.",
    "fiber.gratings": "Paper, Fiber Optic Sensors: 26 FBGs per core at 1 cm, from 1 cm off the "
    "distal tip, 3 nm apart over 1511-1587 nm.",
    "fiber.strain_gauge_factor": "1 - p_e with effective photo-elastic coefficient p_e = 0.22 "
    "for silica: 0.78 x 1550 nm = 1.21 pm per microstrain "
    "(Othonos & Kalli, Fiber Bragg Gratings, 1999).",
    "fiber.thermal_coeff_per_k": "alpha + xi = 0.55e-6 + 6.15e-6 per K for silica: about 10.4 pm/K "
    "at 1550 nm (Othonos & Kalli 1999); common mode across cores.",
    "fiber.channel_half_width_pm": "Interrogator window per grating: 3 nm spacing less a 0.2 nm "
    "guard band; a peak shifted beyond it is flagged as lost.",
    "hub": "fiberhand hub design v1.1 (this generator's design points); entrances near each "
    "digit's MCP on its ray, one shared ulnar outlet, as in the paper's glove.",
}


def tunnel_points(digit: str, stack_index: int) -> np.ndarray:
    """Design curve through the outlet, via points and entrance, resampled at 1 mm arc length."""
    d = TUNNEL_DESIGN[digit]
    outlet = OUTLET_MM + np.array([0.0, 0.0, OUTLET_PITCH_MM * (stack_index - 2)])
    knots = np.vstack([outlet, np.array(d["via"]), np.array(d["entrance"])])
    chord = np.concatenate(
        [[0.0], np.cumsum(np.linalg.norm(np.diff(knots, axis=0), axis=1))]
    )
    # Clamped ends: the tunnel leaves along the outlet direction and enters
    # along the digit's direction (outlet -> entrance order, so the outlet
    # tangent points into the hub).
    t_out = -OUTLET_DIRECTION / np.linalg.norm(OUTLET_DIRECTION)
    t_in = np.array(d["entrance_direction"], dtype=np.float64)
    t_in /= np.linalg.norm(t_in)
    spline = CubicSpline(chord, knots, bc_type=((1, t_out), (1, t_in)))
    u = np.linspace(0.0, chord[-1], 20001)
    dense = spline(u)
    arc = np.concatenate(
        [[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))]
    )
    n = int(np.floor(arc[-1]))
    s = np.arange(n + 1, dtype=np.float64)
    return np.column_stack([np.interp(s, arc, dense[:, k]) for k in range(3)])


def curvature(points: np.ndarray) -> np.ndarray:
    a, b, c = points[:-2], points[1:-1], points[2:]
    ab, bc, ca = (np.linalg.norm(v, axis=1) for v in (b - a, c - b, a - c))
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return 2.0 * area2 / (ab * bc * ca)


def fiber_spec() -> FiberSpec:
    f = FIBER
    return FiberSpec(
        n_points=f["n_points"], spacing_mm=f["spacing_mm"],
        core_angles_rad=np.radians(f["core_angles_deg"]), core_offset_mm=f["core_offset_um"] * 1e-3,
        n_gratings=f["n_gratings"], grating_spacing_mm=f["grating_spacing_mm"],
        first_grating_from_tip_mm=f["first_grating_from_tip_mm"],
        bragg_nominal_pm=np.array(f["bragg_nominal_nm"]) * 1e3,
        strain_gauge_factor=f["strain_gauge_factor"], thermal_coeff_per_k=f["thermal_coeff_per_k"],
        channel_half_width_pm=f["channel_half_width_pm"],
    )


def search_poses() -> list[np.ndarray]:
    """Joint-limit corners (flat, neutral, full flexion, full extension) and a seeded sample."""
    rng = np.random.default_rng(SEARCH_POSES_SEED)
    lo, hi = LOWER_LIMITS.copy(), UPPER_LIMITS.copy()
    lo[:6] = hi[:6] = lo[26:] = hi[26:] = 0.0
    poses = [np.zeros(len(lo)), neutral_pose(), hi, lo]
    poses += [lo + (hi - lo) * rng.uniform(0.0, 1.0, len(lo)) for _ in range(SEARCH_POSES_RANDOM)]
    return poses


def search_range(digit: str, points: np.ndarray, placement: HubPlacement) -> list[int]:
    """Range of the tunnel's start index j on the fiber over sizes and poses, plus the margin."""
    fiber = fiber_spec()
    tunnel = TunnelSpec(digit, points, (0, fiber.n_points - len(points)))
    starts = []
    for length in (GLOVE_HAND_LENGTHS_MM[0], REFERENCE_HAND_LENGTH_MM, GLOVE_HAND_LENGTHS_MM[1]):
        shape = scale_hand(length)
        for theta in search_poses():
            pose = forward(shape, root_for_placement(placement, theta))
            starts.append(route_fiber(pose, digit, tunnel, fiber).tunnel_start_mm)
    lo = max(int(np.floor(min(starts) - SEARCH_MARGIN_MM)), 0)
    hi = min(int(np.ceil(max(starts) + SEARCH_MARGIN_MM)), fiber.n_points - len(points))
    if lo >= hi:
        raise SystemExit(f"{digit}: tunnel of {len(points)} points leaves no search range")
    return [lo, hi]


def placement() -> HubPlacement:
    return HubPlacement(
        rotation=Rotation.from_rotvec([0.0, np.radians(HUB_PITCH_DEG), 0.0]).as_matrix(),
        translation_mm=np.array(HUB_ORIGIN_IN_PALM_MM),
        reference_hand_length_mm=REFERENCE_HAND_LENGTH_MM,
        reference_hand_breadth_mm=REFERENCE_HAND_BREADTH_MM,
    )


def build_document() -> dict:
    hub_placement = placement()
    tunnels = {}
    all_points = {}
    for i, digit in enumerate(DIGITS):
        pts = tunnel_points(digit, i)
        k = curvature(pts)
        if k.max() > MAX_TUNNEL_CURVATURE_PER_MM:
            raise SystemExit(
                f"{digit}: bend radius {1 / k.max():.1f} mm is below the "
                f"{1 / MAX_TUNNEL_CURVATURE_PER_MM:.0f} mm limit"
            )
        all_points[digit] = pts
        tunnels[digit] = {
            "points_mm": [[round(float(v), 6) for v in p] for p in pts],
            "search_range": search_range(digit, pts, hub_placement),
        }
    lengths = {d: len(p) for d, p in all_points.items()}
    if min(lengths, key=lengths.__getitem__) != "pinky":
        raise SystemExit(f"the pinky tunnel must be the shortest: {lengths}")
    # Tunnels must not touch: centre lines at least 1.2 mm apart (1 mm bores).
    for a in DIGITS:
        for b in DIGITS:
            if a < b:
                gap = np.min(
                    np.linalg.norm(all_points[a][:, None] - all_points[b][None], axis=2)
                )
                if gap < 1.2:
                    raise SystemExit(f"tunnels {a} and {b} come within {gap:.2f} mm")

    markers = [
        {
            "name": f"hub_{d}_entrance",
            "position_mm": [
                round(float(v), 6) for v in all_points[d][-1] + [0, 0, 6.0]
            ],
        }
        for d in DIGITS
    ]
    for name, dx in (("hub_outlet_proximal", -4.0), ("hub_outlet_distal", 10.0)):
        markers.append(
            {
                "name": name,
                "position_mm": [
                    OUTLET_MM[0] + dx,
                    OUTLET_MM[1] + 2.0,
                    OUTLET_MM[2] + 12.0,
                ],
            }
        )

    half = np.radians(HUB_PITCH_DEG) / 2.0
    document = {
        "schema": "fiberhand.glove",
        "version": "1.1.3",  # 1.1.1: search ranges from the knuckle-lifting fiber route;
        # 1.1.2: from the elastic-rod fiber route; 1.1.3: the rod tilting in the hub's bore
        "glove_model": "FH-L1",
        "handedness": "right",
        "generated_by": "tools/glove_design/make_glove_v1.py -- do not edit; regenerate",
        "fiber": FIBER,
        "hub": {
            "tunnels": tunnels,
            "markers": markers,
            "placement": {
                "rotation_wxyz": [float(np.cos(half)), 0.0, float(np.sin(half)), 0.0],
                "translation_mm": list(HUB_ORIGIN_IN_PALM_MM),
                "reference_hand_length_mm": REFERENCE_HAND_LENGTH_MM,
                "reference_hand_breadth_mm": REFERENCE_HAND_BREADTH_MM,
            },
        },
        "sources": SOURCES,
    }
    document["checksum"] = canonical_checksum(document)
    return document


def render(document: dict) -> str:
    return json.dumps(document, indent=1) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    document = build_document()
    args.out.write_text(render(document), encoding="utf-8")
    summary = ", ".join(
        f"{d} {len(t['points_mm'])} mm {t['search_range']}"
        for d, t in document["hub"]["tunnels"].items()
    )
    print(f"wrote {args.out} ({summary})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
