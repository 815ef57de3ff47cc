"""Glove and mocap on one clock: the offset between them, and the markers resampled.

Convention: ``offset_ns`` is glove time minus capture time of the same
instant, ``t_glove = t_capture + offset_ns``.

- **shared**: the capture's time axis is the glove's (a lab with genlock or
  timecode into the recorder; the simulator's exports): offset 0. The
  cross-correlation below still runs as a check: a capture whose motion
  lags the glove's by more than `SHARED_TOLERANCE_FRAMES` is refused.
- **xcorr**: the offset that best lines up a motion signal both see: per
  digit, the speed of the distal loop marker in the hub frame (mocap: hub
  markers + loop markers) and of the registered fiber's tip in the hub
  frame (glove: shape sensing + registration). Both go on the glove's
  frame grid; the offset maximises the Pearson correlation over the
  samples both have (NaN-aware), refined to a fraction of a frame by a
  parabola through the peak.
- **auto**: xcorr; an estimate within half a frame of 0 is taken as the
  shared clock (offset exactly 0).

`resample_markers` puts the markers on the glove's timestamps: the exact
capture frame when one falls there (within 0.1 % of a period), else a
linear interpolation between the two neighbours when both see the marker.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
SyncMode = Literal["auto", "shared", "xcorr"]

#: Largest |offset| searched, seconds.
MAX_OFFSET_S = 10.0
#: A lag counts only where this many samples overlap (and a third of the shorter signal).
MIN_OVERLAP = 60
#: Arc length (mm) from the fiber's tip to its second tangent: about the proximal loop, so
#: the bend spans the DIP and PIP as the three loop markers' angle does.
BEND_ARC_MM = 60.0
#: Below this peak correlation the signals do not see the same motion.
MIN_CORRELATION = 0.5
SHARED_TOLERANCE_FRAMES = 2.0
_EXACT = 1e-3  # of a period: a capture frame "at" a glove timestamp


class SyncError(ValueError):
    """Glove and mocap cannot be put on one clock; the message says why."""


@dataclass(frozen=True)
class TimeSync:
    mode: str  # how the applied offset was chosen: "shared" or "xcorr"
    offset_ns: int  # applied: t_glove = t_capture + offset_ns
    xcorr_offset_ns: int  # the cross-correlation's estimate (also in shared mode)
    correlation: float  # Pearson r at the peak
    overlap: int  # samples in the peak's overlap

    def as_dict(self) -> dict[str, float | int | str]:
        return {"mode": self.mode, "offset_ms": self.offset_ns / 1e6,
                "xcorr_offset_ms": self.xcorr_offset_ns / 1e6,
                "correlation": self.correlation, "overlap_frames": self.overlap}


def _on_grid(t_ns: IntArray, values: FloatArray, rate_hz: float) -> tuple[IntArray, FloatArray]:
    """Samples on the integer grid ``round(t * rate_hz)``, NaN where none."""
    grid = np.round(t_ns * (rate_hz / 1e9)).astype(np.int64)
    first = int(grid.min())
    dense = np.full((int(grid.max()) - first + 1, *values.shape[1:]), np.nan)
    dense[grid - first] = values
    return np.arange(first, first + dense.shape[0], dtype=np.int64), dense


def _unit(v: FloatArray) -> FloatArray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


def _angle_deg(u: FloatArray, v: FloatArray) -> FloatArray:
    return np.asarray(np.degrees(np.arccos(np.clip(np.sum(_unit(u) * _unit(v), axis=-1),
                                                   -1.0, 1.0))))


def mocap_bend(t_ns: IntArray, distal: FloatArray, intermediate: FloatArray,
               proximal: FloatArray, rate_hz: float) -> tuple[IntArray, FloatArray]:
    """(grid, (N, 5) deg): per digit, the angle between the distal-intermediate and the
    intermediate-proximal marker lines (each (T, 5, 3); NaN where a marker is unseen)."""
    return _on_grid(t_ns, _angle_deg(distal - intermediate, intermediate - proximal), rate_hz)


def glove_bend(t_ns: IntArray, fibers_mm: FloatArray, ok: NDArray[np.bool_],
               rate_hz: float, spacing_mm: float = 1.0) -> tuple[IntArray, FloatArray]:
    """(grid, (N, 5) deg): per digit, the angle between the fiber's tangents at its tip and
    `BEND_ARC_MM` back (5 mm chords). A rigid invariant of the shape: registration only
    adds its failures (NaN), not its slides."""
    back = int(round(BEND_ARC_MM / spacing_mm))
    k = int(round(5.0 / spacing_mm))
    tip = fibers_mm[:, :, -1] - fibers_mm[:, :, -1 - k]
    mid = fibers_mm[:, :, -1 - back] - fibers_mm[:, :, -1 - back - k]
    return _on_grid(t_ns, np.where(ok, _angle_deg(tip, mid), np.nan), rate_hz)


def cross_correlate(grid_a: IntArray, a: FloatArray, grid_b: IntArray, b: FloatArray,
                    max_lag: int) -> tuple[float, float, int]:
    """Lag L (frames, fractional) with a(n) ~ b(n - L), its correlation and overlap.

    ``a``, ``b`` (N, D) on integer grids; NaN = no sample. The score of a lag
    is the mean over channels of |Pearson r| on the samples both have (a
    channel needs half the shorter signal): the sign and the scale of each
    channel's relation are free (a fiber bend and a marker angle need only
    move together). Cost: O(max_lag x N x D).
    Raises `SyncError` when no lag has enough overlap.
    """
    lo = int(min(grid_a.min(), grid_b.min()))
    hi = int(max(grid_a.max(), grid_b.max()))
    ea = np.full((hi - lo + 1, a.shape[1]), np.nan)
    eb = np.full_like(ea, np.nan)
    ea[grid_a - lo], eb[grid_b - lo] = a, b
    need = max(MIN_OVERLAP, min(int(np.isfinite(a).any(axis=1).sum()),
                                int(np.isfinite(b).any(axis=1).sum())) // 2)
    lags = np.arange(-max_lag, max_lag + 1)
    r = np.full(lags.size, np.nan)
    counts = np.zeros(lags.size, dtype=np.int64)
    n = ea.shape[0]
    for i, lag in enumerate(lags.tolist()):
        if abs(lag) >= n:
            continue
        x = ea[max(lag, 0): n + min(lag, 0)]
        y = eb[max(-lag, 0): n - max(lag, 0)]
        both = np.isfinite(x) & np.isfinite(y)
        counts[i] = int(both.any(axis=1).sum())
        per_channel = []
        for d in range(x.shape[1]):
            m = both[:, d]
            if m.sum() < need:
                continue
            xv, yv = x[m, d] - x[m, d].mean(), y[m, d] - y[m, d].mean()
            den = float(np.sqrt(np.sum(xv * xv) * np.sum(yv * yv)))
            if den > 0:
                per_channel.append(abs(float(np.sum(xv * yv)) / den))
        if per_channel:
            r[i] = float(np.mean(per_channel))
    if not np.isfinite(r).any():
        raise SyncError("glove and mocap share no stretch of motion long enough to line up "
                        f"(at least {need} frames)")
    i = int(np.nanargmax(r))
    frac = 0.0
    if 0 < i < r.size - 1 and np.isfinite(r[i - 1]) and np.isfinite(r[i + 1]):
        den = r[i - 1] - 2.0 * r[i] + r[i + 1]
        frac = 0.5 * (r[i - 1] - r[i + 1]) / den if den < 0 else 0.0
    return float(lags[i] + frac), float(r[i]), int(counts[i])


def estimate_offset(glove: tuple[IntArray, FloatArray], mocap: tuple[IntArray, FloatArray],
                    rate_hz: float, mode: SyncMode = "auto",
                    max_offset_s: float = MAX_OFFSET_S) -> TimeSync:
    """The offset (module docstring) from the two speed signals on the glove's grid."""
    if mode not in ("auto", "shared", "xcorr"):
        raise SyncError(f"sync mode {mode!r} is not auto, shared or xcorr")
    lag, r, overlap = cross_correlate(*glove, *mocap, int(round(max_offset_s * rate_hz)))
    xcorr_ns = int(round(lag * 1e9 / rate_hz))
    if r < MIN_CORRELATION:
        raise SyncError(f"glove and mocap motion do not line up (best correlation {r:.2f} at "
                        f"{xcorr_ns / 1e6:+.0f} ms, need {MIN_CORRELATION}): is this the same "
                        "session?")
    if mode == "shared":
        if abs(lag) > SHARED_TOLERANCE_FRAMES:
            raise SyncError(f"the capture's timestamps are not on the glove's clock: its motion "
                            f"lines up at {xcorr_ns / 1e6:+.1f} ms (r = {r:.2f}); use --sync "
                            "xcorr")
        return TimeSync("shared", 0, xcorr_ns, r, overlap)
    if mode == "auto" and abs(lag) <= 0.5:
        return TimeSync("shared", 0, xcorr_ns, r, overlap)
    return TimeSync("xcorr", xcorr_ns, xcorr_ns, r, overlap)


def resample_markers(capture_t_ns: IntArray, markers_mm: FloatArray, glove_t_ns: IntArray,
                     offset_ns: int) -> FloatArray:
    """Markers (G, M, 3) at each glove timestamp (module docstring); NaN where unseen."""
    tau = glove_t_ns.astype(np.float64) - offset_ns  # capture time of each glove frame
    t = capture_t_ns.astype(np.float64)
    period = float(np.median(np.diff(t)))
    j = np.searchsorted(t, tau)  # t[j-1] < tau <= t[j]
    out = np.full((glove_t_ns.size, *markers_mm.shape[1:]), np.nan)
    for g in range(glove_t_ns.size):
        k = int(j[g])
        if k < t.size and abs(t[k] - tau[g]) <= _EXACT * period:
            out[g] = markers_mm[k]
        elif k > 0 and abs(t[k - 1] - tau[g]) <= _EXACT * period:
            out[g] = markers_mm[k - 1]
        elif 0 < k < t.size and t[k] - t[k - 1] <= 1.5 * period:
            w = (tau[g] - t[k - 1]) / (t[k] - t[k - 1])
            out[g] = (1.0 - w) * markers_mm[k - 1] + w * markers_mm[k]  # NaN if either unseen
    return out
