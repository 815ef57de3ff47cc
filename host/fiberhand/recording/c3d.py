"""Mocap markers as C3D (ezc3d), the format a factory mocap system exports.

C3D stores frames at one uniform rate: frame k of the file is at time
``(first_frame + k) / rate`` (``first_frame`` 0-based here; the header holds
it 1-based). Our timestamps may have gaps, so `write_c3d` puts each
timestamp on that grid (``k = round(t * rate)``, each within 1 % of a period
of its grid time, else `ValueError`) and fills the grid frames that have no
timestamp with every marker invalid. Reading such a file back gives the
filled frames too (all NaN): the frame count is the grid's, not the input's.

An occluded marker follows the C3D spec: its residual word is -1 (invalid)
and its coordinates are written as 0. Coordinates are stored as float32
(POINT:SCALE < 0), so a round trip is exact to float32, not float64.
Cost: O(T x M); the file is written under a temporary name and renamed, so
a failed export never leaves a partial file under the final name.
"""

from __future__ import annotations

import os
import struct
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import ezc3d
import numpy as np
from numpy.typing import ArrayLike, NDArray

from fiberhand.recording.writer import default_file_mode

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: How far a timestamp may sit from its grid time, as a fraction of the period.
MAX_JITTER_PERIODS = 0.01
#: The C3D header keeps frame numbers in 16 bits.
MAX_FRAME = 65535
_UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


class C3dFormatError(ValueError):
    """A C3D file cannot be read as markers; the message names the file."""


@dataclass(frozen=True)
class C3dMarkers:
    """Markers on a uniform grid: ``t_ns[k] = round((first_frame + k) * 1e9 / rate_hz)``."""

    rate_hz: float
    first_frame: int  # 0-based index of the file's first frame on the grid
    names: tuple[str, ...]
    markers_mm: FloatArray  # (T, M, 3), NaN where occluded (or a filled gap)

    @property
    def t_ns(self) -> IntArray:
        k = self.first_frame + np.arange(self.markers_mm.shape[0], dtype=np.int64)
        return np.round(k * (1e9 / self.rate_hz)).astype(np.int64)

    @property
    def occluded(self) -> NDArray[np.bool_]:
        occluded: NDArray[np.bool_] = np.asarray(np.isnan(self.markers_mm).any(axis=2))
        return occluded


def grid_markers(
    t_or_rate: float | ArrayLike, markers_mm: ArrayLike, rate_hz: float | None = None
) -> tuple[float, int, FloatArray]:
    """(rate_hz, first_frame, markers on the full grid) for `write_c3d` (no I/O).

    ``t_or_rate``: a scalar rate in Hz (frames are consecutive from frame 0), or
    integer timestamps in ns (T,), strictly increasing; their rate is ``rate_hz``
    if given, else 1e9 / the median step.
    """
    pos = np.asarray(markers_mm, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"markers_mm has shape {pos.shape}, expected (T, M, 3)")
    t_arr = np.asarray(t_or_rate)
    if t_arr.ndim == 0:
        rate = float(t_arr)
        if rate_hz is not None and rate_hz != rate:
            raise ValueError("give the rate once: as t_or_rate or as rate_hz")
        k = np.arange(pos.shape[0], dtype=np.int64)
    else:
        if not np.issubdtype(t_arr.dtype, np.integer):
            raise TypeError(f"timestamps are integer nanoseconds, got {t_arr.dtype}")
        t = t_arr.astype(np.int64)
        if t.shape != (pos.shape[0],):
            raise ValueError(f"{t.shape[0]} timestamps for {pos.shape[0]} marker frames")
        if t.size and t[0] < 0:
            raise ValueError("timestamps must not be negative")
        steps = np.diff(t)
        if np.any(steps <= 0):
            raise ValueError("timestamps must strictly increase")
        if rate_hz is not None:
            rate = float(rate_hz)
        elif steps.size:
            rate = 1e9 / float(np.median(steps))
        else:
            raise ValueError("one timestamp gives no rate: pass rate_hz")
        period_ns = 1e9 / rate
        k = np.round(t / period_ns).astype(np.int64)
        off = np.abs(t - k * period_ns)
        if off.size and off.max() > MAX_JITTER_PERIODS * period_ns:
            i = int(np.argmax(off))
            raise ValueError(
                f"timestamp {t[i]} ns is {off[i]:.0f} ns from the {rate:g} Hz grid (more than "
                f"{MAX_JITTER_PERIODS:.0%} of a period): C3D needs a uniform rate; resample first"
            )
        if np.any(np.diff(k) <= 0):
            raise ValueError(f"two timestamps fall on one {rate:g} Hz grid frame")
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be positive and finite, got {rate}")
    if k.size == 0:
        return rate, 0, pos
    first, last = int(k[0]), int(k[-1])
    if last + 1 > MAX_FRAME:
        raise ValueError(f"grid frame {last + 1} exceeds the C3D header's {MAX_FRAME}")
    full = np.full((last - first + 1, pos.shape[1], 3), np.nan)
    full[k - first] = pos
    return rate, first, full


def write_c3d(
    path: str | os.PathLike[str],
    t_or_rate: float | ArrayLike,
    names: Sequence[str],
    markers_mm: ArrayLike,
    *,
    rate_hz: float | None = None,
) -> C3dMarkers:
    """Write markers (T, M, 3) mm, NaN = occluded, to a C3D file; returns what it holds.

    ``t_or_rate`` as in `grid_markers`. Gaps become frames with every marker
    invalid (residual -1). Raises `ValueError` on a bad shape, duplicate
    names or timestamps off a uniform grid.
    """
    labels = tuple(str(n) for n in names)
    rate, first, grid = grid_markers(t_or_rate, markers_mm, rate_hz)
    if len(labels) != grid.shape[1]:
        raise ValueError(f"{len(labels)} names for {grid.shape[1]} markers")
    if len(set(labels)) != len(labels) or any(not n for n in labels):
        raise ValueError("marker names must be unique and non-empty")

    occluded: NDArray[np.bool_] = np.asarray(np.isnan(grid).any(axis=2))  # (T, M)
    points = np.ones((4, grid.shape[1], grid.shape[0]))
    points[:3] = np.where(occluded[..., None], 0.0, grid).transpose(2, 1, 0)
    residuals = np.where(occluded, -1.0, 0.0).T[None]  # (1, M, T)

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = np.array([rate])
    c["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    c.add_parameter("POINT", "UNITS", ["mm"])
    c["header"]["points"]["first_frame"] = first
    c["data"]["points"] = points
    c["data"]["meta_points"] = {"residuals": residuals}

    final = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".c3d", dir=final.parent)
    os.close(fd)
    try:
        c.write(tmp)  # ezc3d wants the ".c3d" suffix, which the temporary name has
        os.chmod(tmp, default_file_mode())  # mkstemp's 0600 would survive the rename
        os.replace(tmp, final)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    rate = float(np.float32(rate))  # the header and POINT:RATE hold it as float32
    stored = grid.astype(np.float32).astype(np.float64)
    stored[occluded] = np.nan
    return C3dMarkers(rate, first, labels, stored)


def _check_complete(path: Path) -> None:
    """Refuse a file shorter than its header says (C3D spec header words 1-10).

    ezc3d 1.7.2 does not check this: it hangs on a cut parameter section and
    silently returns a cut data section. Only sizes are read here; ezc3d
    parses everything. Raises `C3dFormatError`.
    """
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(512)
        if len(head) < 24 or head[1] != 0x50:
            raise C3dFormatError(f"{path}: not a C3D file (no 0x50 key in the header)")
        param_block = head[0]
        f.seek((param_block - 1) * 512)
        param_head = f.read(4)
    if param_block < 2 or len(param_head) < 4:
        raise C3dFormatError(f"{path}: truncated before its parameter section")
    processor = param_head[3] - 83  # 1 Intel, 2 DEC, 3 MIPS
    if processor not in (1, 2, 3):
        raise C3dFormatError(f"{path}: unknown processor type {param_head[3]}")
    order = ">" if processor == 3 else "<"
    n_points, n_analog, first, last = struct.unpack(order + "4H", head[2:10])
    (data_start,) = struct.unpack(order + "H", head[16:18])
    # Sign bit of the POINT scale: IEEE LE (Intel) byte 15, DEC word-swapped byte 13,
    # IEEE BE (MIPS) byte 12.
    sign_byte = {1: 15, 2: 13, 3: 12}[processor]
    word_bytes = 4 if head[sign_byte] & 0x80 else 2
    n_frames = max(0, last - first + 1)
    need = max(
        (param_block - 1 + param_head[2]) * 512,
        (data_start - 1) * 512 + n_frames * (4 * n_points + n_analog) * word_bytes,
    )
    if size < need:
        raise C3dFormatError(
            f"{path}: truncated: {size} bytes, its header needs {need} "
            f"({n_frames} frames of {n_points} points)"
        )


def read_c3d(path: str | os.PathLike[str]) -> C3dMarkers:
    """Markers of a C3D file in mm; NaN where the residual is negative (invalid).

    Handles POINT:UNITS mm, cm and m, and labels split over LABELS, LABELS2, ...
    Raises `FileNotFoundError` if absent, `C3dFormatError` naming the file otherwise.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such C3D file")
    _check_complete(p)
    try:
        c = ezc3d.c3d(str(p))
    except Exception as e:  # ezc3d raises RuntimeError/IOError/ValueError from C++
        raise C3dFormatError(f"{p}: not a readable C3D file ({type(e).__name__}: {e})") from e
    point = c["parameters"]["POINT"]
    labels: list[str] = list(point["LABELS"]["value"]) if "LABELS" in point else []
    i = 2
    while f"LABELS{i}" in point:
        labels.extend(point[f"LABELS{i}"]["value"])
        i += 1
    units = str(point["UNITS"]["value"][0]).strip().lower() if "UNITS" in point else "mm"
    if units not in _UNIT_TO_MM:
        raise C3dFormatError(f"{p}: POINT:UNITS {units!r} is not one of {sorted(_UNIT_TO_MM)}")
    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, M, T)
    res = np.asarray(c["data"]["meta_points"]["residuals"], dtype=np.float64)  # (1, M, T)
    if pts.shape[1] != len(labels):
        raise C3dFormatError(f"{p}: {pts.shape[1]} points but {len(labels)} labels")
    markers = pts[:3].transpose(2, 1, 0) * _UNIT_TO_MM[units]  # (T, M, 3)
    markers[res[0].T < 0] = np.nan
    rate = float(c["header"]["points"]["frame_rate"])
    first = int(c["header"]["points"]["first_frame"])
    return C3dMarkers(rate, first, tuple(s.strip() for s in labels), markers)
