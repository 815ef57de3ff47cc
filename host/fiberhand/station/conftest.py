"""Simulated station sessions shared by the station tests (simulated once per test run)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from fiberhand.recording import SessionWriter, read_session
from fiberhand.station._synthetic import motive_from_c3d, quick_rom_session

#: The injected clock offset of ``a_offset.csv``: the mocap started this many frames late.
OFFSET_FRAMES = 21


@pytest.fixture(scope="session")
def captures(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Subject 0 (don A) and subject 1 (don B) on one glove: MCAP + C3D (Z up, shared
    clock) each; don A also as Motive CSV (Y up, metres), on the shared clock and with an
    injected offset (asset prefix, Motive 3 layout, unlabeled columns)."""
    d = tmp_path_factory.mktemp("station")
    a = quick_rom_session(d / "a.mcap", 0, 2, seed=4)
    b = quick_rom_session(d / "b.mcap", 1, 3, seed=5)
    return {"a": a, "a_c3d": a.with_suffix(".c3d"), "b": b, "b_c3d": b.with_suffix(".c3d"),
            "a_csv": motive_from_c3d(a.with_suffix(".c3d"), d / "a.csv"),
            "a_offset_csv": motive_from_c3d(a.with_suffix(".c3d"), d / "a_offset.csv",
                                            offset_frames=OFFSET_FRAMES, asset="Glove",
                                            version="1.25", unlabeled=2)}


def rewrite_phase(src: Path, dst: Path, phase: str) -> Path:
    """A copy of a recording's wavelength frames with another phase in its metadata."""
    s = read_session(src)
    meta = dataclasses.replace(s.metadata, phase=phase)
    with SessionWriter(dst, meta) as w:
        for k in np.flatnonzero(s.has_wavelengths):
            w.write_frame(int(s.t_ns[k]), wavelengths_pm=s.wavelengths_pm[k], valid=s.valid[k],
                          wavelengths_present=s.wavelengths_present[k])
    return dst
