"""OptiTrack Motive CSV exports: a reader for the marker columns, and a writer for tests.

The layout (Motive 2.x / 3.x "Data Export: CSV", header on):

    Format Version,1.23,Take Name,T,...,Export Frame Rate,120.000000,...,
        Rotation Type,Quaternion,Length Units,Meters,Coordinate Space,Global
    (blank)
    ,Type,Marker,Marker,Marker,Rigid Body,...
    ,Name,Glove:hub_a,Glove:hub_a,Glove:hub_a,...
    ,ID,1,1,1,...
    [,Parent,...]                       (Motive 3 exports)
    ,,Position,Position,Position,Rotation,...
    Frame,Time (Seconds),X,Y,Z,...
    0,0.000000,0.1023,0.0412,...         (a blank cell: the marker is occluded)

Row one is key/value pairs; the label rows are found by their name in the
second column and the column-name row by ``Frame`` in the first, so the
optional ``Parent`` row and extra header keys do not matter. Only
``Marker`` columns of category ``Position`` are read (rigid bodies,
bones, quality columns are skipped); markers named ``Unlabeled ...`` are
counted and dropped (they carry no label to match). Versions outside
`SUPPORTED_VERSIONS` are refused: the layout was checked against
OptiTrack's published description of 1.2x exports, not against other
versions.

Motive's header does not state the up axis (Motive's own frame is Y-up;
its export dialog can remap axes): the station configures it and checks
it from the hub markers (`fiberhand.station.capture`). If a file carries
an ``Up Axis`` key it is read and held against the configuration.

`write_motive_csv` is a **test and simulation tool**: it writes the same
layout so the station can be exercised on simulated captures. It is not
a claim to reproduce every detail of Motive's exporter.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: Export format versions whose layout this reader knows (Motive 2.0-3.x).
SUPPORTED_VERSIONS: tuple[str, ...] = ("1.21", "1.22", "1.23", "1.24", "1.25")
ROTATION_TYPES = ("Quaternion", "XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_UNIT_TO_MM = {"Meters": 1000.0, "Centimeters": 10.0, "Millimeters": 1.0}
_LABEL_ROWS = ("Type", "Name", "ID", "Parent")
#: A row's time may sit this far (fraction of a period) from frame / rate.
MAX_JITTER_PERIODS = 0.01


class MotiveFormatError(ValueError):
    """The file is not a Motive CSV export this reader supports; the message names it."""


@dataclass(frozen=True)
class MotiveMarkers:
    """Labelled markers of an export, in the file's axes, millimetres (NaN = occluded)."""

    path: Path
    header: dict[str, str]
    format_version: str
    rate_hz: float
    frame: NDArray[np.int64]  # (T,) Motive frame numbers
    t_ns: NDArray[np.int64]  # (T,) the Time column
    names: tuple[str, ...]
    markers_mm: FloatArray  # (T, M, 3)
    unlabeled: int = 0  # unlabeled marker columns dropped
    up_axis: str | None = None  # "x" / "y" / "z" if the header states one
    length_units: str = "Meters"
    rotation_type: str = "Quaternion"
    skipped_types: tuple[str, ...] = field(default_factory=tuple)  # "<Type> <category>"


def _pairs(row: Sequence[str], path: Path) -> dict[str, str]:
    cells = [c.strip() for c in row]
    while cells and not cells[-1]:
        cells.pop()
    if len(cells) % 2:
        cells.append("")
    out = {cells[i]: cells[i + 1] for i in range(0, len(cells), 2) if cells[i]}
    if "Format Version" not in out:
        raise MotiveFormatError(f"{path}: not a Motive CSV export (no 'Format Version' in "
                                "the first row; export with the header on)")
    return out


def _rate(header: dict[str, str], path: Path) -> float:
    text = header.get("Export Frame Rate") or header.get("Capture Frame Rate")
    if text is None:
        raise MotiveFormatError(f"{path}: the header has no 'Export Frame Rate'")
    try:
        rate = float(text)
    except ValueError:
        raise MotiveFormatError(f"{path}: Export Frame Rate {text!r} is not a number") from None
    if not (math.isfinite(rate) and rate > 0):
        raise MotiveFormatError(f"{path}: Export Frame Rate must be positive, got {text!r}")
    return rate


def read_motive_csv(path: str | os.PathLike[str]) -> MotiveMarkers:
    """Read the labelled marker positions of a Motive CSV export (mm, file axes).

    Raises `FileNotFoundError` if absent, `MotiveFormatError` naming the file
    and the row otherwise. Cost: O(rows x columns), the whole file in memory.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such Motive CSV file")
    try:
        rows = list(csv.reader(io.StringIO(p.read_text(encoding="utf-8-sig"))))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise MotiveFormatError(f"{p}: not a readable CSV file ({exc})") from None
    if not rows:
        raise MotiveFormatError(f"{p}: empty file")
    header = _pairs(rows[0], p)
    version = header["Format Version"]
    if version not in SUPPORTED_VERSIONS:
        raise MotiveFormatError(f"{p}: Motive CSV format version {version!r} is not supported "
                                f"(supported: {', '.join(SUPPORTED_VERSIONS)})")
    units = header.get("Length Units", "")
    if units not in _UNIT_TO_MM:
        raise MotiveFormatError(f"{p}: Length Units {units!r} is not one of "
                                f"{', '.join(_UNIT_TO_MM)}")
    rotation = header.get("Rotation Type", "")
    if rotation not in ROTATION_TYPES:
        raise MotiveFormatError(f"{p}: Rotation Type {rotation!r} is not one of "
                                f"{', '.join(ROTATION_TYPES)}")
    space = header.get("Coordinate Space", "Global")
    if space != "Global":
        raise MotiveFormatError(f"{p}: Coordinate Space {space!r}: export markers in Global "
                                "coordinates")
    up = header.get("Up Axis")
    if up is not None and up.lower() not in ("x", "y", "z"):
        raise MotiveFormatError(f"{p}: Up Axis {up!r} is not X, Y or Z")
    rate = _rate(header, p)

    head = next((i for i, r in enumerate(rows) if len(r) > 1 and r[0].strip() == "Frame"
                 and r[1].strip().startswith("Time")), None)
    if head is None or head < 2:
        raise MotiveFormatError(f"{p}: no 'Frame,Time (Seconds),...' column row")
    labels = {r[1].strip(): r for r in rows[1:head] if len(r) > 1 and not r[0].strip()
              and r[1].strip() in _LABEL_ROWS}
    for need in ("Type", "Name"):
        if need not in labels:
            raise MotiveFormatError(f"{p}: no ',{need},...' row above the column row")
    category = rows[head - 1]
    dims = [c.strip() for c in rows[head]]
    width = len(dims)

    def cell(row: Sequence[str], j: int) -> str:
        return row[j].strip() if j < len(row) else ""

    names: list[str] = []
    columns: list[int] = []
    unlabeled = 0
    skipped: set[str] = set()
    j = 2
    while j < width:
        kind, name = cell(labels["Type"], j), cell(labels["Name"], j)
        if kind != "Marker" or cell(category, j) != "Position":
            if kind:
                skipped.add(f"{kind} {cell(category, j)}".rstrip())
            j += 1
            continue
        if [cell(labels["Name"], j + k) for k in range(3)] != [name] * 3 or \
                dims[j:j + 3] != ["X", "Y", "Z"]:
            raise MotiveFormatError(f"{p}: marker {name!r} at column {j + 1} does not have "
                                    "X, Y, Z position columns")
        if name.startswith("Unlabeled"):
            unlabeled += 1
        elif name in names:
            raise MotiveFormatError(f"{p}: marker {name!r} appears twice")
        elif not name:
            raise MotiveFormatError(f"{p}: a marker at column {j + 1} has no name")
        else:
            names.append(name)
            columns.append(j)
        j += 3

    body = [(i, r) for i, r in enumerate(rows) if i > head and any(c.strip() for c in r)]
    n = len(body)
    frames = np.empty(n, dtype=np.int64)
    times = np.empty(n)
    markers = np.full((n, len(names), 3), np.nan)
    for i, (row_index, r) in enumerate(body):
        try:
            frames[i] = int(r[0])
            times[i] = float(r[1])
            for m, c in enumerate(columns):
                vals = [cell(r, c + k) for k in range(3)]
                if all(vals):
                    markers[i, m] = [float(v) for v in vals]
        except (ValueError, IndexError):
            raise MotiveFormatError(f"{p}: data row at line {row_index + 1} is not numeric "
                                    f"({','.join(r[:4])}...)") from None
    if n and not np.all(np.isfinite(times)):
        raise MotiveFormatError(f"{p}: a Time cell is not finite")
    if n > 1 and np.any(np.diff(times) <= 0):
        raise MotiveFormatError(f"{p}: Time must strictly increase")
    if n > 1:
        expected = times[0] + (frames - frames[0]) / rate
        off = np.abs(times - expected)
        if off.max() > MAX_JITTER_PERIODS / rate:
            k = int(np.argmax(off))
            raise MotiveFormatError(f"{p}: frame {frames[k]} at {times[k]:.6f} s is off the "
                                    f"{rate:g} Hz grid of its frame number")
    markers *= _UNIT_TO_MM[units]
    return MotiveMarkers(p, header, version, rate, frames,
                         np.round(times * 1e9).astype(np.int64), tuple(names), markers,
                         unlabeled, None if up is None else up.lower(), units, rotation,
                         tuple(sorted(skipped)))


def write_motive_csv(path: str | os.PathLike[str], rate_hz: float, names: Sequence[str],
                     markers_mm: ArrayLike, *, first_frame: int = 0,
                     version: str = "1.23", asset: str = "", units: str = "Meters",
                     take_name: str = "fiberhand", unlabeled: int = 0) -> None:
    """Test/simulation tool: write markers (T, M, 3) mm, NaN = occluded, as a Motive export.

    Frame k is Motive frame ``first_frame + k`` at ``(first_frame + k) / rate_hz``
    s. ``asset`` prefixes the labels as Motive does for an asset's markers
    (``Glove:label``); ``unlabeled`` appends that many all-blank unlabeled
    marker columns. Version "1.25" adds Motive 3's ``Parent`` row. Values in
    ``units`` with 6 decimals (1 um in metres).
    """
    if version not in SUPPORTED_VERSIONS:
        raise ValueError(f"version {version!r} is not one of {SUPPORTED_VERSIONS}")
    pos = np.asarray(markers_mm, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (len(names), 3):
        raise ValueError(f"markers_mm has shape {pos.shape}, expected (T, {len(names)}, 3)")
    scale = 1.0 / _UNIT_TO_MM[units]
    labels = [f"{asset}:{n}" if asset else str(n) for n in names]
    labels += [f"Unlabeled {1000 + k}" for k in range(unlabeled)]
    m = len(labels)
    n = pos.shape[0]
    header = ["Format Version", version, "Take Name", take_name, "Take Notes", "",
              "Capture Frame Rate", f"{rate_hz:.6f}", "Export Frame Rate", f"{rate_hz:.6f}",
              "Capture Start Time", "2024-01-01 12.00.00.000 PM", "Total Frames in Take",
              str(n), "Total Exported Frames", str(n), "Rotation Type", "Quaternion",
              "Length Units", units, "Coordinate Space", "Global"]
    rows: list[list[str]] = [header, [],
                             ["", "Type", *["Marker"] * (3 * m)],
                             ["", "Name", *[x for x in labels for _ in range(3)]],
                             ["", "ID", *[str(k + 1) for k in range(m) for _ in range(3)]]]
    if version == "1.25":
        rows.append(["", "Parent", *[""] * (3 * m)])
    rows.append(["", "", *["Position"] * (3 * m)])
    rows.append(["Frame", "Time (Seconds)", *["X", "Y", "Z"] * m])
    for k in range(n):
        frame = first_frame + k
        cells = [str(frame), f"{frame / rate_hz:.6f}"]
        for i in range(len(names)):
            v = pos[k, i]
            cells += [""] * 3 if np.isnan(v).any() else [f"{x * scale:.6f}" for x in v]
        cells += [""] * (3 * unlabeled)
        rows.append(cells)
    out = io.StringIO()
    csv.writer(out, lineterminator="\r\n").writerows(rows)
    Path(path).write_text(out.getvalue(), encoding="utf-8")
