"""The station's two jobs: factory calibration from one session, and its transfer to another.

`prepare_session` (ingest; decisions only, the kernels are elsewhere):

1. the glove recording (MCAP: only its wavelength frames are used) and the
   capture (`read_capture`: C3D or Motive CSV, lab frame), the capture's
   labels through the marker set (`MarkerSet.select`), the hub geometry
   (`check_hub_geometry`: units, handedness);
2. registration of every glove frame on the glove's nominal tunnels
   (`register_session` with the station's ``method``: "fiberhand", ours, by
   default, or "paper", Algorithm 1; every later condition uses the same),
   for the clock and the "before" figures;
3. the clock (`estimate_offset`: fiber bend vs loop-marker angle, shared
   or cross-correlated) and the markers on the glove's timestamps;
4. the range-of-motion frames (`select_range_of_motion`) and the up axis
   judged on them (`check_up_axis`);
5. the wearer's skeleton calibrated from those frames' markers
   (`session_skeleton`), and the mocap reference of those frames fitted with
   it (`session_reference`); the glove's IK keeps the scaled model.

`factory_calibration`: base condition (nominal tunnels, as stored on the
device) -> `estimate_tunnel_alignment` from every `ALIGNMENT_STRIDE`-th
frame -> per-tunnel limits (a tunnel whose correction exceeds them keeps
its CAD shape, as in the demo) and each tunnel's uncertainty
(`alignment_uncertainty_mm`) -> aligned condition (re-registered on the
aligned tables) -> Table I/II -> pass/fail against `StationLimits` (a
calibration that applies no correction, or whose estimate is
ill-conditioned, fails whatever its figures: `alignment_checks`) -> the
`CalibrationRecord` (the record only when it passes, else the rejected
one). `write_factory_outputs` then writes CALIB.pb (atomically, only on a
pass; a rejected record only where asked, never there) and appends the
station log.

`transfer_calibration`: the same ingest on another session; the session's
own alignment and the calibration's tunnels, each re-registered and
scored; the F.MKPE difference between them.

Every figure is over the range-of-motion frames with a mocap reference; the
tables hold the RoM column (the station has no manipulation phase).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tempfile
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from fiberhand.alignment import AlignmentFrame, TunnelAlignment, estimate_tunnel_alignment
from fiberhand.device.calibration import Provenance, calibration_record
from fiberhand.evaluation import (
    MARKER_SET,
    EvaluationTable,
    SessionReference,
    SessionScores,
    apply_rigid,
    hub_alignment,
    score_session,
    session_reference,
)
from fiberhand.evaluation.session import SkeletonError, session_skeleton
from fiberhand.evaluation.skeleton import SkeletonCalibration
from fiberhand.glove import DIGITS, Glove, HubPlacement, load_glove
from fiberhand.handmodel import HandShape, scale_hand
from fiberhand.ik.residuals import nearest_on_polylines
from fiberhand.recording import Session, read_session
from fiberhand.reference import calibrate_placement, register_session, solve_session
from fiberhand.reference.session import METHODS, RegisteredSession, RegistrationMethod
from fiberhand.registration import TunnelTable, build_tunnel_tables
from fiberhand.station.capture import (
    AxisCheck,
    Capture,
    check_hub_geometry,
    check_up_axis,
    read_capture,
)
from fiberhand.station.markerset import load_marker_set
from fiberhand.station.phase import PhaseSelection, check_phase_metadata, select_range_of_motion
from fiberhand.station.timesync import (
    SyncMode,
    TimeSync,
    estimate_offset,
    glove_bend,
    mocap_bend,
    resample_markers,
)

FloatArray = NDArray[np.float64]
#: progress(stage label, done, total)
Progress = Callable[[str, int, int], None]
PHASE = "range_of_motion"
#: Every k-th range-of-motion frame enters the alignment (consecutive frames at 60 Hz add
#: little; 1 in 4 keeps about 400 frames of a range-of-motion session).
ALIGNMENT_STRIDE = 4
_DISTAL = [list(MARKER_SET).index(f"{d}_distal") for d in DIGITS]
_INTERMEDIATE = [list(MARKER_SET).index(f"{d}_intermediate") for d in DIGITS]
#: The thumb has no proximal loop: its metacarpal marker stands in (time alignment only).
_PROXIMAL = [list(MARKER_SET).index("thumb_metacarpal" if d == "thumb" else f"{d}_proximal")
             for d in DIGITS]


class StationError(ValueError):
    """Input the station cannot calibrate from; nothing is written."""


@dataclass(frozen=True)
class StationLimits:
    """What a station accepts. Tunnel limits decide per tunnel whether its correction is
    applied; the others decide whether the calibration passes."""

    tunnel_rotation_deg: float = 3.0
    tunnel_displacement_mm: float = 3.0  # largest move of the tunnel's points
    max_rejected_tunnels: int = 5  # tunnels beyond the tunnel limits (kept at CAD)
    max_fmkpe_mm: float = 30.0  # F.MKPE after alignment
    max_fiber_to_marker_mm: float = 20.0  # fiber-to-marker after alignment
    max_fmkpe_increase_mm: float = 0.5  # after minus before
    min_scored_frames: int = 30
    #: a tunnel's estimate whose 1-sigma uncertainty at its points exceeds this is
    #: ill-conditioned (`alignment_uncertainty_mm`), and the calibration fails
    max_alignment_sigma_mm: float = 1.0

    @classmethod
    def parse(cls, items: Sequence[str]) -> StationLimits:
        """From ``NAME=VALUE`` strings; `StationError` names a bad one."""
        names = {f.name: f for f in dataclasses.fields(cls)}
        values: dict[str, Any] = {}
        for item in items:
            name, sep, text = item.partition("=")
            if not sep or name not in names:
                raise StationError(f"limit {item!r}: expected NAME=VALUE with NAME one of "
                                   f"{', '.join(names)}")
            try:
                value = int(text) if names[name].type in (int, "int") else float(text)
            except ValueError:
                raise StationError(f"limit {name}: {text!r} is not a number") from None
            if not math.isfinite(value) or value < 0:
                raise StationError(f"limit {name}: must be a finite number >= 0, got {text}")
            values[name] = value
        return cls(**values)


@dataclass(frozen=True)
class StationInput:
    """A session ready to score: what `prepare_session` found."""

    glove_path: Path
    capture: Capture
    session: Session  # markers replaced by the capture's, on glove timestamps, RoM only
    glove: Glove
    shape: HandShape
    sync: TimeSync
    rom: PhaseSelection
    axes: AxisCheck
    reference: SessionReference
    rom_mask: NDArray[np.bool_]  # (T,) on the session's time axis: RoM glove frames
    marker_set: str
    #: how stage 1 registers every condition of this session (`register_session`)
    method: RegistrationMethod = "fiberhand"
    #: the wearer's skeleton from the RoM markers: the reference's hand (``shape``,
    #: the scaled model, is the glove's)
    skeleton: SkeletonCalibration | None = field(repr=False, default=None)
    nominal_tables: dict[str, TunnelTable] = field(repr=False, default_factory=dict)
    #: every glove frame registered on ``nominal_tables`` with ``method`` (the clock's input)
    nominal: RegisteredSession | None = field(repr=False, default=None)

    def describe(self) -> dict[str, Any]:
        return {"glove": str(self.glove_path), "mocap": str(self.capture.path),
                "method": self.method,
                "mocap_format": self.capture.format, "up_axis": self.capture.up,
                "marker_set": self.marker_set, "time_sync": self.sync.as_dict(),
                "range_of_motion": self.rom.as_dict(), "axes": self.axes.as_dict(),
                "capture_notes": list(self.capture.notes),
                "reference_frames": int(self.reference.t_ns.size),
                "skeleton": _skeleton_description(self.skeleton)}


def _skeleton_description(cal: SkeletonCalibration | None) -> dict[str, Any] | None:
    if cal is None:
        return None
    return {"status": cal.status, "rms_mm": cal.rms_mm, "evaluations": cal.evaluations,
            "frames_per_digit": dict(zip(DIGITS, cal.digit_frames.tolist(), strict=True)),
            "lengths_mm": cal.lengths_mm(),
            "change_from_model_mm": {k: float(v) for k, v in zip(
                cal.lengths_mm(), cal.delta_mm, strict=True)},
            "uncalibrated": [k for k, c in zip(cal.lengths_mm(), cal.calibrated, strict=True)
                             if not c]}


@dataclass(frozen=True)
class ConditionRun:
    """One set of tunnel tables over the RoM frames: registered, posed, scored."""

    registered: RegisteredSession
    placement: HubPlacement
    scores: SessionScores

    def mean(self, name: str) -> float:
        v = getattr(self.scores, name)
        return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def _ticker(progress: Progress | None, label: str, total: int) -> Callable[[int], None] | None:
    if progress is None:
        return None
    return lambda done: progress(label, done, total)


def as_stored(tables: Mapping[str, TunnelTable]) -> dict[str, TunnelTable]:
    """The tables as the device gets them (quantised FHTT bytes and back)."""
    return {d: TunnelTable.from_bytes(t.to_bytes()) for d, t in tables.items()}


def prepare_session(glove_path: str | os.PathLike[str], capture_path: str | os.PathLike[str], *,
                    marker_set: str | os.PathLike[str] | None = None, up: str | None = None,
                    sync: SyncMode = "auto", multiplier: int = 3,
                    method: RegistrationMethod = "fiberhand",
                    progress: Progress | None = None) -> StationInput:
    """Ingest one session (module docstring, steps 1-5); ``method`` registers the clock's
    frames and every later condition. Raises `StationError` and the readers' format
    errors (all ValueError) with messages naming the file."""
    if method not in METHODS:
        raise StationError(f"registration method {method!r}: expected one of "
                           f"{', '.join(METHODS)}")
    gpath = Path(glove_path)
    if not gpath.is_file():
        raise FileNotFoundError(f"{gpath}: no such glove recording")
    session = read_session(gpath)
    meta = session.metadata
    glove = load_glove(handedness=meta.handedness)
    if meta.glove_checksum and meta.glove_checksum != glove.checksum:
        raise StationError(f"{gpath.name} was recorded with glove description "
                           f"{meta.glove_description_version} ({meta.glove_checksum[:12]}), "
                           f"not the station's {glove.version} ({glove.checksum[:12]})")
    g_frames = np.flatnonzero(session.has_wavelengths)
    if g_frames.size < 2:
        raise StationError(f"{gpath.name}: no glove wavelength frames")
    capture = read_capture(capture_path, up)
    mset = load_marker_set(marker_set, glove)
    hand, hub = mset.select(capture.names, capture.markers_mm, capture.path.name)
    scale, rms = check_hub_geometry(capture, hub, glove)
    check_phase_metadata(meta.phase, gpath.name)  # before the slow part

    tables = as_stored(build_tunnel_tables(glove, multiplier))
    full = register_session(session, glove.fiber, tables, method=method,
                            progress=_ticker(progress, f"register (nominal tunnels, {method} "
                                             "method)", g_frames.size))
    rate = meta.rate_hz
    ts = estimate_offset(glove_bend(full.t_ns, full.fibers_mm, full.ok, rate,
                                    glove.fiber.spacing_mm),
                         mocap_bend(capture.t_ns, hand[:, _DISTAL], hand[:, _INTERMEDIATE],
                                    hand[:, _PROXIMAL], rate), rate, sync)
    t_g = session.t_ns[g_frames]
    hand_g = resample_markers(capture.t_ns, hand, t_g, ts.offset_ns)
    hub_g = resample_markers(capture.t_ns, hub, t_g, ts.offset_ns)

    distal_hub = np.full((t_g.size, len(DIGITS), 3), np.nan)
    for g in range(t_g.size):
        al = hub_alignment(glove.hub.markers_mm, hub_g[g])
        if al is not None:
            distal_hub[g] = apply_rigid(al.rotation, al.translation_mm, hand_g[g, _DISTAL])
    with warnings.catch_warnings():  # frames without a hub marker: "mean of empty slice"
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmean(hub_g, axis=1)
    rom = select_range_of_motion(meta.phase, t_g / 1e9, centre, distal_hub, gpath.name)
    normal = check_up_axis(capture, hub_g, glove, rom.frames)
    axes = AxisCheck(scale, rms, normal,
                     float(np.degrees(np.arccos(np.clip(normal[2], -1.0, 1.0)))),
                     int(rom.frames.size))

    rom_mask = np.zeros(session.n_frames, dtype=bool)
    rom_mask[g_frames[rom.frames]] = True
    markers = np.full((session.n_frames, len(MARKER_SET) + hub.shape[1], 3), np.nan)
    markers[g_frames] = np.concatenate([hand_g, hub_g], axis=1)
    seen = rom_mask & np.any(np.all(np.isfinite(markers), axis=2), axis=1)
    names = (*MARKER_SET, *glove.hub.marker_names)
    station_session = dataclasses.replace(
        session, metadata=dataclasses.replace(meta, marker_names=names),
        markers_mm=markers, has_markers=seen)
    shape = scale_hand(meta.hand_length_mm, meta.hand_breadth_mm)
    if not seen.any():
        raise StationError(f"{capture.path.name}: no range-of-motion frame has markers on the "
                           "glove's clock")
    if progress is not None:
        progress("skeleton (bundle adjustment on the RoM markers)", 0, 1)
    try:
        skeleton = session_skeleton(station_session, glove, shape)
    except SkeletonError as exc:
        raise StationError(f"{capture.path.name}: cannot calibrate the wearer's skeleton: "
                           f"{exc}") from None
    if progress is not None:
        progress("skeleton (bundle adjustment on the RoM markers)", 1, 1)
    ref = session_reference(station_session, glove, skeleton.shape,
                            progress=_ticker(progress, "mocap reference (marker fit)",
                                             int(seen.sum())))
    return StationInput(gpath, capture, station_session, glove, shape, ts, rom, axes, ref,
                        rom_mask, mset.path.name, method, skeleton, tables, full)


def condition_run(session: Session, glove: Glove, shape: HandShape,
                  tables: Mapping[str, TunnelTable], reference: SessionReference, *,
                  method: RegistrationMethod = "fiberhand",
                  registered: RegisteredSession | None = None,
                  register_progress: Callable[[int], None] | None = None,
                  ik_progress: Callable[[int], None] | None = None) -> ConditionRun:
    """Register ``session``'s glove frames on ``tables`` with ``method`` (unless
    ``registered`` already holds them), self-calibrate the hub seat, solve, score against
    ``reference``."""
    reg = registered or register_session(session, glove.fiber, tables, method=method,
                                         progress=register_progress)
    placement = calibrate_placement(reg, shape, glove.hub.placement)
    posed = solve_session(reg, shape, placement, progress=ik_progress)
    scores = score_session(reference, reg.t_ns, reg.fibers_mm, reg.ok, posed.landmarks_mm)
    return ConditionRun(reg, placement, scores)


def run_condition(inp: StationInput, tables: Mapping[str, TunnelTable], label: str,
                  progress: Progress | None = None,
                  registered: RegisteredSession | None = None) -> ConditionRun:
    """`condition_run` over the RoM frames."""
    rom_only = dataclasses.replace(inp.session, has_wavelengths=inp.session.has_wavelengths
                                   & inp.rom_mask)
    n = int(rom_only.has_wavelengths.sum())
    return condition_run(rom_only, inp.glove, inp.shape, tables, inp.reference,
                         method=inp.method, registered=registered,
                         register_progress=_ticker(progress, f"register ({label})", n),
                         ik_progress=_ticker(progress, f"IK ({label})", n))


def base_condition(inp: StationInput, progress: Progress | None = None) -> ConditionRun:
    """The nominal tables over the RoM frames. When the RoM is every glove frame the ingest
    already registered exactly these frames on these tables, and that is reused."""
    whole = np.array_equal(inp.session.has_wavelengths & inp.rom_mask,
                           inp.session.has_wavelengths)
    return run_condition(inp, inp.nominal_tables, "base", progress,
                         registered=inp.nominal if whole else None)


def alignment_frames(registered: RegisteredSession, ref: SessionReference
                     ) -> list[AlignmentFrame]:
    """Every `ALIGNMENT_STRIDE`-th registered frame with a hub-aligned mocap reference: its
    fibers and loop markers, as `estimate_tunnel_alignment` takes them."""
    where = {int(t): j for j, t in enumerate(ref.t_ns)}
    frames = []
    for g in range(0, registered.t_ns.size, ALIGNMENT_STRIDE):
        j = where.get(int(registered.t_ns[g]))
        if j is None or ref.references[j].status == "no_alignment":
            continue
        frames.append(AlignmentFrame(fibers=registered.frame(g), markers=dict(
            zip(DIGITS, ref.references[j].on_fiber, strict=True))))
    return frames


Transform = tuple[FloatArray, FloatArray]
IDENTITY: Transform = (np.eye(3), np.zeros(3))


def tunnel_move_mm(glove: Glove, digit: str, a: Transform, b: Transform = IDENTITY) -> float:
    """Largest distance between the digit's tunnel points moved by ``a`` and by ``b``."""
    pts = glove.tunnel(digit).points_mm
    return float(np.linalg.norm(pts @ (a[0] - b[0]).T + (a[1] - b[1]), axis=1).max())


def _at_tunnel(glove: Glove, digit: str, r: FloatArray, t: FloatArray) -> tuple[float, float]:
    """(rotation deg, largest move mm of the tunnel's points) of a correction."""
    return (float(np.degrees(Rotation.from_matrix(r).magnitude())),
            tunnel_move_mm(glove, digit, (r, t)))


def judge_alignment(glove: Glove, alignment: TunnelAlignment, limits: StationLimits
                    ) -> dict[str, dict[str, Any]]:
    """Per digit: the correction found (rotation, translation, the largest move of the
    tunnel's points) and whether it is within the tunnel limits, so applied."""
    per_digit = {}
    for d, (r, t) in alignment.transforms.items():
        rot, disp = _at_tunnel(glove, d, r, t)
        per_digit[d] = {"rotation_deg": rot, "translation_mm": float(np.linalg.norm(t)),
                        "displacement_mm": disp,
                        "rotation_vector_deg": np.degrees(
                            Rotation.from_matrix(r).as_rotvec()).tolist(),
                        "translation_vector_mm": np.asarray(t, dtype=float).tolist(),
                        "applied": rot <= limits.tunnel_rotation_deg
                        and disp <= limits.tunnel_displacement_mm}
    return per_digit


#: Tukey biweight cut-off (robust standard deviations) and the robust scale's floor (mm)
#: of `alignment_uncertainty_mm`: the values the estimator weights its residuals with
#: (alignment/tunnel.py), kept here so this check does not lean on its internals.
_UNCERTAINTY_TUKEY_C = 4.685
_UNCERTAINTY_MIN_SCALE_MM = 0.5


def _hats(v: FloatArray) -> FloatArray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    h = np.zeros((*v.shape[:-1], 3, 3))
    h[..., 0, 1], h[..., 0, 2], h[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    h[..., 1, 0], h[..., 2, 0], h[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return h


def alignment_uncertainty_mm(glove: Glove, frames: Sequence[AlignmentFrame],
                             alignment: TunnelAlignment, digits: Sequence[str] = DIGITS,
                             scope: Literal["digit", "glove"] = "digit"
                             ) -> dict[str, float]:
    """Per digit: the 1-sigma uncertainty (mm) of the estimated correction at the tunnel's
    points; ``inf`` when some rigid motion moves no marker residual (singular information).

    The station's conditioning check, computed from the estimator's inputs and result
    only: at the estimate, each visible loop marker's offset from its nearest point on the
    corrected fiber, the component along the fiber projected out (the estimator's
    residual), Tukey-weighted on its robust scale; the Gauss-Newton information H of the
    six parameters (rotation about the hub origin, translation), the covariance
    s^2 H^-1 with s^2 the weighted residual variance, carried to every tunnel point (a
    point y moves by w x y + dt). Consecutive frames' errors are correlated, so this
    is a floor of the real uncertainty: large means the markers do not pin the tunnel down,
    small does not prove the correction right. Cost: one vectorised nearest-point pass over
    the pairs (about 0.2 s for 400 frames).
    """
    groups = [[d] for d in digits] if scope == "digit" else [list(digits)]
    out: dict[str, float] = {}
    for group in groups:
        r, t = alignment.transforms[group[0]]
        fibers, markers = [], []
        for fr in frames:
            for d in group:
                fiber, marks = fr.fibers.get(d), fr.markers.get(d)
                if fiber is None or marks is None:
                    continue
                for m in marks[np.all(np.isfinite(marks), axis=1)]:
                    fibers.append(fiber)
                    markers.append(m)
        for d in group:
            out[d] = math.inf  # unless the information below bounds it
        if len(markers) >= 6:
            m = np.asarray(markers)
            q, tangent, _ = nearest_on_polylines(np.asarray(fibers) @ r.T + t, m)
            proj = np.eye(3) - np.einsum("pi,pj->pij", tangent, tangent)  # zero tangent: I
            jac = np.einsum("pij,pjk->pik", proj, np.concatenate(
                [-_hats(q), np.broadcast_to(np.eye(3), (len(q), 3, 3))], axis=2))
            res = np.einsum("pij,pj->pi", proj, q - m)
            norms = np.linalg.norm(res, axis=1)
            scale = max(1.4826 * float(np.median(norms)), _UNCERTAINTY_MIN_SCALE_MM)
            u = norms / (_UNCERTAINTY_TUKEY_C * scale)
            w = np.where(u < 1.0, (1.0 - u * u) ** 2, 0.0)
            info = np.einsum("p,pki,pkj->ij", w, jac, jac)
            eig = np.linalg.eigvalsh(info)
            dof = 2.0 * float(w.sum()) - 6.0  # two residual components per marker
            if dof > 0.0 and eig[0] > 1e-12 * eig[-1]:
                cov = float(np.sum(w * norms**2)) / dof * np.linalg.inv(info)
                for d in group:
                    y = glove.tunnel(d).points_mm @ r.T + t
                    jt = np.concatenate([-_hats(y), np.broadcast_to(np.eye(3), (len(y), 3, 3))],
                                        axis=2)
                    var = np.einsum("nij,jk,nik->n", jt, cov, jt)
                    out[d] = float(np.sqrt(var.max()))
    return out


def estimate_alignment(inp: StationInput, base: ConditionRun, limits: StationLimits,
                       scope: Literal["digit", "glove"] = "digit"
                       ) -> tuple[TunnelAlignment, dict[str, Any]]:
    """The tunnel alignment from the base run, and per digit its size, its uncertainty
    (``sigma_mm``, None when unbounded: `alignment_uncertainty_mm`) and whether it applies."""
    frames = alignment_frames(base.registered, inp.reference)
    try:
        alignment = estimate_tunnel_alignment(frames, DIGITS, scope=scope)
    except ValueError as exc:
        raise StationError(f"{inp.glove_path.name}: {exc}") from None
    per_digit = judge_alignment(inp.glove, alignment, limits)
    for d, sigma in alignment_uncertainty_mm(inp.glove, frames, alignment, DIGITS,
                                             scope).items():
        per_digit[d]["sigma_mm"] = _finite(sigma)
    return alignment, {"scope": scope, "method": inp.method, "frames": len(frames),
                       "rms_before_mm": alignment.rms_before_mm,
                       "rms_after_mm": alignment.rms_after_mm, "n_pairs": alignment.n_pairs,
                       "n_rejected": alignment.n_rejected, "per_digit": per_digit}


def aligned_tables(glove: Glove, alignment: TunnelAlignment,
                   per_digit: Mapping[str, Mapping[str, Any]], multiplier: int
                   ) -> dict[str, TunnelTable]:
    """The stored tables with the applied corrections (`judge_alignment`'s verdicts)."""
    applied = {d: tr for d, tr in alignment.transforms.items() if per_digit[d]["applied"]}
    return as_stored(build_tunnel_tables(glove, multiplier, alignment=applied))


def _table(runs: Mapping[str, ConditionRun]) -> EvaluationTable:
    table = EvaluationTable()
    for condition, run in runs.items():
        s = run.scores
        for g in range(s.t_ns.size):
            table.add(condition, PHASE, s.fiber_to_marker_mm[g], s.mkpe_mm[g], s.fmkpe_mm[g],
                      s.per_finger_tip_mm[g])
    return table


def _figures(run: ConditionRun) -> dict[str, Any]:
    s = run.scores
    tips = {d: (float(np.nanmean(s.per_finger_tip_mm[:, i]))
                if np.isfinite(s.per_finger_tip_mm[:, i]).any() else None)
            for i, d in enumerate(DIGITS)}
    return {"fiber_to_marker_mm": _finite(run.mean("fiber_to_marker_mm")),
            "mkpe_mm": _finite(run.mean("mkpe_mm")), "fmkpe_mm": _finite(run.mean("fmkpe_mm")),
            "per_finger_fmkpe_mm": tips,
            "scored_frames": int(np.isfinite(s.fmkpe_mm).sum()),
            "registered_fraction": float(run.registered.ok.mean())}


def _finite(v: float) -> float | None:
    return v if np.isfinite(v) else None


@dataclass(frozen=True)
class FactoryResult:
    passed: bool
    failures: tuple[str, ...]  # the limits not met, in words
    record: bytes | None  # the CalibrationRecord; None when the calibration failed
    calibration_id: str | None  # SHA-256 hex of ``record``
    glove_id: str
    station_id: str
    summary: dict[str, Any]  # JSON-ready: inputs, sync, alignment, before/after, limits
    tables: str  # Table I and II text
    runs: Mapping[str, ConditionRun] = field(repr=False, default_factory=dict)
    #: the record a failing calibration would have written (its tables: the corrections
    #: within the tunnel limits), for inspection and the demo; never a factory's output
    rejected_record: bytes | None = field(repr=False, default=None)

    @property
    def verdict(self) -> Literal["PASS", "FAIL"]:
        return "PASS" if self.passed else "FAIL"

    @property
    def reason(self) -> str:
        """The verdict's one line (`verdict_reason`)."""
        return str(self.summary["reason"])


def verdict_reason(failures: Sequence[str], per_digit: Mapping[str, Mapping[str, Any]]) -> str:
    """One line: the limits not met, or what was applied when every limit is met."""
    if failures:
        return "; ".join(failures)
    applied = [d for d, v in per_digit.items() if v["applied"]]
    return (f"{len(applied)} of {len(per_digit)} tunnel corrections applied "
            f"({', '.join(applied)}), every limit met")


def alignment_checks(per_digit: Mapping[str, Mapping[str, Any]], lim: StationLimits
                     ) -> list[tuple[bool, str]]:
    """The alignment's own checks: (ok, the failure in words). A calibration applying no
    correction changes nothing, and an ill-conditioned estimate is not one to trust, so
    neither passes, whatever its figures."""
    rejected = [d for d, v in per_digit.items() if not v["applied"]]
    checks = [
        (len(rejected) < len(per_digit),
         f"no tunnel correction applied: all {len(per_digit)} beyond the tunnel limits "
         f"({lim.tunnel_rotation_deg:g} deg, {lim.tunnel_displacement_mm:g} mm)"),
        (len(rejected) <= lim.max_rejected_tunnels,
         f"{len(rejected)} tunnels beyond the tunnel limits ({', '.join(rejected)}) > "
         f"max_rejected_tunnels {lim.max_rejected_tunnels}"),
    ]
    loose = {d: v.get("sigma_mm") for d, v in per_digit.items()
             if v.get("sigma_mm") is None or v["sigma_mm"] > lim.max_alignment_sigma_mm}
    if loose:
        said = ", ".join(f"{d} {'unbounded' if v is None else f'{v:.2f} mm'}"
                         for d, v in loose.items())
        checks.append((False, f"ill-conditioned tunnel alignment ({said} 1-sigma at the "
                              f"tunnel) > max_alignment_sigma_mm "
                              f"{lim.max_alignment_sigma_mm:g} mm"))
    return checks


def factory_calibration(glove_path: str | os.PathLike[str],
                        capture_path: str | os.PathLike[str], *, glove_id: str,
                        station_id: str = "", marker_set: str | os.PathLike[str] | None = None,
                        up: str | None = None, sync: SyncMode = "auto",
                        limits: StationLimits | None = None, multiplier: int = 3,
                        scope: Literal["digit", "glove"] = "digit",
                        method: RegistrationMethod = "fiberhand",
                        progress: Progress | None = None) -> FactoryResult:
    """The factory calibration of one glove from one session (module docstring), every
    condition registered with ``method``. No I/O beyond reading the inputs;
    `write_factory_outputs` writes. Raises `StationError` (and the readers' errors) on bad
    input; a calibration that fails its limits is a result."""
    lim = limits or StationLimits()
    from fiberhand.device.calibration import glove_id_bytes

    glove_id_bytes(glove_id)  # a bad id fails before the work
    started = time.perf_counter()
    inp = prepare_session(glove_path, capture_path, marker_set=marker_set, up=up, sync=sync,
                          multiplier=multiplier, method=method, progress=progress)
    base = base_condition(inp, progress)
    alignment, align_summary = estimate_alignment(inp, base, lim, scope)
    tables = aligned_tables(inp.glove, alignment, align_summary["per_digit"], multiplier)
    aligned = run_condition(inp, tables, "aligned", progress)
    runs = {"base": base, "aligned": aligned}
    before, after = _figures(base), _figures(aligned)

    checks = [
        *alignment_checks(align_summary["per_digit"], lim),
        (after["scored_frames"] >= lim.min_scored_frames,
         f"{after['scored_frames']} scored frames < min_scored_frames {lim.min_scored_frames}"),
    ]
    for key, name in (("fmkpe_mm", "max_fmkpe_mm"),
                      ("fiber_to_marker_mm", "max_fiber_to_marker_mm")):
        value = after[key]
        checks.append((value is not None and value <= getattr(lim, name),
                       f"{key} after alignment {_fmt(value)} mm > {name} "
                       f"{getattr(lim, name):g} mm"))
    if before["fmkpe_mm"] is not None and after["fmkpe_mm"] is not None:
        rise = after["fmkpe_mm"] - before["fmkpe_mm"]
        checks.append((rise <= lim.max_fmkpe_increase_mm,
                       f"F.MKPE rose by {rise:.2f} mm > max_fmkpe_increase_mm "
                       f"{lim.max_fmkpe_increase_mm:g} mm"))
    failures = [text for ok, text in checks if not ok]
    passed = not failures

    applied = [v for v in align_summary["per_digit"].values() if v["applied"]]
    provenance = Provenance(
        source=inp.capture.path.name,
        rotation_deg=max((v["rotation_deg"] for v in applied), default=0.0),
        translation_mm=max((v["displacement_mm"] for v in applied), default=0.0),
        unix_time_s=int(time.time()), station_id=station_id)
    meta = inp.session.metadata
    made = calibration_record(glove_id, tables, inp.shape, aligned.placement,
                              meta.hand_length_mm, meta.hand_breadth_mm,
                              handedness=meta.handedness, provenance=provenance)
    record, rejected_record = (made, None) if passed else (None, made)
    table = _table(runs)
    calibration_id = None if record is None else hashlib.sha256(record).hexdigest()
    summary: dict[str, Any] = {
        "kind": "factory", "glove_id": glove_id, "station_id": station_id, "method": method,
        "inputs": inp.describe(), "alignment": align_summary,
        "provenance": dataclasses.asdict(provenance),
        "before": before, "after": after, "limits": dataclasses.asdict(lim),
        "passed": passed, "verdict": "PASS" if passed else "FAIL",
        "reason": verdict_reason(failures, align_summary["per_digit"]), "failures": failures,
        "calibration_id": calibration_id,
        "rejected_calibration_id": (None if rejected_record is None
                                    else hashlib.sha256(rejected_record).hexdigest()),
        "table": table.to_dict(), "seconds": time.perf_counter() - started,
    }
    return FactoryResult(passed, tuple(failures), record, calibration_id, glove_id,
                         station_id, summary, table.render(), runs, rejected_record)


def _fmt(v: float | None) -> str:
    return "undefined" if v is None else f"{v:.2f}"


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` under a temporary name, then rename (no partial file)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def log_entry(summary: Mapping[str, Any]) -> dict[str, Any]:
    """One station-log line: who, what, the verdict and the figures."""
    keep = ("kind", "glove_id", "station_id", "method", "calibration_id", "passed", "verdict",
            "reason", "failures", "before", "after", "transferred", "difference_fmkpe_mm",
            "calibration_source")
    entry: dict[str, Any] = {"time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    entry.update({k: summary[k] for k in keep if k in summary})
    inputs = summary.get("inputs", {})
    entry["glove_file"] = inputs.get("glove")
    entry["mocap_file"] = inputs.get("mocap")
    entry["time_offset_ms"] = inputs.get("time_sync", {}).get("offset_ms")
    if "alignment" in summary:
        keys = ("rotation_deg", "translation_mm", "displacement_mm", "sigma_mm", "applied")
        entry["alignment"] = {d: {k: v[k] for k in keys}
                              for d, v in summary["alignment"]["per_digit"].items()}
    return entry


def append_log(log: Path, summary: Mapping[str, Any]) -> None:
    """Append one JSON line to the station log (created if absent)."""
    line = json.dumps(log_entry(summary), allow_nan=False, sort_keys=True) + "\n"
    with log.open("a", encoding="utf-8") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


def write_factory_outputs(result: FactoryResult, out: str | os.PathLike[str],
                          log: str | os.PathLike[str],
                          rejected_out: str | os.PathLike[str] | None = None) -> None:
    """CALIB.pb (only if the calibration passed), the station-log line (always) and, when
    it failed and ``rejected_out`` is given, the rejected record there (never at ``out``)."""
    out_p = Path(out)
    if result.passed:
        assert result.record is not None
        write_atomic(out_p, result.record)
    elif rejected_out is not None and result.rejected_record is not None:
        write_atomic(Path(rejected_out), result.rejected_record)
    append_log(Path(log), result.summary)


# ---------------------------------------------------------------- transfer


def read_calibration_tables(record: bytes, source: str = "the calibration"
                            ) -> tuple[dict[str, TunnelTable], dict[str, Any]]:
    """The five tunnel tables of a CalibrationRecord and its identity fields."""
    from fiberhand.device.calibration import parse_calibration_record
    from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb

    try:
        rec = parse_calibration_record(record)
    except ValueError as exc:
        raise StationError(f"{source}: {exc}") from None
    tables: dict[str, TunnelTable] = {}
    for t in rec.tables:
        if not 0 <= t.digit < len(DIGITS):
            raise StationError(f"{source}: tunnel table for digit {t.digit}")
        try:
            tables[DIGITS[t.digit]] = TunnelTable.from_bytes(t.fhtt)
        except ValueError as exc:
            raise StationError(f"{source}: {DIGITS[t.digit]} table: {exc}") from None
    if sorted(tables) != sorted(DIGITS):
        raise StationError(f"{source}: tables for {sorted(tables)}, need all five digits")
    info = {"glove_id": rec.glove_id.rstrip(b"\x00").decode(errors="replace"),
            "handedness": "left" if rec.handedness == pb.HANDEDNESS_LEFT else "right",
            "source": rec.alignment.source, "station_id": rec.alignment.station_id,
            "calibration_id": hashlib.sha256(record).hexdigest()}
    return tables, info


@dataclass(frozen=True)
class PairedDifference:
    """``a - b`` per frame over the frames where both are finite (the same frames scored
    under two alignments); NaN means when there is none."""

    frames: int
    mean_mm: float
    mean_abs_mm: float
    a_mean_mm: float
    b_mean_mm: float

    @classmethod
    def of(cls, a: FloatArray, b: FloatArray) -> PairedDifference:
        both = np.isfinite(a) & np.isfinite(b)
        if not both.any():
            nan = float("nan")
            return cls(0, nan, nan, nan, nan)
        d = a[both] - b[both]
        return cls(int(both.sum()), float(d.mean()), float(np.abs(d).mean()),
                   float(a[both].mean()), float(b[both].mean()))


@dataclass(frozen=True)
class TransferResult:
    difference_fmkpe_mm: float  # transferred minus own alignment, RoM mean
    summary: dict[str, Any]
    tables: str
    runs: Mapping[str, ConditionRun] = field(repr=False, default_factory=dict)


def transfer_calibration(calibration: bytes, glove_path: str | os.PathLike[str],
                         capture_path: str | os.PathLike[str], *,
                         marker_set: str | os.PathLike[str] | None = None,
                         up: str | None = None, sync: SyncMode = "auto",
                         limits: StationLimits | None = None, multiplier: int = 3,
                         scope: Literal["digit", "glove"] = "digit",
                         calibration_source: str = "the calibration",
                         method: RegistrationMethod = "fiberhand",
                         progress: Progress | None = None) -> TransferResult:
    """Score ``calibration``'s tunnels on another session against that session's own
    alignment (module docstring), registered with ``method``. Raises `StationError` on bad
    input."""
    lim = limits or StationLimits()
    started = time.perf_counter()
    transferred_tables, info = read_calibration_tables(calibration, calibration_source)
    inp = prepare_session(glove_path, capture_path, marker_set=marker_set, up=up, sync=sync,
                          multiplier=multiplier, method=method, progress=progress)
    if info["handedness"] != inp.glove.handedness:
        raise StationError(f"{calibration_source} is for a {info['handedness']} glove; "
                           f"{inp.glove_path.name} is a {inp.glove.handedness} glove")
    base = base_condition(inp, progress)
    alignment, align_summary = estimate_alignment(inp, base, lim, scope)
    own_tables = aligned_tables(inp.glove, alignment, align_summary["per_digit"], multiplier)
    own = run_condition(inp, own_tables, "own alignment", progress)
    moved = run_condition(inp, transferred_tables, "transferred", progress)
    runs = {"base": base, "aligned": own, "transferred": moved}
    paired = PairedDifference.of(moved.scores.fmkpe_mm, own.scores.fmkpe_mm)
    if paired.frames == 0:
        raise StationError(f"{inp.glove_path.name}: no frame scored under both alignments")
    table = _table(runs)
    summary = {
        "kind": "transfer", "method": method, "calibration_source": calibration_source,
        "calibration": info,
        "glove_id": info["glove_id"], "calibration_id": info["calibration_id"],
        "inputs": inp.describe(), "alignment": align_summary,
        "before": _figures(base), "after": _figures(own), "transferred": _figures(moved),
        "difference_fmkpe_mm": paired.mean_mm,
        "abs_difference_fmkpe_mm": paired.mean_abs_mm,
        "paired_frames": paired.frames,
        "table": table.to_dict(), "seconds": time.perf_counter() - started,
    }
    return TransferResult(paired.mean_mm, summary, table.render(), runs)
