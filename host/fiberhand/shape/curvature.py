"""Numeric kernels: wavelengths -> strain -> curvature per grating, and grating -> 1 mm samples.

Conventions (fixed; the firmware and the simulator depend on them):

* ``wavelengths_pm`` has shape ``(3, n_gratings)``, indexed ``[core, grating]``;
  grating 0 is distal (shape index ``n_points - 1``), grating k sits at shape
  index ``n_points - 1 - step * k`` (:attr:`FiberSpec.grating_shape_index`).
* Strain of core i at a grating: ``eps = (lambda - lambda_nominal) /
  (strain_gauge_factor * lambda_nominal)``.
* Core i sits at ``r (cos phi_i N1 + sin phi_i N2)`` in the cross-section
  (``r = core_offset_mm``, ``phi_i = core_angles_rad[i]``). With the curvature
  vector ``k1 N1 + k2 N2`` pointing to the centre of curvature, in 1/mm,
  ``eps_i = -r (k1 cos phi_i + k2 sin phi_i) + eps_common``: bending towards a
  core compresses it. ``eps_common`` collects temperature
  (``thermal_coeff_per_k * dT / strain_gauge_factor``) and axial strain.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from fiberhand.glove import FiberSpec

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# A wavelength this far from nominal (relative) is a 5 % strain: no fiber
# survives that, so it is a unit mistake (nm for pm), not a measurement.
MAX_RELATIVE_SHIFT = 0.05


@dataclass(frozen=True)
class GratingCurvature:
    """Per-grating solve of :func:`curvature_from_wavelengths`.

    Rows of missing gratings (any core NaN) are NaN in ``k1k2_per_mm`` and
    ``common_mode_strain``; ``missing`` marks them.
    """

    k1k2_per_mm: FloatArray  # (n_gratings, 2) curvature in the Bishop frame (N1, N2), 1/mm
    common_mode_strain: FloatArray  # (n_gratings,) temperature + axial strain, as strain
    missing: BoolArray  # (n_gratings,) True where at least one core's peak is NaN


def core_design_matrix(fiber: FiberSpec) -> FloatArray:
    """The (3, 3) matrix A with ``eps_cores = A @ [eps_common, k1, k2]``.

    Row i is ``[1, -r cos phi_i, -r sin phi_i]``.
    """
    angles = np.asarray(fiber.core_angles_rad, dtype=np.float64)
    if angles.shape != (3,):
        raise ValueError(f"fiber.core_angles_rad must have shape (3,), got {angles.shape}")
    return _design(tuple(float(a) for a in angles), float(fiber.core_offset_mm)).copy()


def curvature_lsq_matrix(fiber: FiberSpec) -> FloatArray:
    """The fixed (3, 3) least-squares solve ``[eps_common, k1, k2] = P @ eps_cores``.

    ``P`` is the pseudo-inverse of :func:`core_design_matrix` (for three cores
    not on one line through the axis it is the plain inverse). Row 0 gives the
    common-mode strain, rows 1-2 the curvature in 1/mm per unit strain. The
    firmware stores it as a table. Cost: cached per core geometry, O(1).

    Raises ValueError if the cores cannot resolve two curvature components
    (for example all cores on one diameter).
    """
    angles = np.asarray(fiber.core_angles_rad, dtype=np.float64)
    if angles.shape != (3,):
        raise ValueError(f"fiber.core_angles_rad must have shape (3,), got {angles.shape}")
    return _lsq(tuple(float(a) for a in angles), float(fiber.core_offset_mm)).copy()


@lru_cache(maxsize=16)
def _design(angles: tuple[float, ...], offset_mm: float) -> FloatArray:
    if not offset_mm > 0.0:
        raise ValueError(f"fiber.core_offset_mm must be positive, got {offset_mm}")
    phi = np.array(angles)
    a = np.column_stack([np.ones(3), -offset_mm * np.cos(phi), -offset_mm * np.sin(phi)])
    a.setflags(write=False)
    return a


@lru_cache(maxsize=16)
def _lsq(angles: tuple[float, ...], offset_mm: float) -> FloatArray:
    a = _design(angles, offset_mm)
    s = np.linalg.svd(a, compute_uv=False)
    if s[-1] < 1e-9 * s[0]:
        raise ValueError(f"core angles {np.degrees(angles)} deg cannot resolve 2D curvature "
                         "(cores collinear with the axis)")
    p: FloatArray = np.linalg.pinv(a).astype(np.float64)
    p.setflags(write=False)
    return p


def _check_wavelengths(wavelengths_pm: ArrayLike, fiber: FiberSpec) -> FloatArray:
    raw = np.asarray(wavelengths_pm)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"wavelengths_pm must be a real numeric array, got dtype {raw.dtype}")
    lam = raw.astype(np.float64)
    expected = (3, fiber.n_gratings)
    if lam.shape != expected:
        raise ValueError(f"wavelengths_pm must have shape {expected} [core, grating], "
                         f"got {lam.shape}")
    if np.any(np.isinf(lam)):
        raise ValueError("wavelengths_pm contains +-inf; mark a lost peak with NaN instead")
    nominal = fiber.bragg_nominal_pm
    with np.errstate(invalid="ignore"):
        far = np.abs(lam - nominal) > MAX_RELATIVE_SHIFT * nominal
    if np.any(far):
        core, grating = (int(v[0]) for v in np.nonzero(far))
        raise ValueError(f"wavelengths_pm[{core}, {grating}] = {lam[core, grating]:g} is more than "
                         f"{MAX_RELATIVE_SHIFT:.0%} from nominal {nominal[grating]:g} pm; "
                         "are the values in pm?")
    return lam


def strain_from_wavelengths(wavelengths_pm: ArrayLike, fiber: FiberSpec) -> FloatArray:
    """Strain per core and grating, shape (3, n_gratings); NaN stays NaN.

    ``eps = (lambda - lambda_nominal) / (strain_gauge_factor * lambda_nominal)``.
    Raises ValueError on a wrong shape, a non-numeric array, +-inf, or values
    that are not plausibly pm. Cost: O(n_gratings), vectorised.
    """
    lam = _check_wavelengths(wavelengths_pm, fiber)
    nominal = fiber.bragg_nominal_pm
    result: FloatArray = (lam - nominal) / (fiber.strain_gauge_factor * nominal)
    return result


def curvature_from_wavelengths(wavelengths_pm: ArrayLike, fiber: FiberSpec) -> GratingCurvature:
    """Solve ``[eps_common, k1, k2]`` at every grating by least squares over the cores.

    A grating with any NaN core is reported as missing (NaN rows); nothing is
    filled in here (that is :func:`fiberhand.shape.reconstruct_shape`'s
    decision). Common mode (temperature, axial strain) is removed by
    construction. Cost: one (3, 3) x (3, n_gratings) product.
    """
    eps = strain_from_wavelengths(wavelengths_pm, fiber)
    solved = curvature_lsq_matrix(fiber) @ eps  # (3, n_gratings); NaN columns stay NaN
    missing = np.any(np.isnan(eps), axis=0)
    solved[:, missing] = np.nan
    return GratingCurvature(
        k1k2_per_mm=np.ascontiguousarray(solved[1:].T),
        common_mode_strain=solved[0].copy(),
        missing=missing,
    )


def wavelengths_from_curvature(
    grating_k1k2: ArrayLike,
    fiber: FiberSpec,
    temperature_delta_k: ArrayLike = 0.0,
    axial_strain: ArrayLike = 0.0,
) -> FloatArray:
    """Forward strain model: Bragg wavelengths (3, n_gratings) in pm from curvature.

    ``grating_k1k2`` is (n_gratings, 2) in 1/mm in grating order (0 = distal).
    ``lambda = lambda_nominal (1 + strain_gauge_factor (eps_bend + axial_strain)
    + thermal_coeff_per_k dT)``; ``temperature_delta_k`` and ``axial_strain`` are
    scalars or per-grating arrays. Exact inverse of
    :func:`curvature_from_wavelengths` up to rounding.
    """
    k = np.asarray(grating_k1k2, dtype=np.float64)
    if k.shape != (fiber.n_gratings, 2):
        raise ValueError(f"grating_k1k2 must have shape {(fiber.n_gratings, 2)}, got {k.shape}")
    d_t = np.broadcast_to(np.asarray(temperature_delta_k, dtype=np.float64), (fiber.n_gratings,))
    axial = np.broadcast_to(np.asarray(axial_strain, dtype=np.float64), (fiber.n_gratings,))
    if not (np.all(np.isfinite(k)) and np.all(np.isfinite(d_t)) and np.all(np.isfinite(axial))):
        raise ValueError("curvature, temperature and axial strain must be finite")
    bend = core_design_matrix(fiber)[:, 1:] @ k.T  # (3, n_gratings)
    nominal = fiber.bragg_nominal_pm
    result: FloatArray = nominal * (1.0 + fiber.strain_gauge_factor * (bend + axial)
                                    + fiber.thermal_coeff_per_k * d_t)
    return result


def spline_matrix(knots_mm: ArrayLike, at_mm: ArrayLike) -> FloatArray:
    """Matrix W with ``spline(at) = W @ values`` for a not-a-knot cubic spline.

    ``knots_mm`` need not be sorted (columns follow the given order) but must
    be distinct; 2 knots give a line, 3 a parabola. Cost: one banded solve
    per knot (scipy CubicSpline on an identity), O(n_knots * (n_knots + n_at)).
    """
    x = np.asarray(knots_mm, dtype=np.float64)
    s = np.asarray(at_mm, dtype=np.float64)
    if x.ndim != 1 or x.size < 2:
        raise ValueError(f"need at least 2 knots in a 1D array, got shape {x.shape}")
    order = np.argsort(x)
    if np.any(np.diff(x[order]) <= 0.0):
        raise ValueError("spline knots must be distinct")
    basis = np.eye(x.size)[order]  # value at sorted knot m is the unit vector of knot order[m]
    result: FloatArray = CubicSpline(x[order], basis, axis=0, bc_type="not-a-knot")(s)
    return result


def interpolation_matrix(fiber: FiberSpec) -> FloatArray:
    """The fixed (n_points, n_gratings) operator from grating values to 1 mm samples.

    ``curvature_k1k2 = interpolation_matrix(fiber) @ grating_k1k2`` is the
    not-a-knot cubic spline (scipy CubicSpline) through the gratings at
    :attr:`FiberSpec.grating_arclength_mm`, evaluated at shape index
    ``0 .. n_points-1``. Column k belongs to grating k (0 = distal).
    Cost: built once per fiber geometry (cached), then a matrix product.
    """
    knots = tuple(float(v) for v in fiber.grating_arclength_mm)
    return _interp(knots, fiber.n_points, float(fiber.spacing_mm)).copy()


@lru_cache(maxsize=16)
def _interp(knots_mm: tuple[float, ...], n_points: int, spacing_mm: float) -> FloatArray:
    if min(knots_mm) < 0.0:
        raise ValueError(f"{len(knots_mm)} gratings do not fit on {n_points} samples "
                         f"{spacing_mm} mm apart")
    w = spline_matrix(knots_mm, np.arange(n_points) * spacing_mm)
    w.setflags(write=False)
    return w
