"""A mocap capture from a lab file, in the station's lab frame, with its axes checked.

`read_capture` reads a C3D file (`fiberhand.recording.read_c3d`) or a Motive
CSV export (`fiberhand.station.motive`) into one `Capture`. The file's up
axis is configured (``up``: Motive is Y-up, many C3D tools Z-up; the
default follows the format) and the markers are turned into the **lab
frame**: right-handed, Z up, millimetres (a Y-up file by the proper
rotation x, y, z -> x, -z, y).

`check_axes` then checks that configuration against the glove's hub
markers instead of trusting it:

- **scale**: the hub markers' pairwise distances against their design
  distances (a file in metres read as millimetres is 1000x off);
- **handedness**: the design hub must fit the measured one by a proper
  rotation (a mirrored axis convention fits only by a reflection);
- **up**: the hub's dorsal normal (the palm frame's +z through the nominal
  placement) must point closest to lab +Z over the range-of-motion frames,
  the station protocol's dorsum-up posture.

Each failure is a `CaptureError` that says what the geometry shows and what
to pass instead.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fiberhand.evaluation import hub_alignment
from fiberhand.glove import Glove
from fiberhand.recording import read_c3d
from fiberhand.station.motive import read_motive_csv

FloatArray = NDArray[np.float64]

#: Lab frame from a file's axes, by the file's up axis (proper rotations).
TO_LAB: dict[str, FloatArray] = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}
DEFAULT_UP = {"c3d": "z", "motive-csv": "y"}
#: Hub spacing may differ from design by this fraction (marker radius, noise).
SCALE_TOLERANCE = 0.1
#: A proper-rotation hub fit worse than this (mm RMS) is not the glove's hub.
MAX_HUB_RMS_MM = 3.0


class CaptureError(ValueError):
    """A capture that cannot be used as configured; the message says why and what to do."""


@dataclass(frozen=True)
class Capture:
    """Markers on the capture's own clock, lab frame (Z up), mm; NaN = occluded."""

    path: Path
    format: str  # "c3d" or "motive-csv"
    rate_hz: float
    t_ns: NDArray[np.int64]  # (T,) the file's time axis
    names: tuple[str, ...]
    markers_mm: FloatArray  # (T, M, 3) lab frame
    up: str  # the file's configured up axis
    notes: tuple[str, ...] = ()


def capture_format(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix == ".c3d":
        return "c3d"
    if suffix == ".csv":
        return "motive-csv"
    raise CaptureError(f"{path}: unknown mocap format {suffix!r}: give a .c3d file or a "
                       "Motive .csv export")


def read_capture(path: str | os.PathLike[str], up: str | None = None) -> Capture:
    """Read a C3D or Motive CSV capture and turn it into the lab frame.

    ``up``: the file's up axis, "y" or "z" (default: "z" for C3D, "y" for
    Motive). A Motive header that states an up axis must agree. Raises
    `FileNotFoundError`, `C3dFormatError` / `MotiveFormatError` (bad file) or
    `CaptureError`.
    """
    p = Path(path)
    fmt = capture_format(p)
    axis = (up or DEFAULT_UP[fmt]).lower()
    if axis not in TO_LAB:
        raise CaptureError(f"up axis {up!r} is not one of {', '.join(TO_LAB)}")
    notes: list[str] = []
    if fmt == "c3d":
        c = read_c3d(p)
        rate, t_ns, names, markers = c.rate_hz, c.t_ns, c.names, c.markers_mm
    else:
        m = read_motive_csv(p)
        if m.up_axis is not None and m.up_axis != axis:
            raise CaptureError(f"{p}: the header says Up Axis {m.up_axis.upper()} but the "
                               f"station is configured for {axis.upper()} up")
        rate, t_ns, names, markers = m.rate_hz, m.t_ns, m.names, m.markers_mm
        notes.append(f"Motive CSV format {m.format_version}, {m.length_units}, "
                     f"{m.markers_mm.shape[1]} labelled markers"
                     + (f", {m.unlabeled} unlabeled columns dropped" if m.unlabeled else ""))
    if markers.shape[0] < 2:
        raise CaptureError(f"{p}: {markers.shape[0]} frames: too short to calibrate from")
    lab = markers @ TO_LAB[axis].T
    return Capture(p, fmt, float(rate), np.asarray(t_ns, dtype=np.int64), tuple(names), lab,
                   axis, tuple(notes))


@dataclass(frozen=True)
class AxisCheck:
    scale: float  # measured / design hub spacing (median)
    hub_rms_mm: float  # median proper-rotation fit residual
    dorsal_lab: FloatArray  # (3,) median dorsal normal in the lab frame
    up_angle_deg: float  # angle between it and lab +Z
    frames: int  # frames the up axis was judged on

    def as_dict(self) -> dict[str, object]:
        return {"hub_scale": self.scale, "hub_rms_mm": self.hub_rms_mm,
                "dorsal_normal_lab": [float(v) for v in self.dorsal_lab],
                "up_angle_deg": self.up_angle_deg, "frames": self.frames}


def _fit_rms(design: FloatArray, measured: FloatArray) -> float:
    al = hub_alignment(design, measured)
    return float("inf") if al is None else al.rms_mm


def _usable(hub_mm: FloatArray) -> NDArray[np.int64]:
    return np.flatnonzero(np.all(np.isfinite(hub_mm), axis=2).sum(axis=1) >= 3)


def check_hub_geometry(capture: Capture, hub_mm: FloatArray, glove: Glove) -> tuple[float, float]:
    """(scale, fit RMS mm): the hub markers' spacing and handedness (module docstring).

    ``hub_mm`` (T, 7, 3): the hub markers in the glove's order, lab frame.
    Raises `CaptureError`. Cost: one 7-point Kabsch per sampled frame (<= 200).
    """
    design = glove.hub.markers_mm
    usable = _usable(hub_mm)
    if usable.size == 0:
        raise CaptureError(f"{capture.path}: no frame shows 3 hub markers: the hub cannot be "
                           "located")
    iu, ju = np.triu_indices(design.shape[0], 1)
    d_design = np.linalg.norm(design[iu] - design[ju], axis=1)
    d_meas = np.linalg.norm(hub_mm[:, iu] - hub_mm[:, ju], axis=2)  # (T, pairs)
    scale = float(np.nanmedian(d_meas[usable] / d_design))
    if abs(scale - 1.0) > SCALE_TOLERANCE:
        raise CaptureError(
            f"{capture.path}: the hub markers are {scale:.4g} times their design spacing: the "
            "file's length unit is not what it says (C3D POINT:UNITS, Motive 'Length Units')")
    sample = usable[:: max(1, usable.size // 200)]
    rms = float(np.median([_fit_rms(design, hub_mm[k]) for k in sample]))
    if rms > MAX_HUB_RMS_MM:
        mirrored = hub_mm * np.array([1.0, 1.0, -1.0])
        rms_m = float(np.median([_fit_rms(design, mirrored[k]) for k in sample]))
        if rms_m < MAX_HUB_RMS_MM:
            raise CaptureError(
                f"{capture.path}: the hub markers fit the glove's hub only as a mirror image "
                f"({rms:.1f} mm RMS, mirrored {rms_m:.2f} mm): the file's axes are left-handed "
                f"or the glove is the other hand ({glove.handedness} expected)")
        raise CaptureError(f"{capture.path}: the hub markers do not fit the glove's hub "
                           f"({rms:.1f} mm RMS): check the marker set's hub labels")
    return scale, rms


def check_up_axis(capture: Capture, hub_mm: FloatArray, glove: Glove,
                  frames: NDArray[np.int64]) -> FloatArray:
    """The median dorsal normal (lab frame) over ``frames``; `CaptureError` unless it is +Z."""
    design = glove.hub.markers_mm
    judge = np.intersect1d(_usable(hub_mm), frames)
    if judge.size == 0:
        raise CaptureError(f"{capture.path}: no range-of-motion frame shows 3 hub markers")
    dorsal_hub = glove.hub.placement.rotation.T @ np.array([0.0, 0.0, 1.0])
    normals = []
    for k in judge[:: max(1, judge.size // 200)]:
        al = hub_alignment(design, hub_mm[k])
        if al is not None:
            normals.append(al.rotation.T @ dorsal_hub)  # hub -> lab
    n = np.median(np.array(normals), axis=0)
    n /= np.linalg.norm(n)
    axis = int(np.argmax(np.abs(n)))
    if axis != 2 or n[2] < 0:
        in_file = TO_LAB[capture.up].T @ n
        f_axis = int(np.argmax(np.abs(in_file)))
        sign = "+" if in_file[f_axis] > 0 else "-"
        hint = (f"pass --up {'xyz'[f_axis]}" if sign == "+" and "xyz"[f_axis] in TO_LAB
                else "re-export the capture with Y or Z up")
        raise CaptureError(
            f"{capture.path}: configured {capture.up.upper()} up, but the hub's dorsal normal "
            f"points along the file's {sign}{'XYZ'[f_axis]} axis during the range of motion "
            f"(dorsum up in the station protocol): {hint}")
    return np.asarray(n)


def check_axes(capture: Capture, hub_mm: FloatArray, glove: Glove,
               frames: NDArray[np.int64] | None = None) -> AxisCheck:
    """`check_hub_geometry` then `check_up_axis` on ``frames`` (default all)."""
    scale, rms = check_hub_geometry(capture, hub_mm, glove)
    judge = np.arange(hub_mm.shape[0]) if frames is None else frames
    n = check_up_axis(capture, hub_mm, glove, judge)
    angle = float(np.degrees(np.arccos(np.clip(n[2], -1.0, 1.0))))
    return AxisCheck(scale, rms, n, angle, int(judge.size))
