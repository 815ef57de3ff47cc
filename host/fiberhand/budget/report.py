"""The error budget's outputs: statistics, ``budget.json``, ``budget.txt`` and the plot.

Every figure is summarised as mean, median and p95 over the frames where it
is defined (``n``); fingertip figures also carry ``over_20mm``, the fraction
of frames beyond 20 mm, so the tail (wrong-minimum registrations, lost
tracking) is seen apart from the body. Per-digit figures pool every subject's
frames per digit, and ``all`` pools the five digits.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fiberhand.budget.run import WRONG_MINIMUM_MM, BudgetRun, PhaseErrors
from fiberhand.glove import DIGITS
from fiberhand.simulator.motion import PHASES

FloatArray = NDArray[np.float64]
TAIL_MM = 20.0

#: (section, key in budget.json, per-glove-frame-and-digit array, fingertip figure?)
DIGIT_FIGURES: tuple[tuple[str, str, str, bool], ...] = (
    ("shape", "rms_mm", "shape_rms_mm", False),
    ("shape", "tip_mm", "shape_tip_mm", True),
    ("registration", "slide_mm", "slide_mm", False),
    ("registration", "hub_rotation_deg", "hub_rotation_deg", False),
    ("registration", "tip_mm", "registered_tip_mm", True),
    ("ik", "tip_mm", "ik_tip_mm", True),
    ("ik", "true_fiber_tip_mm", "ik_true_fiber_tip_mm", True),
)
#: (truth or mocap, key, per-glove-frame array)
FRAME_FIGURES: tuple[tuple[str, str, str], ...] = (
    ("truth", "mkpe_mm", "mkpe_truth_mm"), ("truth", "fmkpe_mm", "fmkpe_truth_mm"),
    ("mocap", "mkpe_mm", "mkpe_mocap_mm"), ("mocap", "fmkpe_mm", "fmkpe_mocap_mm"),
)


def stat(values: FloatArray, tail: bool = False) -> dict[str, Any]:
    """Mean, median, p95 and n of the finite values (None when there are none)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    out: dict[str, Any] = {"mean": None, "median": None, "p95": None, "n": int(v.size)}
    if v.size:
        out.update(mean=float(v.mean()), median=float(np.median(v)),
                   p95=float(np.percentile(v, 95)))
    if tail:
        out["over_20mm"] = float(np.mean(v > TAIL_MM)) if v.size else None
    return out


def _pooled(phases: Sequence[PhaseErrors], group: str, key: str) -> FloatArray | None:
    arrays = [getattr(p, group)[key] for p in phases if key in getattr(p, group)]
    return np.concatenate(arrays, axis=0) if arrays else None


def per_digit(values: FloatArray, tail: bool) -> dict[str, Any]:
    """``values`` (frames, 5) -> {digit: stat, "all": stat over every digit}."""
    out = {d: stat(values[:, i], tail) for i, d in enumerate(DIGITS)}
    out["all"] = stat(values, tail)
    return out


def phase_figures(phases: Sequence[PhaseErrors]) -> dict[str, Any]:
    """One world's figures for one phase, pooled over subjects."""
    out: dict[str, Any] = {"shape": {}, "registration": {}, "ik": {}, "end_to_end": {}}
    for section, key, name, tail in DIGIT_FIGURES:
        values = _pooled(phases, "digit", name)
        if values is not None:
            out[section][key] = per_digit(values, tail)
    registered = _pooled(phases, "digit", "registered")
    if registered is not None:
        failed = _pooled(phases, "digit", "shape_failed")
        assert failed is not None
        out["shape"]["failed_fraction"] = {d: float(failed[:, i].mean())
                                           for i, d in enumerate(DIGITS)}
        out["registration"]["registered_fraction"] = {d: float(registered[:, i].mean())
                                                      for i, d in enumerate(DIGITS)}
        out["registration"]["registration_relocks"] = sum(p.counts.get("relocks", 0)
                                                          for p in phases)
        out["registration"]["registration_relock_checks"] = sum(
            p.counts.get("relock_checks", 0) for p in phases)
    for against, key, name in FRAME_FIGURES:
        values = _pooled(phases, "frame", name)
        if values is not None:
            out["end_to_end"].setdefault(against, {})[key] = stat(values, key == "fmkpe_mm")
    return {k: v for k, v in out.items() if v}


def mocap_reference_figures(phases: Sequence[PhaseErrors]) -> dict[str, Any] | None:
    """The mocap reference against the truth, on each finger's frames with all its markers."""
    mkpe = _pooled(phases, "mocap", "mkpe_mm")
    if mkpe is None:
        return None
    fmkpe, tips = _pooled(phases, "mocap", "fmkpe_mm"), _pooled(phases, "mocap", "tip_mm")
    assert fmkpe is not None and tips is not None
    return {"mkpe_mm": stat(mkpe), "fmkpe_mm": stat(fmkpe, True),
            "tip_mm": per_digit(tips, True)}


def _runs_s(wrong: NDArray[np.bool_], dt_s: float) -> float:
    """The longest run of True (s)."""
    longest = run = 0
    for flag in wrong:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    return longest * dt_s


def tracker_figures(phases: Sequence[PhaseErrors]) -> dict[str, Any] | None:
    """Per relock setting and digit: frames on a wrong minimum, the longest such run (s)
    and the relocks, over every phase of the clean world's true fibers."""
    if not any(p.tracker for p in phases):
        return None
    out: dict[str, Any] = {"wrong_minimum_mm": WRONG_MINIMUM_MM}
    for setting in ("no_relock", "relock"):
        digits = {}
        for i, d in enumerate(DIGITS):
            slides = [p.tracker[setting]["slide_mm"][:, i] for p in phases if p.tracker]
            wrong = [np.abs(s) > WRONG_MINIMUM_MM for s in slides]
            longest = max(_runs_s(w, 1.0 / p.rate_hz) for w, p in
                          zip(wrong, [p for p in phases if p.tracker], strict=True))
            digits[d] = {
                "wrong_minimum_fraction": float(np.mean(np.concatenate(wrong))),
                "longest_wrong_run_s": longest,
                "max_slide_mm": float(np.nanmax(np.abs(np.concatenate(slides)))),
                "relocks": int(sum(p.tracker[setting]["relocks"][i] for p in phases
                                   if p.tracker)),
            }
        out[setting] = digits
    return out


def budget_dict(run: BudgetRun, route: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``budget.json``: keys ``clean``, ``default``, ``sources``, ``sensing_floor`` (each
    phase -> stage -> figure -> digit -> stat), ``mocap_reference``, ``tracker``,
    ``route``, ``config`` and ``timing_s``."""
    cfg = run.config
    out: dict[str, Any] = {
        "config": {"subjects": cfg.n_subjects, "seed": cfg.seed,
                   "motion_files": [p.name for p in cfg.motion_files],
                   "max_seconds": cfg.max_seconds, "multiplier": cfg.multiplier,
                   "relock": cfg.relock, "method": cfg.method,
                   "worlds": [w.name for w in run.worlds]},
        "sources": {}, "mocap_reference": {},
    }
    for w in run.worlds:
        subjects = run.errors[w.name]
        figures = {p: phase_figures([s[p] for s in subjects]) for p in PHASES}
        if w.glove:
            if w.name.startswith("sources."):
                out["sources"][w.name.removeprefix("sources.")] = figures
            else:
                out[w.name] = figures
        elif w.name.startswith("sources."):
            out["sources"][w.name.removeprefix("sources.")] = {
                "mocap_only": True, "glove": "as clean: the source touches only the mocap lab"}
        ref = {p: mocap_reference_figures([s[p] for s in subjects]) for p in PHASES}
        if all(v is not None for v in ref.values()):
            out["mocap_reference"][w.name] = ref
        tracker = tracker_figures([s[p] for s in subjects for p in PHASES])
        if tracker is not None:
            out["tracker"] = {"true_fibers": tracker}
    if route is not None:
        out["route"] = dict(route)
    out["timing_s"] = dict(run.seconds)
    return out


# ------------------------------------------------------------------ text


def _mean(d: Mapping[str, Any] | None, *path: str) -> float | None:
    for key in path:
        if not isinstance(d, Mapping) or key not in d:
            return None
        d = d[key]
    return d.get("mean") if isinstance(d, Mapping) else None


def _cell(a: float | None, b: float | None, width: int = 13) -> str:
    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}" if abs(v) >= 0.1 or v == 0 else f"{v:.2f}"
    return f"{f(a) + ' / ' + f(b):>{width}}"


STAGE_ROWS: tuple[tuple[str, str, str], ...] = (
    ("shape RMS after best rigid fit (mm)", "shape", "rms_mm"),
    ("shape tip error, tunnel segment aligned (mm)", "shape", "tip_mm"),
    ("registration slide |error| (mm)", "registration", "slide_mm"),
    ("hub rotation error (deg)", "registration", "hub_rotation_deg"),
    ("registered fiber tip error (mm)", "registration", "tip_mm"),
    ("IK fingertip error, pipeline fibers (mm)", "ik", "tip_mm"),
    ("IK fingertip error, true fibers (mm)", "ik", "true_fiber_tip_mm"),
)


def _stage_table(name: str, world: Mapping[str, Any]) -> list[str]:
    lines = [f"{name}: mean per stage and digit, range of motion / manipulation",
             f"{'stage':<46}" + "".join(f"{d:>13}" for d in (*DIGITS, "all"))]
    for label, section, key in STAGE_ROWS:
        rom, man = world["range_of_motion"], world["manipulation"]
        if _mean(rom, section, key, "all") is None:
            continue
        lines.append(f"{label:<46}" + "".join(
            _cell(_mean(rom, section, key, d), _mean(man, section, key, d))
            for d in (*DIGITS, "all")))
    return lines


def _end_to_end_row(label: str, world: Mapping[str, Any], against: str = "truth") -> str:
    cells = []
    for p in PHASES:
        s = world.get(p, {}).get("end_to_end", {}).get(against, {}).get("fmkpe_mm")
        if s is None or s["mean"] is None:
            cells.append(f"{'-':>30}")
        else:
            cells.append(f"{s['mean']:>7.2f}{s['median']:>7.2f}{s['p95']:>7.1f}"
                         f"{100 * s['over_20mm']:>8.1f}%")
    mk = [_mean(world.get(p), "end_to_end", against, "mkpe_mm") for p in PHASES]
    return f"{label:<30}" + "".join(cells) + _cell(mk[0], mk[1])


def budget_text(b: Mapping[str, Any]) -> str:
    """``budget.txt``: the stage tables of the clean and default worlds, F.MKPE per world,
    what each source adds, the mocap reference, the tracker and the route."""
    cfg = b["config"]
    lines = [f"fiberhand error budget: {cfg['subjects']} subject(s), seed {cfg['seed']}, "
             f"tables x{cfg['multiplier']}, relock {'on' if cfg['relock'] else 'off'}, "
             f"method {cfg['method']}"
             + (f", recordings cut to {cfg['max_seconds']:g} s" if cfg["max_seconds"] else ""),
             ""]
    for name in ("clean", "default", "sensing_floor"):
        if name in b:
            lines += _stage_table(name, b[name]) + [""]
    head = "".join(f"{p.replace('_', ' '):>30}" for p in PHASES)
    lines += ["End to end against the truth: F.MKPE mean, median, p95 (mm), frames over 20 mm; "
              "MKPE mean RoM / Manip.",
              f"{'world':<30}{head}{'MKPE':>13}"]
    for name in ("sensing_floor", "clean", "default"):
        if name in b:
            lines.append(_end_to_end_row(name, b[name]))
    for name, world in b["sources"].items():
        if world.get("mocap_only"):
            lines.append(f"{'+ ' + name:<30}  (touches only the mocap lab: glove as clean)")
        else:
            lines.append(_end_to_end_row("+ " + name, world))
    if "default" in b and "mocap" in b["default"]["range_of_motion"].get("end_to_end", {}):
        lines.append(_end_to_end_row("default, against the mocap", b["default"], "mocap"))
    lines.append("")
    if "clean" in b:
        lines += _source_table(b)
    if b.get("mocap_reference"):
        lines += ["The mocap reference against the truth (frames with all of a finger's markers): "
                  "MKPE / F.MKPE mean, RoM and Manip.",
                  f"{'world':<30}{'MKPE':>13}{'F.MKPE':>13}"]
        for name, ref in b["mocap_reference"].items():
            mk = [ref[p]["mkpe_mm"]["mean"] for p in PHASES]
            fm = [ref[p]["fmkpe_mm"]["mean"] for p in PHASES]
            lines.append(f"{name:<30}{_cell(*mk)}{_cell(*fm)}")
        lines.append("")
    if "tracker" in b:
        t = b["tracker"]["true_fibers"]
        lines += [f"Tracker on true fibers (clean world): frames more than "
                  f"{t['wrong_minimum_mm']:g} mm off the true start, longest such run (s), "
                  "relocks",
                  f"{'':<12}" + "".join(f"{d:>16}" for d in DIGITS)]
        for setting in ("no_relock", "relock"):
            lines.append(f"{setting:<12}" + "".join(
                f"{100 * v['wrong_minimum_fraction']:>6.2f}% {v['longest_wrong_run_s']:>4.2f}"
                f" {v['relocks']:>3}" for v in t[setting].values()))
        lines.append("")
    if "route" in b:
        lines += route_lines(b["route"]) + [""]
    lines.append(f"time: simulate {b['timing_s']['simulate']:.0f} s, analyse "
                 f"{b['timing_s']['analyse']:.0f} s, total {b['timing_s']['total']:.0f} s")
    return "\n".join(lines) + "\n"


def _source_table(b: Mapping[str, Any]) -> list[str]:
    keys = (("shape tip", "shape", "tip_mm"), ("registered tip", "registration", "tip_mm"),
            ("IK tip", "ik", "tip_mm"))
    lines = ["What each source adds on top of clean (all digits, mean, mm): RoM / Manip.",
             f"{'source':<22}" + "".join(f"{k[0]:>16}" for k in keys) + f"{'F.MKPE':>16}"]

    def delta(world: Mapping[str, Any], *path: str) -> str:
        a = [_mean(world.get(p), *path) for p in PHASES]
        c = [_mean(b["clean"].get(p), *path) for p in PHASES]
        d = ["-" if x is None or y is None else f"{x - y:+.2f}" for x, y in zip(a, c, strict=True)]
        return f"{d[0] + ' / ' + d[1]:>16}"

    for name, world in [*b["sources"].items(), ("(all: default)", b.get("default", {}))]:
        if world.get("mocap_only"):
            continue
        lines.append(f"{name:<22}" + "".join(delta(world, s, k, "all") for _, s, k in keys)
                     + delta(world, "end_to_end", "truth", "fmkpe_mm"))
    return lines + [""]


def route_figures(out_dir: Path, run: BudgetRun) -> dict[str, Any]:
    """Bend radius of the clean world's true fibers (`fiberpath.bend_radius_stats`), per phase
    over every subject's recording."""
    from fiberhand.fiberpath import bend_radius_stats
    from fiberhand.recording import read_session

    out: dict[str, Any] = {}
    for p in PHASES:
        fibers = [read_session(out_dir / "sessions" / "clean" / f"S{s:02d}_session0_{p}.mcap")
                  .fibers_mm for s in range(run.config.n_subjects)]
        out[p] = bend_radius_stats(np.concatenate(fibers), 1.0)
    return out


ROUTE_COLUMNS = (("p5_mm", "p5 of min"), ("p50_mm", "p50 of min"), ("min_mm", "min"),
                 ("fraction_below_10mm", "frames < 10 mm"),
                 ("argmin_from_distal_p50_mm", "where (from tip)"))


def route_lines(route: Mapping[str, Any]) -> list[str]:
    """The bend-radius table: per digit each frame's smallest radius (mm), RoM / Manip."""
    lines = ["Fiber route (clean world, true fibers): each frame's smallest bend radius (mm) "
             "per digit, RoM / Manip.",
             f"{'digit':<8}" + "".join(f"{label:>18}" for _, label in ROUTE_COLUMNS)]
    for d in DIGITS:
        cells = []
        for key, _ in ROUTE_COLUMNS:
            v = [route[p][d].get(key) for p in PHASES]
            scale = 100.0 if key.startswith("fraction") else 1.0
            text = [("-" if x is None else f"{scale * x:.1f}") for x in v]
            cells.append(f"{text[0] + ' / ' + text[1] + ('%' if scale > 1 else ''):>18}")
        lines.append(f"{d:<8}" + "".join(cells))
    return lines


# ------------------------------------------------------------------ plot


def write_plot(path: Path, b: Mapping[str, Any]) -> Path:
    """A stacked bar per digit: the mean fingertip error (both phases' means averaged) built
    up from the IK's own floor (true fibers), the sensing floor, the gratings (clean), and
    what each error source adds; a dot marks the default world."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def tip(world: Mapping[str, Any] | None, section: str, key: str, d: str) -> float:
        v = [_mean(world.get(p) if world else None, section, key, d) for p in PHASES]
        f = [x for x in v if x is not None]
        return float(np.mean(f)) if f else 0.0

    layers: list[tuple[str, list[float]]] = []
    floor_ik = [tip(b.get("clean"), "ik", "true_fiber_tip_mm", d) for d in DIGITS]
    sensing = [tip(b.get("sensing_floor"), "ik", "tip_mm", d) for d in DIGITS]
    clean = [tip(b.get("clean"), "ik", "tip_mm", d) for d in DIGITS]
    layers.append(("IK on true fibers", floor_ik))
    layers.append(("sensing floor (true curvature, 1 mm)",
                   [max(s - f, 0.0) for s, f in zip(sensing, floor_ik, strict=True)]))
    layers.append(("26 gratings at 10 mm (clean)",
                   [max(c - s, 0.0) for c, s in zip(clean, sensing, strict=True)]))
    for name, world in b["sources"].items():
        if world.get("mocap_only"):
            continue
        add = [max(tip(world, "ik", "tip_mm", d) - c, 0.0) for d, c in zip(DIGITS, clean,
                                                                             strict=True)]
        if max(add) > 0.05:
            layers.append((f"+ {name}", add))
    fig, ax = plt.subplots(figsize=(10, 5.5))
    x = np.arange(len(DIGITS))
    bottom = np.zeros(len(DIGITS))
    colours = plt.get_cmap("tab20")
    for k, (label, values) in enumerate(layers):
        ax.bar(x, values, 0.6, bottom=bottom, label=label, color=colours(k % 20))
        bottom += np.array(values)
    if "default" in b:
        ax.plot(x, [tip(b["default"], "ik", "tip_mm", d) for d in DIGITS], "k*",
                markersize=12, label="default world (all sources)")
    ax.set_xticks(x, DIGITS)
    ax.set_ylabel("mean fingertip error against the truth (mm)")
    ax.set_title("Error budget: where each digit's fingertip error comes from\n"
                 "(each source measured alone on top of clean; the increments need not add "
                 "up to the default world)", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", ncols=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
