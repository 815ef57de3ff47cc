"""The demo's figures (PNG, matplotlib's Agg backend: no display needed).

- ``landmark_error_histograms.png``: per subject and session, the
  distribution of landmark errors (every landmark that entered MKPE, every
  scored frame, both phases), base and tunnel-aligned overlaid, as the
  paper's per-participant histograms;
- ``fingertip_error_traces.png``: fingertip error over time per finger for
  one manipulation recording, base and aligned.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)
import numpy as np  # noqa: E402

from fiberhand.evaluation import SessionScores  # noqa: E402
from fiberhand.glove import DIGITS  # noqa: E402

Scores = Mapping[str, Mapping[str, tuple[str, SessionScores]]]
COLOURS = {"base": "tab:red", "aligned": "tab:blue"}
LABELS = {"base": "base", "aligned": "tunnel aligned"}


def _session_key(stem: str) -> str:
    """"S00_session0_manipulation" -> "S00_session0" (one don of one subject)."""
    return "_".join(stem.split("_")[:2])


def landmark_histograms(path: Path, scores: Scores) -> Path:
    groups: dict[str, dict[str, list[np.ndarray]]] = {}
    for condition, recs in scores.items():
        for stem, (_, s) in recs.items():
            values = s.landmark_mm[np.isfinite(s.landmark_mm)]
            groups.setdefault(_session_key(stem), {}).setdefault(condition, []).append(values)
    keys = sorted(groups)
    cols = min(2, len(keys))
    rows = (len(keys) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 3.2 * rows), squeeze=False)
    top = max((float(np.percentile(np.concatenate(v), 99)) for g in groups.values()
               for v in g.values() if np.concatenate(v).size), default=10.0)
    bins = np.linspace(0.0, top, 40)
    for ax, key in zip(axes.flat, keys, strict=False):
        for condition, parts in groups[key].items():
            data = np.concatenate(parts)
            if data.size:
                ax.hist(data, bins=bins, alpha=0.55, color=COLOURS.get(condition),
                        label=f"{LABELS.get(condition, condition)} (mean {data.mean():.1f} mm)")
        ax.set_title(key.replace("_", " "))
        ax.set_xlabel("landmark error (mm)")
        ax.set_ylabel("samples")
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    fig.suptitle("Landmark errors against the mocap reference")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fingertip_traces(path: Path, scores: Scores) -> Path:
    manip = sorted(stem for stem, (phase, _) in scores.get("base", {}).items()
                   if phase == "manipulation")
    if not manip:
        raise ValueError("no manipulation recording to plot")
    stem = manip[0]
    fig, axes = plt.subplots(len(DIGITS), 1, figsize=(9, 8), sharex=True)
    for condition, recs in scores.items():
        if stem not in recs:
            continue
        s = recs[stem][1]
        t = (s.t_ns - s.t_ns[0]) / 1e9
        for d, ax in enumerate(axes):
            ax.plot(t, s.per_finger_tip_mm[:, d], lw=0.8, color=COLOURS.get(condition),
                    label=LABELS.get(condition, condition))
    for d, ax in enumerate(axes):
        ax.set_ylabel(f"{DIGITS[d]}\n(mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time (s); gaps: glove frames dropped or a finger's markers occluded")
    fig.suptitle(f"Fingertip error over time, {stem.replace('_', ' ')}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(out_dir: Path, scores: Scores) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    return [landmark_histograms(out_dir / "landmark_error_histograms.png", scores),
            fingertip_traces(out_dir / "fingertip_error_traces.png", scores)]
