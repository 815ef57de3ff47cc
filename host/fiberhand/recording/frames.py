"""Frame messages <-> numpy arrays (no I/O): the topics, their message types, and the checks.

Array layouts (host side; the proto flattens them row-major):

- wavelengths_pm, valid: (5, n_gratings, n_cores), digit order of `DIGITS`;
  a digit ``present[d] == False`` is left out of the message.
- fibers_mm: (5, n_shape_points, 3) hub frame; tunnel_start_index (5,).
- theta (28,), landmarks_mm (21, 3), world_from_hub (4, 4) homogeneous with
  last row exactly (0, 0, 0, 1) (only its top 3 rows are stored).
- markers_mm: (n_markers, 3) world frame, NaN where occluded.

Every builder raises `ValueError` on a wrong shape and every parser on a
message whose sizes or digits do not match the metadata. Cost: O(array size),
one Python float per element (protobuf repeated fields).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fiberhand.handmodel.tables import DIGITS, N_LANDMARKS, N_PARAMETERS
from fiberhand.recording._proto import pb
from fiberhand.recording.metadata import SessionMetadata

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

N_DIGITS = len(DIGITS)

TOPIC_METADATA = "/session/metadata"
TOPIC_WAVELENGTHS = "/glove/wavelengths"
TOPIC_FIBERS = "/truth/fibers"
TOPIC_POSE = "/truth/pose"
TOPIC_MARKERS = "/mocap/markers"

#: Topic -> message type. One channel per topic, protobuf encoded.
TOPICS: Mapping[str, Any] = {
    TOPIC_METADATA: pb.SessionMetadata,
    TOPIC_WAVELENGTHS: pb.WavelengthFrame,
    TOPIC_FIBERS: pb.TrueFiberShapes,
    TOPIC_POSE: pb.TruePose,
    TOPIC_MARKERS: pb.MocapMarkers,
}

_BOTTOM_ROW = np.array([0.0, 0.0, 0.0, 1.0])


def check_timestamp(t_ns: object) -> int:
    """A frame timestamp: an integer number of nanoseconds in [0, 2^64)."""
    if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer):
        raise TypeError(f"timestamps are integer nanoseconds, got {type(t_ns).__name__}")
    t = int(t_ns)
    if not 0 <= t < 2**64:
        raise ValueError(f"timestamp {t} ns is outside [0, 2^64)")
    return t


def _floats(name: str, a: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape}")
    return arr


def _bools(name: str, a: ArrayLike | None, shape: tuple[int, ...], default: bool) -> BoolArray:
    if a is None:
        return np.full(shape, default)
    arr = np.asarray(a)
    if arr.dtype != np.bool_:
        raise TypeError(f"{name} must be a bool array, got {arr.dtype}")
    if arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape}")
    return arr


def _digit_index(value: int, seen: set[int], where: str) -> int:
    d = int(value) - 1
    if not 0 <= d < N_DIGITS:
        raise ValueError(f"{where}: digit value {value} is not a digit")
    if d in seen:
        raise ValueError(f"{where}: digit {DIGITS[d]} appears twice")
    seen.add(d)
    return d


def _sized(name: str, values: Any, n: int, where: str) -> FloatArray:
    arr = np.array(values, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{where}: {name} has {arr.size} values, expected {n}")
    return arr


# ------------------------------------------------------------------ wavelengths


def wavelength_frame(
    meta: SessionMetadata, t_ns: int, wavelengths_pm: ArrayLike, valid: ArrayLike,
    present: ArrayLike | None = None,
) -> pb.WavelengthFrame:
    shape = (N_DIGITS, meta.n_gratings, meta.n_cores)
    wl = _floats("wavelengths_pm", wavelengths_pm, shape)
    ok = _bools("valid", valid, shape, True)
    have = _bools("present", present, (N_DIGITS,), True)
    msg = pb.WavelengthFrame(timestamp_ns=check_timestamp(t_ns))
    for d in np.flatnonzero(have):
        msg.fibers.add(
            digit=int(d) + 1,
            wavelength_pm=wl[d].ravel().tolist(),
            valid=ok[d].ravel().tolist(),
        )
    return msg


def parse_wavelength_frame(
    meta: SessionMetadata, msg: pb.WavelengthFrame
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """(wavelengths_pm, valid, present); an absent digit is NaN / False / False."""
    g, c = meta.n_gratings, meta.n_cores
    wl = np.full((N_DIGITS, g, c), np.nan)
    ok = np.zeros((N_DIGITS, g, c), dtype=bool)
    present = np.zeros(N_DIGITS, dtype=bool)
    seen: set[int] = set()
    where = f"wavelength frame at {msg.timestamp_ns} ns"
    for f in msg.fibers:
        d = _digit_index(f.digit, seen, where)
        wl[d] = _sized("wavelength_pm", f.wavelength_pm, g * c, where).reshape(g, c)
        v = np.array(f.valid, dtype=bool)
        if v.shape != (g * c,):
            raise ValueError(f"{where}: valid has {v.size} values, expected {g * c}")
        ok[d] = v.reshape(g, c)
        present[d] = True
    return wl, ok, present


# ------------------------------------------------------------------ true fibers


def true_fiber_shapes(
    meta: SessionMetadata, t_ns: int, fibers_mm: ArrayLike, tunnel_start_index: ArrayLike,
    present: ArrayLike | None = None,
) -> pb.TrueFiberShapes:
    pts = _floats("fibers_mm", fibers_mm, (N_DIGITS, meta.n_shape_points, 3))
    start = _floats("tunnel_start_index", tunnel_start_index, (N_DIGITS,))
    have = _bools("present", present, (N_DIGITS,), True)
    msg = pb.TrueFiberShapes(timestamp_ns=check_timestamp(t_ns))
    for d in np.flatnonzero(have):
        msg.fibers.add(
            digit=int(d) + 1,
            points_mm=pts[d].ravel().tolist(),
            tunnel_start_index=float(start[d]),
        )
    return msg


def parse_true_fiber_shapes(
    meta: SessionMetadata, msg: pb.TrueFiberShapes
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """(fibers_mm, tunnel_start_index, present); an absent digit is NaN / NaN / False."""
    n = meta.n_shape_points
    pts = np.full((N_DIGITS, n, 3), np.nan)
    start = np.full(N_DIGITS, np.nan)
    present = np.zeros(N_DIGITS, dtype=bool)
    seen: set[int] = set()
    where = f"true fiber shapes at {msg.timestamp_ns} ns"
    for f in msg.fibers:
        d = _digit_index(f.digit, seen, where)
        pts[d] = _sized("points_mm", f.points_mm, 3 * n, where).reshape(n, 3)
        start[d] = f.tunnel_start_index
        present[d] = True
    return pts, start, present


# ------------------------------------------------------------------ true pose


def true_pose(
    t_ns: int, theta: ArrayLike, landmarks_mm: ArrayLike, world_from_hub: ArrayLike
) -> pb.TruePose:
    th = _floats("theta", theta, (N_PARAMETERS,))
    lm = _floats("landmarks_mm", landmarks_mm, (N_LANDMARKS, 3))
    w = _floats("world_from_hub", world_from_hub, (4, 4))
    if not np.array_equal(w[3], _BOTTOM_ROW):
        raise ValueError(f"world_from_hub's last row must be exactly (0, 0, 0, 1), got {w[3]}")
    return pb.TruePose(
        timestamp_ns=check_timestamp(t_ns),
        theta=th.tolist(),
        landmarks_mm=lm.ravel().tolist(),
        world_from_hub=pb.RigidTransform(
            rotation=w[:3, :3].ravel().tolist(), translation_mm=w[:3, 3].tolist()
        ),
    )


def parse_true_pose(msg: pb.TruePose) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(theta, landmarks_mm, world_from_hub)."""
    where = f"true pose at {msg.timestamp_ns} ns"
    theta = _sized("theta", msg.theta, N_PARAMETERS, where)
    lm = _sized("landmarks_mm", msg.landmarks_mm, 3 * N_LANDMARKS, where).reshape(N_LANDMARKS, 3)
    w = np.eye(4)
    w[:3, :3] = _sized("world_from_hub.rotation", msg.world_from_hub.rotation, 9, where).reshape(
        3, 3
    )
    w[:3, 3] = _sized("world_from_hub.translation_mm", msg.world_from_hub.translation_mm, 3, where)
    return theta, lm, w


# ------------------------------------------------------------------ mocap


def mocap_markers(
    meta: SessionMetadata, t_ns: int, markers_mm: ArrayLike, occluded: ArrayLike | None = None
) -> pb.MocapMarkers:
    """A mocap frame; a marker is occluded where flagged or where any coordinate is NaN."""
    pos = _floats("markers_mm", markers_mm, (meta.n_markers, 3)).copy()
    occ = _bools("occluded", occluded, (meta.n_markers,), False) | np.isnan(pos).any(axis=1)
    pos[occ] = np.nan
    return pb.MocapMarkers(
        timestamp_ns=check_timestamp(t_ns), positions_mm=pos.ravel().tolist(), occluded=occ.tolist()
    )


def parse_mocap_markers(meta: SessionMetadata, msg: pb.MocapMarkers) -> FloatArray:
    """(n_markers, 3) positions, NaN where occluded."""
    m = meta.n_markers
    where = f"mocap frame at {msg.timestamp_ns} ns"
    pos = _sized("positions_mm", msg.positions_mm, 3 * m, where).reshape(m, 3)
    occ = np.array(msg.occluded, dtype=bool)
    if occ.shape != (m,):
        raise ValueError(f"{where}: occluded has {occ.size} flags, expected {m}")
    pos[occ] = np.nan
    return pos
