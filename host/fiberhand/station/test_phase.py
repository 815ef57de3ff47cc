"""Range-of-motion selection from metadata and from motion content."""

from __future__ import annotations

import numpy as np
import pytest

from fiberhand.station.phase import NoRangeOfMotionError, select_range_of_motion

RATE = 60.0


def _session(n: int = 600) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames 0-199 the hand moves through the lab, 200-499 it is still while the fingers
    flex (20 mm), 500-599 it moves again."""
    t = np.arange(n) / RATE
    hub = np.zeros((n, 3))
    hub[:200, 0] = 300.0 * t[:200]  # 300 mm/s
    hub[200:500] = hub[199]
    hub[500:, 1] = 250.0 * (t[500:] - t[500])
    hub[500:, 0] = hub[199, 0]
    distal = np.zeros((n, 5, 3))
    distal[:, :, 2] = 10.0 * np.sin(2 * np.pi * 0.5 * t)[:, None]
    return t, hub, distal


def test_metadata_range_of_motion_is_the_whole_recording() -> None:
    t, hub, distal = _session()
    sel = select_range_of_motion("range_of_motion", t, hub, distal)
    assert sel.source == "metadata" and sel.frames.size == t.size


def test_motion_content_finds_the_still_stretch() -> None:
    t, hub, distal = _session()
    sel = select_range_of_motion("", t, hub, distal)
    assert sel.source == "motion content"
    assert abs(int(sel.frames[0]) - 200) <= 16 and abs(int(sel.frames[-1]) - 499) <= 16
    assert min(sel.sweep_mm.values()) > 15.0


def test_manipulation_metadata_has_none() -> None:
    t, hub, distal = _session()
    with pytest.raises(NoRangeOfMotionError, match="'manipulation' recording"):
        select_range_of_motion("manipulation", t, hub, distal, "x.mcap")


def test_never_still_has_none() -> None:
    t, hub, distal = _session()
    hub[:, 2] = 200.0 * t
    with pytest.raises(NoRangeOfMotionError, match="held still"):
        select_range_of_motion("", t, hub, distal)


def test_still_fingers_are_no_range_of_motion() -> None:
    t, hub, distal = _session()
    distal[:, 3] = 0.0  # the ring finger never moves
    with pytest.raises(NoRangeOfMotionError, match="ring 0.0 mm"):
        select_range_of_motion("range_of_motion", t, hub, distal)
