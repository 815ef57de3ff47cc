"""Accumulate per-frame errors and report them as the paper's Tables I and II.

Cells: condition ("base": the glove's nominal tunnel tables; "aligned":
after the mocap-aided tunnel alignment; "oracle": on the simulator's true
tunnels (what a perfect alignment would give; simulated data only);
"paper_base" / "paper_aligned": the same two registered with the paper's
method where a run holds both methods (the demo), the unprefixed pair then
being ours; "firmware": the x86 firmware build on the aligned tables;
"transferred": registered with a tunnel alignment estimated on another
session) x phase ("range_of_motion", "manipulation"). Each metric is the
mean over the frames where it is defined: a frame's fiber-to-marker / MKPE
/ F.MKPE when at least one digit was valid, a finger's F.MKPE over the
frames where all that finger's markers were visible. Table II (per
fingertip) pools both phases, as the paper's table has one row per
condition.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fiberhand.evaluation.metrics import FiberToMarker, KeypointErrors
from fiberhand.handmodel import DIGITS

CONDITIONS: tuple[str, ...] = ("base", "aligned", "oracle", "paper_base", "paper_aligned",
                               "firmware", "transferred")
PHASES: tuple[str, ...] = ("range_of_motion", "manipulation")
CONDITION_TITLES = {"base": "Base", "aligned": "Tunnel Aligned", "oracle": "True Tunnels",
                    "paper_base": "Paper: Base",
                    "paper_aligned": "Paper: Aligned", "firmware": "Firmware (x86)",
                    "transferred": "Transferred"}
PHASE_TITLES = {"range_of_motion": "Range of Motion", "manipulation": "Manipulation"}


@dataclass
class _Cell:
    fiber_to_marker: list[float] = field(default_factory=list)
    mkpe: list[float] = field(default_factory=list)
    fmkpe: list[float] = field(default_factory=list)
    tips: list[list[float]] = field(default_factory=list)
    n_frames: int = 0


def _mean(values: Iterable[float]) -> float | None:
    v = np.asarray(list(values), dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else None


def _fmt(value: float | None, width: int) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.1f}"


class EvaluationTable:
    """Per-frame results by (condition, phase); `to_dict` / `render_*` summarise.

    Memory: five floats per metric per frame (a 2-hour capture at 60 Hz is
    ~430k frames, ~30 MB of Python floats); summaries are O(frames).
    """

    def __init__(self) -> None:
        self._cells = {(c, p): _Cell() for c in CONDITIONS for p in PHASES}

    def _cell(self, condition: str, phase: str) -> _Cell:
        try:
            return self._cells[(condition, phase)]
        except KeyError:
            raise ValueError(f"condition must be one of {CONDITIONS} and phase one of {PHASES}, "
                             f"got {condition!r}, {phase!r}") from None

    def add(
        self,
        condition: str,
        phase: str,
        fiber_to_marker_mm: float | None = None,
        mkpe_mm: float | None = None,
        fmkpe_mm: float | None = None,
        per_finger_tip_mm: ArrayLike | None = None,
    ) -> None:
        """Record one frame; None or NaN means the metric is undefined in this frame."""
        cell = self._cell(condition, phase)
        nan = math.nan
        f2m = fiber_to_marker_mm
        cell.fiber_to_marker.append(nan if f2m is None else float(f2m))
        cell.mkpe.append(nan if mkpe_mm is None else float(mkpe_mm))
        cell.fmkpe.append(nan if fmkpe_mm is None else float(fmkpe_mm))
        tips = np.full(len(DIGITS), nan) if per_finger_tip_mm is None else np.asarray(
            per_finger_tip_mm, dtype=np.float64)
        if tips.shape != (len(DIGITS),):
            raise ValueError(f"per_finger_tip_mm must be ({len(DIGITS)},), got {tips.shape}")
        cell.tips.append([float(x) for x in tips])
        cell.n_frames += 1

    def add_frame(
        self,
        condition: str,
        phase: str,
        fiber: FiberToMarker | None = None,
        keypoints: KeypointErrors | None = None,
    ) -> None:
        """Record one frame from the metric results (either may be None: not evaluated)."""
        self.add(
            condition,
            phase,
            fiber_to_marker_mm=None if fiber is None else fiber.mean_mm,
            mkpe_mm=None if keypoints is None else keypoints.mkpe_mm,
            fmkpe_mm=None if keypoints is None else keypoints.fmkpe_mm,
            per_finger_tip_mm=None if keypoints is None else keypoints.per_finger_tip_mm,
        )

    @staticmethod
    def _summary(cells: list[_Cell]) -> dict[str, Any]:
        tips = [row for c in cells for row in c.tips]
        tip_arr = np.asarray(tips, dtype=np.float64).reshape(-1, len(DIGITS))
        return {
            "fiber_to_marker_mm": _mean(x for c in cells for x in c.fiber_to_marker),
            "mkpe_mm": _mean(x for c in cells for x in c.mkpe),
            "fmkpe_mm": _mean(x for c in cells for x in c.fmkpe),
            "per_finger_fmkpe_mm": {d: _mean(tip_arr[:, i]) for i, d in enumerate(DIGITS)},
            "n_frames": sum(c.n_frames for c in cells),
        }

    def to_dict(self) -> dict[str, dict[str, dict[str, Any]]]:
        """condition -> phase -> {fiber_to_marker_mm, mkpe_mm, fmkpe_mm,
        per_finger_fmkpe_mm: {thumb..pinky}, n_frames}; an undefined mean is None
        (JSON null). JSON-serialisable as is."""
        return {c: {p: self._summary([self._cells[(c, p)]]) for p in PHASES} for c in CONDITIONS}

    def _rendered(self) -> list[str]:
        """The conditions with frames, in CONDITIONS order (a table shows only those)."""
        return [c for c in CONDITIONS if any(self._cells[(c, p)].n_frames for p in PHASES)]

    def pooled(self) -> dict[str, dict[str, Any]]:
        """condition -> the same summary over both phases (Table II's rows)."""
        return {c: self._summary([self._cells[(c, p)] for p in PHASES]) for c in CONDITIONS}

    def render_table1(self) -> str:
        """Table I layout: fiber-to-marker, MKPE, F.MKPE per phase; a row per condition."""
        s = self.to_dict()
        w0, w = 16, 9
        metrics = (("fiber_to_marker_mm", "Fiber-to-Marker (mm)"), ("mkpe_mm", "MKPE (mm)"),
                   ("fmkpe_mm", "F.MKPE (mm)"))
        group = 2 * w + 1
        head1 = f"{'Metric':<{w0}}" + "".join(f" | {t:^{group}}" for _, t in metrics)
        head2 = f"{'Phase':<{w0}}" + " | ".join(
            [""] + [f"{'RoM':>{w}} {'Manip.':>{w}}" for _ in metrics])
        lines = ["Table I. Pose benchmarking errors", head1, head2, "-" * len(head1)]
        for c in self._rendered():
            row = f"{CONDITION_TITLES[c]:<{w0}}"
            for key, _ in metrics:
                row += " | " + " ".join(_fmt(s[c][p][key], w) for p in PHASES)
            lines.append(row)
        counts = ", ".join(f"{CONDITION_TITLES[c]} {PHASE_TITLES[p]} {s[c][p]['n_frames']}"
                           for c in self._rendered() for p in PHASES)
        lines.append(f"frames: {counts}")
        return "\n".join(ln.rstrip() for ln in lines)

    def render_table2(self) -> str:
        """Table II layout: per-fingertip F.MKPE, both phases pooled; a row per condition."""
        s = self.pooled()
        w0, w = 16, 7
        head = f"{'F.MKPE (mm)':<{w0}}" + "".join(f"{d.capitalize():>{w}}" for d in DIGITS)
        lines = ["Table II. Per-fingertip pose errors", head, "-" * len(head)]
        for c in self._rendered():
            lines.append(f"{CONDITION_TITLES[c]:<{w0}}" + "".join(
                _fmt(s[c]["per_finger_fmkpe_mm"][d], w) for d in DIGITS))
        return "\n".join(lines)

    def render(self) -> str:
        return self.render_table1() + "\n\n" + self.render_table2()
