"""The part-1 demo: routed fibers -> wavelengths -> shape -> registration, against the truth.

For the glove's reference hand (``scale_hand`` at the hub placement's
reference length and breadth) a short synthetic motion is generated: every
digit flexes smoothly between :func:`neutral_pose` and :data:`FLEXED_DEG`
(MCP/PIP/DIP 45-60 deg) with a raised-cosine weight
``w = (1 - cos(2 pi t / period + phase_d)) / 2``, ``phase_d = 2 pi d / 5``
(d = digit index, thumb 0). The palm is put in the hub frame with
:func:`root_for_placement`, so the hand's pose *is* in hub coordinates.

Per frame and digit:

1. ``route_fiber`` gives the true fiber (251 points, index 0 proximal);
2. ``wavelengths_from_curve`` with ``initial_n1`` = the hub z axis made
   perpendicular to the first tangent (Gram-Schmidt; the hub x axis if z is
   within 1e-6 of the tangent). The roll is a fixed, arbitrary choice: the
   reconstructed shape is in the fiber's own frame and registration finds
   the rigid transform, so the result does not depend on it;
3. Gaussian interrogator noise, ``noise_pm`` RMS (default 2 pm) per core and
   grating, from ``numpy.random.default_rng(seed)``. Peaks beyond the
   interrogator window are counted (``peaks_outside_window``) but kept: the
   demo measures the algorithms, not the interrogator's range;
4. ``reconstruct_shape``, then one :class:`FiberRegistrar` per digit on the
   ``build_tunnel_tables(glove, multiplier)`` tables, timestamps k / rate.

Figures per digit: registered start index vs ``multiplier *
route.tunnel_start_mm`` (exact rate = within 1 upsampled sample), the
point-wise distance of the registered fiber to the true fiber in the hub
frame (mean / max over points and frames), the same for the last (distal)
point, and the wall time of reconstruction and registration. Two
diagnostics separate the stages: ``oracle_registration`` registers the
*true* route (no shape error: registration alone), ``shape_only`` aligns
the reconstruction to the whole true fiber by one Kabsch fit (the best any
rigid registration could do: shape error alone).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fiberhand.fiberpath import root_for_placement, route_fiber
from fiberhand.glove import DIGITS, Glove, load_glove
from fiberhand.handmodel import PARAMETER_INDEX, forward, neutral_pose, scale_hand
from fiberhand.registration import FiberRegistrar, build_tunnel_tables, kabsch, register_fiber
from fiberhand.shape import reconstruct_shape, wavelengths_from_curve

FloatArray = NDArray[np.float64]

RATE_HZ = 60.0
DEFAULT_FRAMES = 120
DEFAULT_SEED = 0
DEFAULT_NOISE_PM = 2.0
DEFAULT_PERIOD_S = 2.0
DEFAULT_MULTIPLIER = 3

#: Flexed end of each digit's motion, degrees, in the digit's parameter order
#: (thumb: CMC flex, CMC abd, MCP, IP; fingers: MCP flex, MCP abd, PIP, DIP).
#: ``None`` keeps the neutral value (thumb CMC and finger abduction).
FLEXED_DEG: Mapping[str, tuple[float | None, float | None, float, float]] = {
    "thumb": (None, None, 45.0, 55.0),
    "index": (55.0, None, 60.0, 45.0),
    "middle": (55.0, None, 60.0, 45.0),
    "ring": (55.0, None, 60.0, 45.0),
    "pinky": (55.0, None, 60.0, 45.0),
}

ProgressFn = Callable[[int, int], None]


def _digit_slice(digit: str) -> slice:
    name = "thumb_cmc_flex" if digit == "thumb" else f"{digit}_mcp_flex"
    start = PARAMETER_INDEX[name]
    return slice(start, start + 4)


def flexed_pose() -> FloatArray:
    """neutral_pose() with every digit at :data:`FLEXED_DEG` (28,)."""
    theta = neutral_pose()
    for digit, values in FLEXED_DEG.items():
        sl = _digit_slice(digit)
        for k, v in enumerate(values):
            if v is not None:
                theta[sl.start + k] = math.radians(v)
    return theta


def motion(
    n_frames: int, rate_hz: float = RATE_HZ, period_s: float = DEFAULT_PERIOD_S
) -> FloatArray:
    """Joint angles (n_frames, 28) of the demo motion (root and wrist at zero)."""
    rest, flexed = neutral_pose(), flexed_pose()
    t = np.arange(n_frames) / rate_hz
    thetas = np.repeat(rest[None, :], n_frames, axis=0)
    for d, digit in enumerate(DIGITS):
        w = 0.5 - 0.5 * np.cos(2.0 * np.pi * t / period_s + 2.0 * np.pi * d / len(DIGITS))
        sl = _digit_slice(digit)
        thetas[:, sl] = (1.0 - w)[:, None] * rest[sl] + w[:, None] * flexed[sl]
    return thetas


def initial_n1(points: FloatArray) -> FloatArray:
    """The demo's fixed roll: hub z made perpendicular to the first tangent (unit)."""
    tangent = points[1] - points[0]
    tangent = tangent / np.linalg.norm(tangent)
    for axis in (np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])):
        n1 = axis - (axis @ tangent) * tangent
        norm = float(np.linalg.norm(n1))
        if norm > 1e-6:
            return np.asarray(n1 / norm)
    raise ValueError("first tangent is degenerate")  # pragma: no cover - unreachable


@dataclass
class _DigitAccumulator:
    index_error: list[float] = field(default_factory=list)  # upsampled samples, signed
    fiber_error: list[FloatArray] = field(default_factory=list)  # (n_points,) per frame
    oracle_index_error: list[float] = field(default_factory=list)
    oracle_fiber_error: list[float] = field(default_factory=list)  # max per frame
    shape_only_error: list[FloatArray] = field(default_factory=list)
    tunnel_start_mm: list[float] = field(default_factory=list)
    failures: int = 0
    peaks_outside_window: int = 0
    reconstruct_s: float = 0.0
    register_s: float = 0.0


@dataclass(frozen=True)
class DemoResult:
    """What :func:`run_demo` measured: ``summary`` is the JSON document it writes."""

    summary: dict[str, Any]
    summary_path: Path | None

    @property
    def digits(self) -> dict[str, dict[str, Any]]:
        result: dict[str, dict[str, Any]] = self.summary["digits"]
        return result


def _stats(values: FloatArray) -> dict[str, float]:
    if values.size == 0:
        return {"mean": math.nan, "max": math.nan}
    return {"mean": float(np.mean(values)), "max": float(np.max(values))}


def run_demo(
    out_dir: str | Path | None = None,
    n_frames: int = DEFAULT_FRAMES,
    seed: int = DEFAULT_SEED,
    noise_pm: float = DEFAULT_NOISE_PM,
    glove: Glove | None = None,
    multiplier: int = DEFAULT_MULTIPLIER,
    progress: ProgressFn | None = None,
) -> DemoResult:
    """Run the demo (module docstring); write ``out_dir/summary.json`` unless out_dir is None.

    Raises ValueError for n_frames < 1 or a negative noise. Cost per frame:
    five forward models (~4 ms each, the dominant term), five
    reconstructions (~0.3 ms) and ten registrations (~0.6 ms; half are the
    oracle diagnostic).
    """
    if n_frames < 1:
        raise ValueError(f"--frames must be at least 1, got {n_frames}")
    if not noise_pm >= 0.0:
        raise ValueError(f"noise must be >= 0 pm, got {noise_pm}")
    glove = glove if glove is not None else load_glove()
    placement = glove.hub.placement
    hand = scale_hand(placement.reference_hand_length_mm, placement.reference_hand_breadth_mm)
    tables = build_tunnel_tables(glove, multiplier)
    registrars = {d: FiberRegistrar(tables[d]) for d in DIGITS}
    rng = np.random.default_rng(seed)
    fiber = glove.fiber
    thetas = motion(n_frames)
    acc = {d: _DigitAccumulator() for d in DIGITS}
    started = time.perf_counter()

    for k in range(n_frames):
        timestamp = k / RATE_HZ
        pose = forward(hand, root_for_placement(placement, thetas[k]))
        for digit in DIGITS:
            a = acc[digit]
            route = route_fiber(pose, digit, glove.tunnel(digit), fiber)
            truth = route.points_mm
            clean = wavelengths_from_curve(truth, initial_n1(truth), fiber)
            shift = np.abs(clean - fiber.bragg_nominal_pm)
            a.peaks_outside_window += int(np.count_nonzero(shift > fiber.channel_half_width_pm))
            measured = clean + rng.normal(0.0, noise_pm, clean.shape)
            a.tunnel_start_mm.append(route.tunnel_start_mm)
            true_index = multiplier * route.tunnel_start_mm

            t0 = time.perf_counter()
            shape = reconstruct_shape(measured, fiber)
            t1 = time.perf_counter()
            if not shape.ok or shape.points is None:
                a.reconstruct_s += t1 - t0
                a.failures += 1
                registrars[digit].reset()
                continue
            result = registrars[digit].register(shape.points, timestamp)
            t2 = time.perf_counter()
            a.reconstruct_s += t1 - t0
            a.register_s += t2 - t1

            oracle = register_fiber(truth, tables[digit])
            if oracle.ok:
                a.oracle_index_error.append(oracle.start_index - true_index)
                a.oracle_fiber_error.append(
                    float(np.max(np.linalg.norm(oracle.fiber_hub_mm - truth, axis=1))))
            r, t, _ = kabsch(shape.points, truth)
            a.shape_only_error.append(np.linalg.norm(shape.points @ r.T + t - truth, axis=1))
            if not result.ok:
                a.failures += 1
                continue
            a.index_error.append(result.start_index - true_index)
            a.fiber_error.append(np.linalg.norm(result.fiber_hub_mm - truth, axis=1))
        if progress is not None:
            progress(k + 1, n_frames)

    elapsed = time.perf_counter() - started
    digits: dict[str, dict[str, Any]] = {}
    for digit in DIGITS:
        a = acc[digit]
        idx = np.abs(np.array(a.index_error))
        errors = np.array(a.fiber_error).reshape(-1, fiber.n_points)
        oracle_idx = np.abs(np.array(a.oracle_index_error))
        shape_only = np.array(a.shape_only_error).reshape(-1, fiber.n_points)
        starts = np.array(a.tunnel_start_mm)
        registered = len(a.index_error)
        digits[digit] = {
            "frames_registered": registered,
            "failures": a.failures,
            "true_tunnel_start_mm": {"min": float(starts.min()), "max": float(starts.max())},
            "index_exact_rate": float(np.mean(idx <= 1.0)) if registered else math.nan,
            "index_error_mm": {k: v / multiplier for k, v in _stats(idx).items()},
            "fiber_error_mm": _stats(errors),
            "tip_error_mm": _stats(errors[:, -1]),
            "oracle_registration": {
                "index_exact_rate": float(np.mean(oracle_idx <= 1.0)) if oracle_idx.size
                else math.nan,
                "index_error_max_mm": float(np.max(oracle_idx)) / multiplier if oracle_idx.size
                else math.nan,
                "fiber_error_max_mm": float(np.max(a.oracle_fiber_error)) if a.oracle_fiber_error
                else math.nan,
            },
            "shape_only_error_mm": _stats(shape_only),
            "shape_only_tip_error_mm": _stats(shape_only[:, -1]),
            "peaks_outside_window": a.peaks_outside_window,
            "reconstruct_ms_per_frame": 1e3 * a.reconstruct_s / n_frames,
            "register_ms_per_frame": 1e3 * a.register_s / n_frames,
        }
    per = list(digits.values())
    summary: dict[str, Any] = {
        "dataset": {
            "description": "synthetic: reference hand, every digit flexing neutral <-> flexed "
                           "(raised cosine, phase 2 pi d / 5), fibers routed through the hub "
                           "(fiberhand.fiberpath), forward model + Gaussian noise",
            "glove_version": glove.version,
            "glove_model": glove.glove_model,
            "glove_checksum": glove.checksum,
            "handedness": glove.handedness,
            "hand_length_mm": placement.reference_hand_length_mm,
            "hand_breadth_mm": placement.reference_hand_breadth_mm,
            "frames": n_frames,
            "rate_hz": RATE_HZ,
            "period_s": DEFAULT_PERIOD_S,
            "flexed_deg": {d: list(v) for d, v in FLEXED_DEG.items()},
            "noise_pm_rms": noise_pm,
            "seed": seed,
            "multiplier": multiplier,
            "initial_n1": "hub z made perpendicular to the first tangent (fixed roll)",
        },
        "digits": digits,
        "all_digits": {
            "index_exact_rate": float(np.mean([v["index_exact_rate"] for v in per])),
            "fiber_error_mean_mm": float(np.mean([v["fiber_error_mm"]["mean"] for v in per])),
            "fiber_error_max_mm": float(np.max([v["fiber_error_mm"]["max"] for v in per])),
            "reconstruct_ms_per_frame": float(sum(v["reconstruct_ms_per_frame"] for v in per)),
            "register_ms_per_frame": float(sum(v["register_ms_per_frame"] for v in per)),
        },
        "wall_time_s": elapsed,
    }
    path: Path | None = None
    if out_dir is not None:
        import json

        directory = Path(out_dir)
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / "summary.json"
        path.write_text(json.dumps(summary, indent=1, allow_nan=True) + "\n", encoding="utf-8")
    return DemoResult(summary, path)


def format_table(result: DemoResult) -> str:
    """A readable table of the per-digit figures."""
    s = result.summary
    ds = s["dataset"]
    lines = [
        f"fiberhand demo: glove {ds['glove_model']} v{ds['glove_version']}, hand "
        f"{ds['hand_length_mm']:.0f} x {ds['hand_breadth_mm']:.0f} mm, {ds['frames']} frames at "
        f"{ds['rate_hz']:.0f} Hz, noise {ds['noise_pm_rms']:g} pm RMS, seed {ds['seed']}",
        "",
        f"{'digit':<7} {'idx ok':>6} {'idx err mm':>10} {'fiber err mm':>14} {'tip err mm':>13} "
        f"{'shape-only':>11} {'oracle':>6} {'recon':>6} {'reg':>6}",
        f"{'':<7} {'(±1)':>6} {'mean/max':>10} {'mean/max':>14} {'mean/max':>13} "
        f"{'mean mm':>11} {'idx ok':>6} {'ms':>6} {'ms':>6}",
    ]
    for digit, v in s["digits"].items():
        lines.append(
            f"{digit:<7} {100 * v['index_exact_rate']:5.0f}% "
            f"{v['index_error_mm']['mean']:4.1f}/{v['index_error_mm']['max']:<5.1f} "
            f"{v['fiber_error_mm']['mean']:6.2f}/{v['fiber_error_mm']['max']:<7.2f} "
            f"{v['tip_error_mm']['mean']:6.2f}/{v['tip_error_mm']['max']:<6.2f} "
            f"{v['shape_only_error_mm']['mean']:11.2f} "
            f"{100 * v['oracle_registration']['index_exact_rate']:5.0f}% "
            f"{v['reconstruct_ms_per_frame']:6.2f} {v['register_ms_per_frame']:6.2f}"
        )
    a = s["all_digits"]
    lines += [
        "",
        f"all digits: index within 1 sample {100 * a['index_exact_rate']:.0f}%, fiber error "
        f"mean {a['fiber_error_mean_mm']:.2f} mm, max {a['fiber_error_max_mm']:.2f} mm; per frame "
        f"(5 fibers) reconstruction {a['reconstruct_ms_per_frame']:.2f} ms, registration "
        f"{a['register_ms_per_frame']:.2f} ms; wall {s['wall_time_s']:.1f} s",
        "shape-only: reconstruction rigidly fitted to the whole true fiber; oracle: registration "
        "of the true fiber",
    ]
    if result.summary_path is not None:
        lines.append(f"wrote {result.summary_path}")
    return "\n".join(lines)
