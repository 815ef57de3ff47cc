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
from fiberhand.glove.description import DIGITS, canonical_checksum
from scipy.interpolate import CubicSpline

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
OUTLET_MM = np.array([-22.0, -43.0, -1.0])
OUTLET_DIRECTION = np.array([-1.0, -0.6, 0.0])  # leaving towards the ulnar wrist
OUTLET_PITCH_MM = 2.0

# Design points of each tunnel, hub frame, from the outlet to the entrance,
# with the entrance's direction (pointing out of the hub, towards the digit).
# Each tunnel arches over the dorsum and carries bends of its own so that its
# curvature profile is distinctive (a straight tunnel cannot be registered by
# curvature). The pinky's is the shortest, as in the paper. The via points
# were found by minimising the peak curvature (below MAX_TUNNEL_CURVATURE)
# with all tunnels short enough to stay inside the 250 mm sensed length at
# full flexion, then rounded to 0.5 mm.
TUNNEL_DESIGN: dict[str, dict[str, Any]] = {
    "thumb": {
        "via": [(-2.5, -16.0, -3.0), (-4.5, 19.5, 0.0)],
        "entrance": (-6.0, 46.0, -2.0),
        "entrance_direction": (0.4, 2.41, -0.21),
    },
    "index": {
        "via": [(-2.0, -22.5, -1.0), (8.5, 5.0, 1.0)],
        "entrance": (25.0, 27.0, -1.0),
        "entrance_direction": (1.0, 0.88, -0.14),
    },
    "middle": {
        "via": [(-4.0, -27.5, 0.0), (12.0, -11.0, 2.0)],
        "entrance": (27.0, 7.0, -1.0),
        "entrance_direction": (1.0, 1.38, -0.33),
    },
    "ring": {
        "via": [(-7.0, -34.0, 2.0), (6.5, -22.0, 1.5)],
        "entrance": (21.0, -12.5, -1.5),
        "entrance_direction": (1.0, 0.51, -0.24),
    },
    "pinky": {
        "via": [(-11.0, -37.5, 3.0), (0.5, -34.0, 1.5)],
        "entrance": (12.0, -30.0, -2.0),
        "entrance_direction": (1.0, 0.41, -0.37),
    },
}


# The tunnels must bend gently enough that no grating inside the hub leaves its
# interrogator window: a 1.4 nm window at 1.21 pm/ue allows about 1150 ue,
# i.e. a curvature of 1150e-6 / 0.035 mm = 0.033 /mm; keep a margin for
# temperature (about 10 pm/K) and fiber placement.
MAX_TUNNEL_CURVATURE_PER_MM = 1.0 / 35.0

# Fiber-path lengths from the distal grating (on the fingernail locator) to
# the tunnel entrance, as a fraction of hand length, for a straight digit:
# the Buchholz et al. (1992) phalanx ratios (P + M + 0.5 D; thumb P + 0.5 D)
# plus the run from the knuckle to the hub entrance (thumb: along the thumb
# metacarpal). These set the registration search ranges only.
PATH_TO_ENTRANCE_RATIO = {
    "thumb": 0.196 + 0.5 * 0.158 + 0.14,
    "index": 0.265 + 0.143 + 0.5 * 0.097 + 0.04,
    "middle": 0.277 + 0.170 + 0.5 * 0.108 + 0.04,
    "ring": 0.259 + 0.165 + 0.5 * 0.107 + 0.04,
    "pinky": 0.206 + 0.117 + 0.5 * 0.093 + 0.04,
}
GLOVE_HAND_LENGTHS_MM = (195.0, 220.0)  # large / XL
# Fiber drawn out of the hub at full flexion: the dorsal fiber rides about
# 9 mm above the joint axes, and MCP + PIP + DIP flex up to about 4.5 rad
# (thumb CMC + MCP + IP about 3 rad).
FLEXION_SLIDE_MM = {
    "thumb": 30.0,
    "index": 40.0,
    "middle": 40.0,
    "ring": 40.0,
    "pinky": 40.0,
}
SEARCH_MARGIN_MM = 5.0

N_FIBER_POINTS = 251
FIBER = {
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
    "hub": "fiberhand hub design v1 (this generator's design points); entrances near each "
    "digit's MCP, one shared ulnar outlet, as in the paper's glove.",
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


def search_range(digit: str, n_tunnel: int, n_fiber: int) -> list[int]:
    ratio = PATH_TO_ENTRANCE_RATIO[digit]
    last = n_fiber - 1
    # Entrance index on the fiber = last - path length; start j = entrance - (n_tunnel - 1).
    short_path = ratio * GLOVE_HAND_LENGTHS_MM[0] - SEARCH_MARGIN_MM
    long_path = (
        ratio * GLOVE_HAND_LENGTHS_MM[1] + FLEXION_SLIDE_MM[digit] + SEARCH_MARGIN_MM
    )
    hi = round(last - short_path - (n_tunnel - 1))
    lo = round(last - long_path - (n_tunnel - 1))
    lo = max(lo, 0)
    hi = min(hi, n_fiber - n_tunnel)
    if lo >= hi:
        raise SystemExit(f"{digit}: tunnel of {n_tunnel} points leaves no search range")
    return [lo, hi]


def build_document() -> dict:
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
            "search_range": search_range(digit, len(pts), N_FIBER_POINTS),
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
        "version": "1.0.0",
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
