"""Test support: short simulated station sessions and their captures in both formats.

`quick_rom_session` simulates the fist and splay steps of the
range-of-motion protocol, every second frame (about 4 s, 230 frames: every
digit moves, the hand stays still), worn by one subject on one don of glove
seed 1 (one glove for every call, as at a station). The simulator writes the
MCAP and the C3D (Z up, the glove's clock). `motive_from_c3d` re-exports
the C3D as a Motive CSV (Y up, metres), optionally with an injected clock
offset. Not a station input path: only the tests and the tools use it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fiberhand.recording import read_c3d
from fiberhand.station.capture import TO_LAB
from fiberhand.station.motive import write_motive_csv

GLOVE_SEED = 1


def quick_rom_session(path: Path, subject_index: int = 0, don_seed: int = 2,
                      seed: int = 4, stride: int = 2) -> Path:
    """Simulate the short range of motion to ``path`` (+ ``.c3d`` beside it); returns path."""
    from fiberhand.glove import load_glove
    from fiberhand.simulator.motion import Motion
    from fiberhand.simulator.rom import rom_motion
    from fiberhand.simulator.sensor import ErrorModel, glove_instance, session_state
    from fiberhand.simulator.session import simulate_session
    from fiberhand.simulator.subjects import sample_subjects

    glove = load_glove()
    model = ErrorModel()
    subject = sample_subjects(subject_index + 1, 0)[subject_index]
    full = rom_motion(subject.true_shape)
    start = next(s.start for s in full.steps if s.name == "fist")
    theta = full.theta[start::stride]
    n = theta.shape[0]
    motion = Motion(np.arange(n) / full.rate_hz, theta, full.source, "range_of_motion",
                    full.rate_hz, np.full(n, np.nan), np.zeros(n, dtype=np.uint8))
    simulate_session(path, glove, glove_instance(glove, GLOVE_SEED, model), subject, 0,
                     session_state(glove, don_seed, model), motion, model, seed)
    return path


def motive_from_c3d(c3d: Path, out: Path, *, offset_frames: int = 0, asset: str = "",
                    version: str = "1.23", unlabeled: int = 0) -> Path:
    """The C3D's markers as a Motive CSV export, Y up, metres.

    ``offset_frames`` > 0: the mocap started that many frames after the glove
    (its first frames are dropped and its clock starts at 0 there), so
    ``t_glove = t_capture + offset_frames / rate``.
    """
    c = read_c3d(c3d)
    to_file = TO_LAB["y"].T  # lab (Z up) -> Motive (Y up)
    markers = c.markers_mm[offset_frames:] @ to_file.T
    write_motive_csv(out, c.rate_hz, c.names, markers, asset=asset, version=version,
                     unlabeled=unlabeled)
    return out
