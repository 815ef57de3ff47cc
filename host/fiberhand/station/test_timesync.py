"""Clock offsets: known lags on synthetic signals, a known offset injected into a capture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fiberhand.station.conftest import OFFSET_FRAMES
from fiberhand.station.timesync import (
    SyncError,
    cross_correlate,
    estimate_offset,
    resample_markers,
)
from fiberhand.station.workflow import prepare_session

RATE = 60.0


def _signal(n: int, seed: int) -> np.ndarray:
    """(n, 5) smooth random motion, the kind both sides see."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    f = rng.uniform(0.2, 1.5, (4, 5))
    p = rng.uniform(0, 2 * np.pi, (4, 5))
    return np.sum(np.sin(2 * np.pi * f[None] * t[:, None, None] + p[None]), axis=1)


@pytest.mark.parametrize("lag", [-37, -1, 0, 5, 120])
def test_known_lag_recovered_through_a_nonlinear_sensor(lag: int) -> None:
    x = _signal(900, lag + 100)
    grid = np.arange(900)
    glove = 20.0 + 3.0 * x + 0.2 * x**3  # a monotonic, non-linear view of the same motion
    glove[::7] = np.nan  # dropped frames
    mocap_grid = grid - lag  # the mocap clock: glove frame n is mocap frame n - lag
    est, r, _ = cross_correlate(grid, glove, mocap_grid, x, 200)
    assert abs(est - lag) < 0.25 and r > 0.9


def test_estimate_offset_modes() -> None:
    x = _signal(600, 1)
    grid = np.arange(600)
    g, m = (grid, x), (grid - 12, x)  # mocap 12 frames behind the glove's clock
    got = estimate_offset(g, m, RATE, "xcorr")
    assert got.mode == "xcorr" and abs(got.offset_ns - 12 / RATE * 1e9) < 0.25e9 / RATE
    assert estimate_offset(g, m, RATE, "auto").mode == "xcorr"
    shared = estimate_offset(g, (grid, x), RATE, "auto")
    assert shared.mode == "shared" and shared.offset_ns == 0
    with pytest.raises(SyncError, match=r"not on the glove's clock.*\+200\.0 ms"):
        estimate_offset(g, m, RATE, "shared")
    noise = np.random.default_rng(5).normal(size=x.shape)
    with pytest.raises(SyncError, match="do not line up"):
        estimate_offset(g, (grid, noise), RATE, "auto")


def test_resample_exact_and_interpolated() -> None:
    t_cap = np.arange(10, dtype=np.int64) * 10_000_000  # 100 Hz
    markers = np.arange(10, dtype=np.float64)[:, None, None] * np.ones((1, 2, 3))
    markers[6, 1] = np.nan
    glove_t = np.array([25_000_000, 40_000_000, 65_000_000, 200_000_000])
    out = resample_markers(t_cap, markers, glove_t, offset_ns=-5_000_000)
    # capture times 30 ms (exact frame 3), 45 ms (between 4 and 5), 70 ms (frame 7), beyond
    np.testing.assert_array_equal(out[0], markers[3])
    np.testing.assert_allclose(out[1, 0], 4.5)
    np.testing.assert_array_equal(out[2], markers[7])
    assert np.isnan(out[3]).all()
    mid = resample_markers(t_cap, markers, np.array([55_000_000]), 0)
    assert np.isnan(mid[0, 1]).all() and np.allclose(mid[0, 0], 5.5)  # one neighbour unseen


def test_injected_offset_found_on_a_simulated_capture(captures: dict[str, Path],
                                                      tmp_path: Path) -> None:
    set_file = tmp_path / "set.json"
    from fiberhand.station.markerset import DEFAULT_MARKER_SET

    set_file.write_text(DEFAULT_MARKER_SET.read_text().replace('"asset": ""',
                                                               '"asset": "Glove"'))
    shared = prepare_session(captures["a"], captures["a_csv"])
    assert shared.sync.mode == "shared" and shared.sync.offset_ns == 0
    assert abs(shared.sync.xcorr_offset_ns) < 0.5e9 / RATE
    late = prepare_session(captures["a"], captures["a_offset_csv"], marker_set=set_file)
    want = OFFSET_FRAMES / RATE * 1e9
    assert late.sync.mode == "xcorr" and abs(late.sync.offset_ns - want) < 1e9 / RATE
    with pytest.raises(SyncError, match="not on the glove's clock"):
        prepare_session(captures["a"], captures["a_offset_csv"], marker_set=set_file,
                        sync="shared")
