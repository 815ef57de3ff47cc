"""The demo's figures (PNG, matplotlib's Agg backend: no display needed).

- ``landmark_error_histograms.png``: per subject and session, the
  distribution of landmark errors (every landmark that entered MKPE, every
  scored frame, both phases), base and tunnel-aligned overlaid, as the
  paper's per-participant histograms;
- ``fingertip_error_traces.png``: fingertip error over time per finger for
  one manipulation recording, base and aligned;
- ``hand_pose.png``: one manipulation frame in the hub frame, from two
  sides: the firmware's hand pose (its 21 landmarks), its five registered
  fibers, the tunnels as stored on the device, and the mocap reference
  (fitted landmarks, hand markers) to hold it against.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from fiberhand.evaluation import SessionScores  # noqa: E402
from fiberhand.glove import DIGITS, Glove  # noqa: E402
from fiberhand.handmodel import LANDMARK_INDEX  # noqa: E402
from fiberhand.registration import TunnelTable  # noqa: E402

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


@dataclass(frozen=True)
class PoseSnapshot:
    """One glove frame's output and its mocap reference, hub frame (mm)."""

    stem: str  # the recording
    t_s: float  # from the recording's first glove frame
    fmkpe_mm: float
    landmarks_mm: NDArray[np.float64]  # (21, 3) the firmware's pose
    fibers_mm: NDArray[np.float64]  # (5, n, 3) registered fibers
    mocap_landmarks_mm: NDArray[np.float64]  # (21, 3) the marker fit's
    markers_mm: NDArray[np.float64]  # (m, 3) hand markers, NaN where occluded


def _skeleton() -> list[list[int]]:
    """Landmark index chains to draw: each digit from the wrist, and the knuckle line."""
    i = LANDMARK_INDEX
    fingers = [d for d in DIGITS if d != "thumb"]
    chains = [[i["wrist"], i["thumb_mcp"], i["thumb_ip"], i["thumb_tip"]]]
    chains += [[i["wrist"], *(i[f"{d}_{j}"] for j in ("mcp", "pip", "dip", "tip"))]
               for d in fingers]
    chains.append([i[f"{d}_mcp"] for d in fingers])
    return chains


def hand_pose(path: Path, snap: PoseSnapshot, glove: Glove,
              tables: Mapping[str, TunnelTable]) -> Path:
    fig = plt.figure(figsize=(11, 5.5))
    views = (("dorsal view", 90.0, -90.0), ("side view", 10.0, -60.0))
    colours = plt.get_cmap("tab10")
    every = np.vstack([snap.landmarks_mm, snap.mocap_landmarks_mm,
                       snap.fibers_mm.reshape(-1, 3)])
    every = every[np.all(np.isfinite(every), axis=1)]
    centre = (every.max(axis=0) + every.min(axis=0)) / 2
    half = float((every.max(axis=0) - every.min(axis=0)).max()) / 2
    for k, (title, elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.set_proj_type("ortho")  # lengths read the same anywhere in the view
        for c, chain in enumerate(_skeleton()):
            for pts, style, label in ((snap.landmarks_mm, "-", "hand pose (firmware)"),
                                      (snap.mocap_landmarks_mm, ":", "mocap reference")):
                ax.plot(*pts[chain].T, style, color="black" if style == "-" else "tab:gray",
                        lw=1.6 if style == "-" else 1.2, label=label if c == 0 else None)
        ax.scatter(*snap.landmarks_mm.T, s=8, color="black")
        seen = snap.markers_mm[np.all(np.isfinite(snap.markers_mm), axis=1)]
        ax.scatter(*seen.T, s=10, marker="x", color="tab:gray", label="hand markers")
        for d, digit in enumerate(DIGITS):
            fiber = snap.fibers_mm[d]
            ax.plot(*fiber.T, color=colours(d), lw=1.2, label=f"{digit} fiber")
            ax.plot(*tables[digit].points_mm.T, color=colours(d), lw=4.0, alpha=0.35)
        ax.scatter(*glove.hub.markers_mm.T, s=14, marker="s", color="tab:brown",
                   label="hub markers")
        for axis, set_lim in zip(range(3), (ax.set_xlim, ax.set_ylim, ax.set_zlim), strict=True):
            set_lim(centre[axis] - half, centre[axis] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        if k == 0:
            ax.set_zticks([])  # seen from above: z is the viewing axis
        else:
            ax.set_zlabel("z (mm)")
        ax.set_title(title, fontsize=10)
    handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=8)
    fig.suptitle(f"{snap.stem.replace('_', ' ')} at {snap.t_s:.2f} s, hub frame: F.MKPE "
                 f"{snap.fmkpe_mm:.1f} mm (the median frame); thick: tunnels as stored")
    fig.tight_layout(rect=(0.0, 0.08, 1.0, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(out_dir: Path, scores: Scores, snapshot: PoseSnapshot | None = None,
                glove: Glove | None = None,
                tables: Mapping[str, TunnelTable] | None = None) -> list[Path]:
    """The figures; ``hand_pose.png`` only when a snapshot (and its glove and tables) is given."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [landmark_histograms(out_dir / "landmark_error_histograms.png", scores),
             fingertip_traces(out_dir / "fingertip_error_traces.png", scores)]
    if snapshot is not None and glove is not None and tables is not None:
        files.append(hand_pose(out_dir / "hand_pose.png", snapshot, glove, tables))
    return files
