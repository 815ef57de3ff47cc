"""The x86 firmware (fh_replay) over a simulated session, against the float reference."""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from fiberhand.cli import main
from fiberhand.firmware import (
    FINGERTIPS,
    ReplayError,
    compare,
    replay_binary,
    replay_session,
)
from fiberhand.firmware.encode import (
    nominal_wavelengths_q8,
    quantize,
    rounded_placement,
    rounded_shape,
    theta_raw,
    theta_value,
)
from fiberhand.firmware.replay import REPO, FirmwarePoses, decode_poses, encode_stream
from fiberhand.glove import HubPlacement, load_glove
from fiberhand.handmodel import HandShape, scale_hand
from fiberhand.recording import Session
from fiberhand.reference import (
    PosedSession,
    RegisteredSession,
    calibrate_placement,
    register_session,
    solve_session,
)
from fiberhand.registration import build_tunnel_tables
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

GLOVE = load_glove()
TABLES = build_tunnel_tables(GLOVE, 3)


@dataclass(frozen=True)
class Replayed:
    session: Session
    shape: HandShape
    placement: HubPlacement
    registered: RegisteredSession
    reference: PosedSession
    firmware: FirmwarePoses


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory) -> Replayed:
    path = tmp_path_factory.mktemp("replay") / "s.mcap"
    _, session = short_session(path, ErrorModel(), 3.0, 11)
    meta = session.metadata
    shape = rounded_shape(scale_hand(meta.hand_length_mm, meta.hand_breadth_mm))
    registered = register_session(session, GLOVE.fiber, TABLES)
    placement = rounded_placement(calibrate_placement(registered, shape, GLOVE.hub.placement))
    reference = solve_session(registered, shape, placement)
    firmware = replay_session(session, TABLES, shape, placement)
    return Replayed(session, shape, placement, registered, reference, firmware)


def test_firmware_follows_the_float_reference(replayed: Replayed) -> None:
    registered, reference, firmware = replayed.registered, replayed.reference, replayed.firmware
    fid = compare(registered, reference, firmware, multiplier=3)
    n = registered.t_ns.size  # glove frames (the stream has gaps)
    assert fid.frames_compared == n > 100
    assert fid.solved_disagreements == 0
    # A start index may flip where two placements' misfits tie to a few parts
    # per million (the one excuse; the 10,000-frame figure is `make
    # demo`'s): at most one here, and away from flips the tips agree to
    # micrometres.
    assert fid.registration_flips <= 1
    assert fid.registration_index_agreement >= 1.0 - 1.0 / fid.fiber_frames_compared
    assert fid.fingertip_diff_mm_p99 <= 0.01
    assert fid.fingertip_diff_mm_max_away_from_flips <= 0.1
    assert fid.fingertip_diff_mm_max <= (3.0 if fid.registration_flips else 0.1)
    # Not a vacuous agreement: the tips move by centimetres over the session.
    tips = reference.landmarks_mm[:, list(FINGERTIPS)]
    assert np.ptp(tips, axis=0).max() > 10.0
    assert f"{n} frames, {n} solved" in firmware.log


def test_corrupted_table_is_refused_in_words(replayed: Replayed) -> None:
    session, shape, placement = replayed.session, replayed.shape, replayed.placement
    stream = bytearray(encode_stream(session, TABLES, shape, placement))
    stream[6 + 73 * 4 + 48 + 4 + 200] ^= 0x01  # a byte inside the thumb's table
    proc = subprocess.run([str(replay_binary())], input=bytes(stream), capture_output=True,
                          check=False)
    assert proc.returncode == 2
    assert b"tunnel table 0" in proc.stderr and b"CRC" in proc.stderr


def test_truncated_input_keeps_the_frames_before_it(replayed: Replayed) -> None:
    session, shape, placement = replayed.session, replayed.shape, replayed.placement
    stream = encode_stream(session, TABLES, shape, placement)
    frame_bytes = 8 + 1 + 5 * 3 * 26 * 4 + 5 * 3 * 26
    header = len(stream) - int(session.has_wavelengths.sum()) * frame_bytes
    cut = header + 9 * frame_bytes + 100  # 9 whole frames and part of the 10th
    proc = subprocess.run([str(replay_binary())], input=stream[:cut], capture_output=True,
                          check=False)
    assert proc.returncode == 2 and b"truncated frame" in proc.stderr
    assert decode_poses(proc.stdout).size == 9


def test_not_an_fhrp_stream() -> None:
    proc = subprocess.run([str(replay_binary())], input=b"MCAP0\r\n", capture_output=True,
                          check=False)
    assert proc.returncode == 2 and b"not an FHRP stream" in proc.stderr


def test_missing_binary_says_how_to_build_it(monkeypatch: pytest.MonkeyPatch,
                                             tmp_path: Path) -> None:
    monkeypatch.setenv("FIBERHAND_FW_DIR", str(tmp_path / "nope"))
    with pytest.raises(ReplayError, match="make firmware"):
        replay_binary()


def test_theta_encoding_round_trips_to_the_formats_resolution() -> None:
    rng = np.random.default_rng(0)
    theta = rng.uniform(-3.0, 3.0, 28)
    theta[3:6] = rng.uniform(-500.0, 500.0, 3)
    back = theta_value(theta_raw(theta))
    assert np.all(np.abs(back[3:6] - theta[3:6]) <= 0.5 / 2**16)
    assert np.all(np.abs(np.delete(back - theta, [3, 4, 5])) <= 0.5 / 2**28)
    with pytest.raises(ValueError, match="out of range"):
        quantize([40000.0], 16)


def test_cli_replay_writes_poses_and_compares(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.mcap"
    short_session(path, ErrorModel(), 1.0, 5)
    out = tmp_path / "poses.npz"
    assert main(["replay", str(path), "--out", str(out), "--compare"]) == 0
    text = capsys.readouterr().out
    assert "glove frames through the x86 firmware" in text
    assert "registration index agreement" in text and f"wrote {out}" in text
    with np.load(out) as poses:
        n = poses["t_ns"].size
        assert n > 30 and poses["landmarks_mm"].shape == (n, 21, 3)
        assert list(poses["status_names"])[0] == "ok"
        assert np.all(poses["start_index"][poses["status"] == 0] >= 0)


def test_cli_replay_errors_are_one_line(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "none.mcap")]) == 2
    assert "none.mcap does not exist" in capsys.readouterr().err


def test_nominal_wavelengths_are_the_firmwares() -> None:
    header = (REPO / "firmware" / "generated" / "fiber_constants.hpp").read_text()
    table = re.search(r"kNominal\[kGratings\] = \{([^}]*)\}", header)
    assert table is not None
    assert nominal_wavelengths_q8().tolist() == [int(v) for v in table.group(1).split(",")]
