"""The marker-set description: which label in a capture file is which marker of the glove.

A JSON file (the built-in `marker_set_v1.json` holds the simulator's labels)::

    {"format": "fiberhand-marker-set", "version": 1, "name": "...",
     "asset": "",                       # Motive asset prefix: "Glove" matches "Glove:label"
     "hub":          {"<label>": "<glove hub marker>", ...},           # all 7
     "finger_loops": {"<label>": "<on-fiber MARKER_SET marker>", ...}, # all 14
     "hand":         {"<label>": "<other MARKER_SET marker>", ...},    # all 5
     "ignore":       ["<label>", ...]}  # labels a capture may carry that are not used

The roles are fixed by the glove description (hub marker names) and by
`fiberhand.evaluation.MARKER_SET` (its ``on_fiber`` markers are the finger
loops); the labels are whatever the lab named them. `load_marker_set`
checks the file against those roles; `MarkerSet.select` checks a capture's
labels against the file and names every missing and every extra label.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fiberhand.evaluation import MARKER_SET
from fiberhand.glove import Glove

FloatArray = NDArray[np.float64]
FORMAT = "fiberhand-marker-set"
VERSION = 1
DEFAULT_MARKER_SET = Path(__file__).with_name("marker_set_v1.json")
SECTIONS = ("hub", "finger_loops", "hand")


class MarkerSetError(ValueError):
    """A marker-set file or a capture that does not match it; the message lists every problem."""


def _roles(glove: Glove) -> dict[str, tuple[str, ...]]:
    return {"hub": tuple(glove.hub.marker_names),
            "finger_loops": tuple(k for k, s in MARKER_SET.items() if s.on_fiber),
            "hand": tuple(k for k, s in MARKER_SET.items() if not s.on_fiber)}


@dataclass(frozen=True)
class MarkerSet:
    """label -> role per section; ``hand_roles`` is MARKER_SET order, ``hub_roles`` the glove's."""

    path: Path
    name: str
    asset: str
    label_of: Mapping[str, str]  # role -> label (every role of every section)
    ignore: frozenset[str]
    hand_roles: tuple[str, ...]  # MARKER_SET order (loops and other hand markers)
    hub_roles: tuple[str, ...]

    def _bare(self, label: str) -> str:
        prefix = f"{self.asset}:"
        return label[len(prefix):] if self.asset and label.startswith(prefix) else label

    def select(self, names: Sequence[str], markers_mm: FloatArray, source: str = "the capture"
               ) -> tuple[FloatArray, FloatArray]:
        """(hand (T, 19, 3) in MARKER_SET order, hub (T, 7, 3) in the glove's order).

        Raises `MarkerSetError` naming every label of the set the capture lacks
        and every capture label the set neither uses nor ignores.
        """
        bare = [self._bare(n) for n in names]
        index = {b: i for i, b in enumerate(bare)}
        wanted = {self.label_of[r]: r for r in (*self.hand_roles, *self.hub_roles)}
        missing = [lab for lab in wanted if lab not in index]
        extra = [n for n, b in zip(names, bare, strict=True)
                 if b not in wanted and b not in self.ignore]
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"missing {len(missing)} label(s) of the marker set: "
                             + ", ".join(missing))
            if extra:
                parts.append(f"{len(extra)} label(s) not in the marker set: " + ", ".join(extra))
            raise MarkerSetError(f"{source} does not match marker set {self.path.name} "
                                 f"({self.name}): " + "; ".join(parts)
                                 + " (fix the labels or the marker-set file's mapping/ignore)")
        hand = markers_mm[:, [index[self.label_of[r]] for r in self.hand_roles]]
        hub = markers_mm[:, [index[self.label_of[r]] for r in self.hub_roles]]
        return hand, hub


def _section(data: Mapping[str, Any], key: str, path: Path, problems: list[str]
             ) -> dict[str, str]:
    value = data.get(key)
    if not isinstance(value, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
        problems.append(f"'{key}' must be an object of label -> marker name")
        return {}
    return dict(value)


def load_marker_set(path: str | os.PathLike[str] | None, glove: Glove) -> MarkerSet:
    """Read and check a marker-set file against the glove's roles (None: the built-in one).

    Raises `FileNotFoundError` or `MarkerSetError` naming the file and every problem.
    """
    p = Path(path) if path is not None else DEFAULT_MARKER_SET
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such marker-set file")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MarkerSetError(f"{p}: not a JSON file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise MarkerSetError(f"{p}: not a marker-set file ('format' must be {FORMAT!r})")
    if data.get("version") != VERSION:
        raise MarkerSetError(f"{p}: marker-set version {data.get('version')!r} is not "
                             f"supported (this station reads version {VERSION})")
    problems: list[str] = []
    roles = _roles(glove)
    label_of: dict[str, str] = {}
    seen: dict[str, str] = {}
    for key in SECTIONS:
        mapping = _section(data, key, p, problems)
        unknown = [r for r in mapping.values() if r not in roles[key]]
        if unknown:
            problems.append(f"'{key}' maps to unknown marker(s) {', '.join(unknown)} "
                            f"(expected: {', '.join(roles[key])})")
        if mapping and (absent := [r for r in roles[key] if r not in mapping.values()]):
            problems.append(f"'{key}' has no label for {', '.join(absent)}")
        for label, role in mapping.items():
            if role in label_of:
                problems.append(f"marker {role} has two labels ({label_of[role]}, {label})")
            if label in seen:
                problems.append(f"label {label} is used twice ({seen[label]}, {role})")
            label_of.setdefault(role, label)
            seen.setdefault(label, role)
    ignore = data.get("ignore", [])
    if not isinstance(ignore, list) or not all(isinstance(s, str) for s in ignore):
        problems.append("'ignore' must be a list of labels")
        ignore = []
    if clash := [s for s in ignore if s in seen]:
        problems.append(f"label(s) both used and ignored: {', '.join(clash)}")
    asset = data.get("asset", "")
    if not isinstance(asset, str):
        problems.append("'asset' must be a string")
        asset = ""
    if problems:
        raise MarkerSetError(f"{p}: " + "; ".join(problems))
    return MarkerSet(p, str(data.get("name", p.stem)), asset, label_of, frozenset(ignore),
                     tuple(MARKER_SET), roles["hub"])
