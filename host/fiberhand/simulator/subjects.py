"""Simulated subjects: real hand sizes from ANSUR II, bones that differ from the model.

`sample_subjects` draws subjects deterministically from a seed among the
ANSUR II hands (``<data>/anthropometry/ansur2_hand_dims.csv``) whose hand
length lies in the glove's size range. Each subject has

- a **model** shape: `scale_hand` from the measured length and breadth, what
  the glove's IK uses, and
- a **true** shape: the model with each of the 19 bones (the 15 in
  ``HandShape.bone_mm`` plus the 4 finger metacarpals) lengthened or
  shortened independently by N(0, (`BONE_SD_FRACTION` x its length)^2).

Bone spread. Buryanov & Kotiuk 2010 (X-rays of 66 adults) give between-person
SDs of about 2-6 mm per bone, 7-12 % of its length. That spread includes
overall hand size, which the model already takes from the measured hand
length: ANSUR II hand length has a CV of 6.1 % (all 6068 subjects), and
removing it from the published mid value, sqrt(9.5^2 - 6.1^2) = 7.3 %, leaves
about the published lower bound. We use 7 % of each bone (1.4-3.6 mm at
L = 205 mm): the deviation of a person's bone from a length-scaled model,
not from the population mean.

Size range. The glove description (``glove_v1.json``) carries only its
reference hand (``hub.placement.reference_hand_length_mm`` 205 mm, breadth
92 mm), not a fitted range; the paper's glove is for large / XL hands (data
README: about 200-215 mm). `GLOVE_HAND_LENGTH_RANGE_MM` = 195-220 mm spans
that with a margin (1950 of 6068 ANSUR II subjects: 1755 men, 195 women).
"""

from __future__ import annotations

import csv
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fiberhand.handmodel import HandShape, scale_hand
from fiberhand.simulator.data import DataNotFoundError, data_file

FloatArray = NDArray[np.float64]

ANSUR_FILE = "anthropometry/ansur2_hand_dims.csv"
GLOVE_HAND_LENGTH_RANGE_MM: tuple[float, float] = (195.0, 220.0)
BONE_SD_FRACTION = 0.07
_COLUMNS = ("gender", "handlength", "handbreadth")


@dataclass(frozen=True)
class AnsurHands:
    """ANSUR II hand sizes: ``gender`` ("M"/"F"), ``hand_length_mm``, ``hand_breadth_mm`` (N,)."""

    gender: NDArray[np.str_]
    hand_length_mm: FloatArray
    hand_breadth_mm: FloatArray


def load_ansur(path: str | Path | None = None) -> AnsurHands:
    """Read the ANSUR II hand table. ``path``: the CSV file itself, or None for the
    data file (`fiberhand.simulator.data`). Raises `DataNotFoundError` if
    missing, ValueError naming the row / column if malformed."""
    file = Path(path) if path is not None else data_file(ANSUR_FILE)
    if not file.is_file():
        raise DataNotFoundError(f"ANSUR table {file} is missing")
    with file.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in _COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{file}: missing column(s) {missing}")
        gender, length, breadth = [], [], []
        for line, row in enumerate(reader, start=2):
            try:
                length.append(float(row["handlength"]))
                breadth.append(float(row["handbreadth"]))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{file}:{line}: hand length/breadth is not a number") from exc
            gender.append(row["gender"])
    if not length:
        raise ValueError(f"{file}: no rows")
    return AnsurHands(np.array(gender), np.array(length), np.array(breadth))


@dataclass(frozen=True)
class Subject:
    """One simulated subject.

    ``index``: position in the seed's draw order (subject i is the same for
    any n); ``ansur_row``: row in the ANSUR table (0-based, header excluded).
    ``bone_delta_mm`` (5, 3): added to ``bone_mm``; ``metacarpal_delta_mm``
    (4,): finger metacarpals (index..pinky), applied by moving each MCP along
    its CMC -> MCP line. ``model_shape`` is what the glove believes,
    ``true_shape`` what generates the simulated measurements.
    """

    index: int
    ansur_row: int
    gender: str
    hand_length_mm: float
    hand_breadth_mm: float
    bone_delta_mm: FloatArray
    metacarpal_delta_mm: FloatArray
    model_shape: HandShape
    true_shape: HandShape

    @property
    def true_hand_length_mm(self) -> float:
        """Wrist joint centre to the straight middle fingertip of the true hand."""
        s = self.true_shape
        return float(s.base_mm[2, 0] + s.bone_mm[2].sum())


def perturb_bones(
    shape: HandShape, bone_delta_mm: FloatArray, metacarpal_delta_mm: FloatArray
) -> HandShape:
    """``shape`` with bones lengthened by ``bone_delta_mm`` (5, 3) and the finger
    metacarpals by ``metacarpal_delta_mm`` (4,) (each MCP moved along its CMC -> MCP
    line; the CMCs stay). Uses `dataclasses.replace`; other fields are shared."""
    bone = shape.bone_mm + np.asarray(bone_delta_mm, dtype=np.float64)
    mc = shape.base_mm[1:] - shape.finger_cmc_mm
    unit = mc / np.linalg.norm(mc, axis=1, keepdims=True)
    base = shape.base_mm.copy()
    base[1:] += np.asarray(metacarpal_delta_mm, dtype=np.float64)[:, None] * unit
    return dataclasses.replace(shape, bone_mm=bone, base_mm=base)


def eligible_rows(hands: AnsurHands,
                  length_range: tuple[float, float] = GLOVE_HAND_LENGTH_RANGE_MM
                  ) -> NDArray[np.int64]:
    """Rows whose hand length is inside ``length_range`` (inclusive), ascending."""
    lo, hi = length_range
    ok = (hands.hand_length_mm >= lo) & (hands.hand_length_mm <= hi)
    return np.flatnonzero(ok).astype(np.int64)


def available_subjects(length_range: tuple[float, float] = GLOVE_HAND_LENGTH_RANGE_MM) -> int:
    """How many distinct subjects `sample_subjects` can draw (the eligible ANSUR hands)."""
    return int(eligible_rows(load_ansur(), length_range).size)


def sample_subjects(
    n: int,
    seed: int,
    length_range: tuple[float, float] = GLOVE_HAND_LENGTH_RANGE_MM,
    bone_sd_fraction: float = BONE_SD_FRACTION,
    hands: AnsurHands | None = None,
) -> tuple[Subject, ...]:
    """``n`` distinct subjects, deterministic in ``seed``.

    Rows: a seeded permutation of the eligible rows, first ``n`` (so the
    first k subjects do not depend on n). Bone deviations: subject i draws
    from its own stream ``SeedSequence(seed).spawn`` child i. ``hands``:
    the table (default: `load_ansur()` from the repository data). Raises
    ValueError if fewer than ``n`` hands are eligible. Cost: O(N) for the
    table plus two `scale_hand` per subject.
    """
    if n < 0:
        raise ValueError("n must be >= 0")
    table = hands if hands is not None else load_ansur()
    rows = eligible_rows(table, length_range)
    if rows.size < n:
        raise ValueError(f"only {rows.size} ANSUR hands lie in {length_range} mm; asked for {n}")
    seq = np.random.SeedSequence(seed)
    order = np.random.default_rng(seq).permutation(rows)
    children = seq.spawn(n)
    out: list[Subject] = []
    for i in range(n):
        row = int(order[i])
        length = float(table.hand_length_mm[row])
        breadth = float(table.hand_breadth_mm[row])
        model = scale_hand(length, breadth)
        rng = np.random.default_rng(children[i])
        d_bone = rng.normal(0.0, 1.0, (5, 3)) * bone_sd_fraction * model.bone_mm
        d_mc = rng.normal(0.0, 1.0, 4) * bone_sd_fraction * model.finger_metacarpal_mm
        true = perturb_bones(model, d_bone, d_mc)
        out.append(Subject(i, row, str(table.gender[row]), length, breadth, d_bone, d_mc,
                           model, true))
    return tuple(out)
