"""The simulated glove and interrogator: error sources, each with a default, a reason and a switch.

Three lifetimes, as on a real glove:

- the glove (`GloveInstance`, fixed by the glove's serial seed): the true
  tunnels deviate from the CAD description (what factory tunnel alignment
  corrects) and each fiber's cores sit slightly off their nominal geometry;
- the session (`SessionState`, one per don): the hub sits on the hand a
  little differently after every doff/don, and the fiber rests off-centre in
  each fabric loop;
- the frame (`Interrogator.read`): wavelength noise, common-mode temperature
  drift, and peaks that merge with a neighbour at tight bends (or leave the
  source spectrum), which the interrogator reports as lost.

Bending strain per core comes from the true fiber curve through the same
forward model the reference inverts (`fiberhand.shape.wavelengths_from_curve`),
with the glove's *true* core geometry.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from fiberhand.glove import DIGITS, FiberSpec, Glove, HubPlacement, TunnelSpec
from fiberhand.handmodel import LOCATOR_INDEX, HandPose
from fiberhand.shape.curvature import wavelengths_from_curvature
from fiberhand.shape.forward import grating_curvature_from_curve
from fiberhand.simulator.subjects import BONE_SD_FRACTION

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class ErrorSource:
    """One error source: on or off, its magnitude (1 sigma unless stated) and why that value."""

    enabled: bool
    magnitude: float
    unit: str
    reason: str


DEFAULT_ERROR_SOURCES: Mapping[str, ErrorSource] = {
    "bone_spread": ErrorSource(
        True, BONE_SD_FRACTION, "fraction of each bone's length, 1 sigma",
        "the subject's true bones against the hand model scaled from the measured hand "
        "length and breadth (`subjects.BONE_SD_FRACTION`: Buryanov & Kotiuk's between-person "
        "spread less what hand length explains); the model mismatch the paper names"),
    "tunnel_bias_deg": ErrorSource(
        True, 0.8, "deg RMS per axis",
        "tunnel rotation about its centroid. A 1 mm bore around the 0.4 mm tube leaves 0.3 mm "
        "of play at each end, i.e. about 0.3-0.9 deg over tunnels of 40-110 mm, plus print "
        "warping; same for every subject and session of one glove"),
    "tunnel_bias_mm": ErrorSource(
        True, 0.3, "mm RMS per axis",
        "tunnel translation: bore play (0.3 mm) and SLA/FDM dimensional tolerance (0.1-0.3 mm)"),
    "core_offset_um": ErrorSource(
        True, 0.5, "um RMS",
        "outer-core distance from the axis; multicore fibre drawing tolerance is about "
        "+-1 um on a 35 um pitch"),
    "core_angle_deg": ErrorSource(
        True, 0.5, "deg RMS per core",
        "angular position of each outer core; drawing and preform tolerance"),
    "hub_placement_deg": ErrorSource(
        True, 2.0, "deg RMS about the dorsal normal (half that for tilt)",
        "the hub's seat on the dorsum after a doff/don; a glued hub on knit fabric turns by "
        "a few degrees in the skin's plane, and rocks less on the curved dorsum (the paper "
        "self-calibrates it per session)"),
    "hub_placement_mm": ErrorSource(
        True, 2.0, "mm RMS in the dorsum's plane (a quarter of it along the normal)",
        "the hub's seat on the dorsum after a doff/don: the fabric slides over the skin, "
        "but the hub rests on it and only compresses the tissue under it by about 0.5 mm"),
    "loop_shift_mm": ErrorSource(
        True, 0.7, "mm RMS, lateral",
        "the 0.4 mm tube in a fabric loop about 2 mm wide sits off-centre; set at each don"),
    "wavelength_noise_pm": ErrorSource(
        True, 2.0, "pm RMS per peak",
        "interrogator peak-detection noise; 1-5 pm RMS is typical of FBG interrogators"),
    "temperature_drift_k": ErrorSource(
        True, 1.0, "K RMS, slow random walk",
        "skin-to-room temperature change along the glove over a session; common to all cores"),
    "peak_loss": ErrorSource(
        True, 300.0, "pm, peak resolution",
        "the interrogator tracks each peak from frame to frame, so a peak may leave its "
        "nominal 3 nm slot; two peaks of one core closer than this (FBG bandwidth about "
        "0.2 nm) merge and both are reported lost, as is a peak beyond the source spectrum "
        "(one slot past the first and last nominal wavelength). The paper names this peak "
        "merging at tight bend radii"),
    "frame_gaps": ErrorSource(
        True, 6.0, "gaps per minute",
        "the glove stream drops runs of 2-30 frames (USB/radio hiccups, buffer overruns); "
        "registration and IK must restart after them"),
    "marker_noise_mm": ErrorSource(
        True, 0.15, "mm RMS per axis",
        "mocap marker jitter; OptiTrack Prime-class systems quote about 0.2 mm 3D accuracy "
        "in a calibrated volume"),
    "loop_marker_motion": ErrorSource(
        True, 1.0, "flag (1 = on)",
        "a marker glued on top of a fabric loop (the paper's finger markers) moves with the "
        "loop where the fiber's tube pushes it (`FiberRoute.loops_mm`: the loop's play plus "
        "the fabric's stretch), so it is not rigid on its bone; off, the markers stay on the "
        "hand model"),
    "marker_occlusion": ErrorSource(
        True, 1.0, "flag (1 = on)",
        "markers hidden from the cameras by the hand or a held object, or merged with a "
        "neighbour (`mocap.MocapSystem`), are missing from the capture"),
}


@dataclass(frozen=True)
class ErrorModel:
    """The error sources of a simulated world; `clean()` switches all of them off."""

    sources: Mapping[str, ErrorSource] = dataclasses.field(
        default_factory=lambda: dict(DEFAULT_ERROR_SOURCES))

    def magnitude(self, name: str) -> float:
        """The magnitude of ``name`` if it is enabled, else 0. KeyError names unknown sources."""
        if name not in self.sources:
            raise KeyError(f"unknown error source {name!r}; known: {', '.join(self.sources)}")
        source = self.sources[name]
        return source.magnitude if source.enabled else 0.0

    def with_source(self, name: str, *, enabled: bool | None = None,
                    magnitude: float | None = None) -> ErrorModel:
        old = self.sources[name] if name in self.sources else None
        if old is None:
            raise KeyError(f"unknown error source {name!r}; known: {', '.join(self.sources)}")
        new = dataclasses.replace(
            old, enabled=old.enabled if enabled is None else enabled,
            magnitude=old.magnitude if magnitude is None else float(magnitude))
        if not np.isfinite(new.magnitude) or new.magnitude < 0.0:
            raise ValueError(f"error source {name!r}: magnitude must be finite and >= 0")
        return ErrorModel({**self.sources, name: new})

    @staticmethod
    def clean() -> ErrorModel:
        return ErrorModel({n: dataclasses.replace(s, enabled=False)
                           for n, s in DEFAULT_ERROR_SOURCES.items()})


def _small_rotation(rng: np.random.Generator, sigma_deg: float) -> FloatArray:
    return np.asarray(Rotation.from_rotvec(np.radians(sigma_deg) * rng.normal(size=3)).as_matrix())


@dataclass(frozen=True)
class GloveInstance:
    """One physical glove: its true tunnels and true per-fiber core geometry."""

    description: Glove
    tunnels: Mapping[str, TunnelSpec]
    tunnel_bias: Mapping[str, tuple[FloatArray, FloatArray]]  # p_true = R p_cad + t
    fibers: Mapping[str, FiberSpec]
    roll_reference: Mapping[str, FloatArray]  # fixes each fiber's own (arbitrary) roll


def glove_instance(glove: Glove, glove_seed: int, model: ErrorModel) -> GloveInstance:
    """Draw a glove's manufacturing deviations (deterministic in ``glove_seed``)."""
    rng = np.random.default_rng([glove_seed, 0x61])
    tunnels, bias, fibers, roll = {}, {}, {}, {}
    for d in DIGITS:
        cad = glove.tunnel(d)
        r = _small_rotation(rng, model.magnitude("tunnel_bias_deg"))
        c = cad.points_mm.mean(axis=0)
        t = c - r @ c + model.magnitude("tunnel_bias_mm") * rng.normal(size=3)
        bias[d] = (r, t)
        tunnels[d] = TunnelSpec(d, cad.points_mm @ r.T + t, cad.search_range)
        f = glove.fiber
        fibers[d] = dataclasses.replace(
            f,
            core_offset_mm=f.core_offset_mm
            + 1e-3 * model.magnitude("core_offset_um") * rng.normal(),
            core_angles_rad=f.core_angles_rad
            + np.radians(model.magnitude("core_angle_deg")) * rng.normal(size=3),
        )
        roll[d] = rng.normal(size=3)
    return GloveInstance(glove, tunnels, bias, fibers, roll)


@dataclass(frozen=True)
class SessionState:
    """One don of the glove: where the hub really sits, and the fiber's offsets in the loops."""

    placement: HubPlacement
    loop_shift_mm: Mapping[str, FloatArray]  # per digit, per loop role: lateral offset (mm)


def session_state(glove: Glove, session_seed: int, model: ErrorModel) -> SessionState:
    """Draw a don's hub seat and loop offsets (deterministic in ``session_seed``)."""
    rng = np.random.default_rng([session_seed, 0x5E])
    nominal = glove.hub.placement
    # Palm-frame axes: x distal, y radial, z dorsal (the dorsum's normal).
    sigma_deg = model.magnitude("hub_placement_deg") * np.array([0.5, 0.5, 1.0])
    r = np.asarray(Rotation.from_rotvec(np.radians(sigma_deg) * rng.normal(size=3)).as_matrix())
    sigma_mm = model.magnitude("hub_placement_mm") * np.array([1.0, 1.0, 0.25])
    placement = dataclasses.replace(
        nominal, rotation=r @ nominal.rotation,
        translation_mm=nominal.translation_mm + sigma_mm * rng.normal(size=3))
    shifts = {d: model.magnitude("loop_shift_mm") * rng.normal(size=2) for d in DIGITS}
    return SessionState(placement, shifts)


def shifted_loops(pose: HandPose, state: SessionState) -> HandPose:
    """The pose with each loop locator moved sideways (its bone's y axis) by the session's offset.

    The fingertip fixture (distal locator) is rigid and does not move.
    """
    locators = pose.locators.copy()
    for d, digit in enumerate(DIGITS):
        roles = ["intermediate"] + ([] if digit == "thumb" else ["proximal"])
        for k, (role, seg) in enumerate(zip(roles, (1, 0), strict=False)):
            side = pose.segment_rotation[d, seg, :, 1]
            locators[LOCATOR_INDEX[f"{digit}_{role}"]] += state.loop_shift_mm[digit][k] * side
    return dataclasses.replace(pose, locators=locators)


def lost_peaks(wl: FloatArray, nominal_pm: FloatArray, resolution_pm: float) -> BoolArray:
    """Peaks (n_gratings, n_cores) a tracking interrogator cannot report.

    Per core: two peaks closer than ``resolution_pm`` merge (both lost); a peak
    more than one nominal slot outside the grating comb leaves the spectrum.
    """
    slot = float(np.median(np.diff(nominal_pm)))
    lo, hi = float(nominal_pm.min()) - slot, float(nominal_pm.max()) + slot
    lost = (wl < lo) | (wl > hi)
    for c in range(wl.shape[1]):
        order = np.argsort(wl[:, c])
        close = np.diff(wl[order, c]) < resolution_pm
        merged = np.zeros(wl.shape[0], dtype=bool)
        merged[:-1] |= close
        merged[1:] |= close
        lost[order, c] |= merged
    return lost


def with_tip_run(curve: FloatArray) -> FloatArray:
    """The curve plus one straight sample past its distal end.

    The fiber continues a little into the fingertip fixture beyond its last
    grating; without that run a curve sampled at exact 1 mm steps of arc is
    a hair shorter, as a polyline, than the gratings' span.
    """
    tangent = curve[-1] - curve[-2]
    return np.vstack([curve, curve[-1] + tangent])


#: Fine step of the forward model (mm): wavelengths within 1e-4 pm of a
#: 0.02 mm step (measured), far below the interrogator noise, at half the cost of 0.1.
FORWARD_STEP_MM = 0.25


class Interrogator:
    """Reads the five fibers: wavelengths (5, 26, 3) pm and valid flags, frame-level errors.

    Each fiber's own frame has a roll fixed by the glove (the sensor's frame
    is arbitrary; registration finds it). Temperature drift is a random walk whose
    RMS over a session is about the configured magnitude.
    """

    #: Correlation time of the temperature walk (s): skin warms the glove over minutes.
    TEMPERATURE_TIME_S = 60.0

    def __init__(self, instance: GloveInstance, model: ErrorModel, seed: int) -> None:
        self._instance = instance
        self._model = model
        self._rng = np.random.default_rng([seed, 0x1F])
        self._temperature_k = 0.0
        self._last_t: float | None = None

    @property
    def temperature_k(self) -> float:
        return self._temperature_k

    def grating_curvature(self, digit: str, curve: FloatArray) -> FloatArray:
        """The bend (n_gratings, 2) 1/mm each grating of ``digit``'s fiber sees along ``curve``
        (hub frame, index 0 proximal): geometry only, the costly half of `read`."""
        tangent = curve[1] - curve[0]
        n1 = np.cross(tangent, self._instance.roll_reference[digit])
        n1 /= np.linalg.norm(n1)
        return grating_curvature_from_curve(with_tip_run(curve), n1, self._instance.fibers[digit],
                                            max_step_mm=FORWARD_STEP_MM)

    def read(self, fibers_mm: Mapping[str, FloatArray], t_s: float, *,
             curvature: Mapping[str, FloatArray] | None = None) -> tuple[FloatArray, BoolArray]:
        """Peaks for the true fiber curves (hub frame, index 0 proximal) at time ``t_s``.

        ``curvature``: the fibers' `grating_curvature` when already known (a world
        with the same geometry); the result is the same as computing it here."""
        sigma_t = self._model.magnitude("temperature_drift_k")
        if self._last_t is not None and sigma_t > 0.0:
            dt = max(t_s - self._last_t, 0.0)
            # Ornstein-Uhlenbeck: stationary RMS sigma_t, correlation time TEMPERATURE_TIME_S.
            a = np.exp(-dt / self.TEMPERATURE_TIME_S)
            step = sigma_t * np.sqrt(1.0 - a * a) * self._rng.normal()
            self._temperature_k = a * self._temperature_k + step
        self._last_t = t_s
        n_g = self._instance.description.fiber.n_gratings
        wavelengths = np.full((len(DIGITS), n_g, 3), np.nan)
        valid = np.zeros((len(DIGITS), n_g, 3), dtype=bool)
        noise = self._model.magnitude("wavelength_noise_pm")
        for d, digit in enumerate(DIGITS):
            curve = fibers_mm.get(digit)
            if curve is None:
                continue
            fiber = self._instance.fibers[digit]
            k = curvature[digit] if curvature is not None else self.grating_curvature(digit,
                                                                                      curve)
            wl = wavelengths_from_curvature(k, fiber, self._temperature_k).T
            wl = wl + noise * self._rng.normal(size=wl.shape)
            resolution = self._model.magnitude("peak_loss")
            lost = lost_peaks(wl, fiber.bragg_nominal_pm, resolution) if resolution > 0.0 \
                else np.zeros(wl.shape, dtype=bool)
            wavelengths[d] = np.where(lost, np.nan, wl)
            valid[d] = ~lost
        return wavelengths, valid
