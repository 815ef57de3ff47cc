"""Run the x86 firmware build over a recorded session (``fh_replay``, firmware/replay/).

`replay_session` writes the session's wavelength frames, with the hand,
the hub placement and the tunnel tables, to ``fh_replay``'s stdin in the
FHRP layout (documented in firmware/replay/replay_main.cpp) and parses the
FHPO pose records it writes back: the firmware's answer frame by frame,
for `fiberhand.firmware.fidelity` to hold against the float reference.
"""

from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fiberhand.firmware.encode import (
    POS_BITS,
    WAVELENGTH_BITS,
    placement_bytes,
    shape_bytes,
    theta_value,
)
from fiberhand.glove import DIGITS, HubPlacement
from fiberhand.handmodel import HandShape
from fiberhand.recording import Session
from fiberhand.registration import TunnelTable

FloatArray = NDArray[np.float64]
REPO = Path(__file__).resolve().parents[3]
#: Where `make firmware` builds the x86 programs; FIBERHAND_FW_DIR overrides.
DEFAULT_BUILD_DIR = REPO / "build" / "firmware-host"
LAYOUT_VERSION = 1
#: Firmware DigitStatus values (firmware/pipeline/pipeline.hpp), in order.
DIGIT_STATUS = ("ok", "fiber_missing", "shape_failed", "registration_failed", "not_converged")

_N_DIGITS, _N_CORES, _N_GRATINGS = 5, 3, 26
FRAME_DTYPE = np.dtype([
    ("t_ns", "<i8"), ("present", "u1"),
    ("wavelengths", "<i4", (_N_DIGITS, _N_CORES, _N_GRATINGS)),
    ("valid", "u1", (_N_DIGITS, _N_CORES, _N_GRATINGS)),
])
_POSE_DTYPE = np.dtype([
    ("t_ns", "<i8"), ("solved", "u1"), ("converged", "u1"), ("iterations", "u1"),
    ("status", "u1", (_N_DIGITS,)), ("detail", "u1", (_N_DIGITS,)),
    ("start_index", "<i2", (_N_DIGITS,)), ("digit_rms", "<i4", (_N_DIGITS,)),
    ("theta", "<i4", (28,)), ("landmarks", "<i4", (21, 3)),
])
_POSE_FIBERS_DTYPE = np.dtype(_POSE_DTYPE.descr + [("fibers", "<i4", (_N_DIGITS, 251, 3))])


class ReplayError(RuntimeError):
    """fh_replay is missing, refused its input or stopped early."""


@dataclass(frozen=True)
class FirmwarePoses:
    """The firmware's output per glove frame (G frames), hub frame.

    ``status`` (G, 5) indices into DIGIT_STATUS; ``start_index`` (G, 5)
    upsampled registration start (-1 where none); ``theta`` (G, 28) rad/mm
    and ``landmarks_mm`` (G, 21, 3) as the firmware holds them (the
    previous pose where ``solved`` is False); ``seconds``: wall time of the
    run (process, pipe and parse; `pipeline_seconds` is the pipeline's own); ``log``:
    fh_replay's closing line (its counters); ``fibers_mm``
    (G, 5, 251, 3) the registered fibers in the hub frame (NaN where none)
    when asked for.
    """

    t_ns: NDArray[np.int64]
    solved: NDArray[np.bool_]
    converged: NDArray[np.bool_]
    iterations: NDArray[np.int64]
    status: NDArray[np.uint8]
    start_index: NDArray[np.int64]
    digit_rms_mm: FloatArray
    theta: FloatArray
    landmarks_mm: FloatArray
    seconds: float
    log: str
    fibers_mm: FloatArray | None = None

    @property
    def pipeline_seconds(self) -> float:
        """Time fh_replay spent inside the pipeline (no I/O), from its closing line."""
        match = re.search(r"pipeline (\d+) ns", self.log)
        if match is None:
            raise ReplayError(f"fh_replay's closing line has no pipeline time: {self.log!r}")
        return int(match.group(1)) * 1e-9

    @property
    def fibers_ok(self) -> NDArray[np.bool_]:
        return np.asarray(self.start_index >= 0)

    @property
    def solved_landmarks_mm(self) -> FloatArray:
        """Landmarks with NaN where the IK did not run (the reference's convention)."""
        return np.where(self.solved[:, None, None], self.landmarks_mm, np.nan)


def firmware_binary(name: str) -> Path:
    """One of the x86 firmware's programs (fh_replay, fiberhand-fw-sim), or
    ReplayError saying how to build it."""
    override = os.environ.get("FIBERHAND_FW_DIR")
    path = (Path(override) if override else DEFAULT_BUILD_DIR) / name
    if not path.is_file() or not os.access(path, os.X_OK):
        found = shutil.which(name) if not override else None
        if found:
            return Path(found)
        raise ReplayError(f"{name} not found at {path}; build the firmware with "
                          "`make firmware` (or set FIBERHAND_FW_DIR)")
    return path


def replay_binary() -> Path:
    return firmware_binary("fh_replay")


def encode_frames(session: Session) -> bytes:
    """The session's wavelength frames in the FHRP frame layout."""
    frames = np.flatnonzero(session.has_wavelengths)
    out = np.zeros(frames.size, dtype=FRAME_DTYPE)
    out["t_ns"] = session.t_ns[frames]
    present = session.wavelengths_present[frames]  # (G, 5)
    out["present"] = (present * (1 << np.arange(_N_DIGITS))).sum(axis=1)
    valid = session.valid[frames].transpose(0, 1, 3, 2)  # (G, 5, cores, gratings)
    wl = session.wavelengths_pm[frames].transpose(0, 1, 3, 2)
    q = np.where(valid, np.round(np.nan_to_num(wl) * 2.0**WAVELENGTH_BITS), 0.0)
    out["wavelengths"] = q.astype(np.int32)
    out["valid"] = valid.astype(np.uint8)
    return out.tobytes()


def stream_header(tables: Mapping[str, TunnelTable], shape: HandShape,
                  placement: HubPlacement) -> bytes:
    """The FHRP header: layout version, hand, hub placement and the five tunnel tables."""
    head = b"FHRP" + struct.pack("<H", LAYOUT_VERSION) + shape_bytes(shape)
    head += placement_bytes(placement)
    for digit in DIGITS:
        blob = tables[digit].to_bytes()
        head += struct.pack("<I", len(blob)) + blob
    return head


def encode_stream(session: Session, tables: Mapping[str, TunnelTable], shape: HandShape,
                  placement: HubPlacement) -> bytes:
    """fh_replay's whole input: the header, then every wavelength frame of ``session``."""
    return stream_header(tables, shape, placement) + encode_frames(session)


def decode_poses(data: bytes) -> NDArray[np.void]:
    """FHPO bytes -> pose records (with a ``fibers`` field when fh_replay had --fibers)."""
    if data[:4] != b"FHPO" or len(data) < 7:
        raise ReplayError("fh_replay wrote no FHPO header")
    version, flags = struct.unpack_from("<HB", data, 4)
    if version != LAYOUT_VERSION:
        raise ReplayError(f"fh_replay wrote layout version {version}, expected {LAYOUT_VERSION}")
    dtype = _POSE_FIBERS_DTYPE if flags & 1 else _POSE_DTYPE
    body = data[7:]
    if len(body) % dtype.itemsize:
        raise ReplayError("fh_replay's output ends inside a pose record")
    return np.frombuffer(body, dtype=dtype)


def replay_raw_theta(session: Session, tables: Mapping[str, TunnelTable], shape: HandShape,
                     placement: HubPlacement,
                     frames: NDArray[np.int64] | None = None) -> NDArray[np.int64]:
    """fh_replay's raw theta (the device's ints) for the session's frames, or for the
    subsequence ``frames`` (what a device that lost some on its link received): the
    bit-for-bit oracle of a device's poses."""
    records = np.frombuffer(encode_frames(session), dtype=FRAME_DTYPE)
    if frames is not None:
        records = records[frames]
    out, _ = _run_fh_replay([str(replay_binary())],
                            stream_header(tables, shape, placement) + records.tobytes())
    return decode_poses(out)["theta"].astype(np.int64)


def _run_fh_replay(args: list[str], stream: bytes) -> tuple[bytes, str]:
    """fh_replay's stdout and stderr for ``stream``; ReplayError when it exits non-zero."""
    proc = subprocess.run(args, input=stream, capture_output=True, check=False)
    log = proc.stderr.decode("utf-8", "replace").strip()
    if proc.returncode != 0:
        raise ReplayError(f"fh_replay exited with {proc.returncode}: {log}")
    return proc.stdout, log


def replay_session(session: Session, tables: Mapping[str, TunnelTable], shape: HandShape,
                   placement: HubPlacement, binary: Path | None = None,
                   fibers: bool = False) -> FirmwarePoses:
    """Every wavelength frame of ``session`` through the x86 firmware pipeline.

    fibers: also return the registered fibers (15 kB per frame through the pipe).

    Raises ReplayError when fh_replay is missing, exits non-zero or returns
    a different number of frames than it was given.
    """
    exe = binary or replay_binary()
    stream = encode_stream(session, tables, shape, placement)
    n_frames = int(np.count_nonzero(session.has_wavelengths))
    started = time.perf_counter()
    args = [str(exe), "--fibers"] if fibers else [str(exe)]
    out, log = _run_fh_replay(args, stream)
    seconds = time.perf_counter() - started
    rec = decode_poses(out)
    if rec.size != n_frames:
        raise ReplayError(f"fh_replay returned {rec.size} poses for {n_frames} frames")
    scale = 2.0**-POS_BITS
    return FirmwarePoses(
        t_ns=rec["t_ns"].astype(np.int64),
        solved=rec["solved"].astype(bool),
        converged=rec["converged"].astype(bool),
        iterations=rec["iterations"].astype(np.int64),
        status=rec["status"].copy(),
        start_index=rec["start_index"].astype(np.int64),
        digit_rms_mm=rec["digit_rms"] * scale,
        theta=theta_value(rec["theta"]),
        landmarks_mm=rec["landmarks"] * scale,
        seconds=seconds,
        log=log.splitlines()[-1] if log else "",
        fibers_mm=(np.where((rec["start_index"] >= 0)[:, :, None, None],
                            rec["fibers"] * scale, np.nan) if fibers else None),
    )
