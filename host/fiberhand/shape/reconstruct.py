"""Per-fiber orchestration: wavelengths -> shape, with the missing-grating policy.

The numeric kernels live in :mod:`.curvature` and :mod:`.bishop`; this file
only decides what to do with lost peaks:

* a grating with any core NaN is *missing*; its (k1, k2) is filled from the
  not-a-knot cubic spline through the valid gratings (status
  ``"interpolated"``, the grating marked in ``missing_gratings``);
* the fiber *fails* (status ``"failed"``, no shape) when more than
  ``MAX_MISSING_FRACTION`` of the gratings are missing, when both gratings at
  either end are missing (the spline would extrapolate over more than one
  grating spacing), or when more than ``MAX_CONSECUTIVE_MISSING`` adjacent
  gratings are missing.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fiberhand.glove import FiberSpec
from fiberhand.shape.bishop import integrate_bishop
from fiberhand.shape.curvature import (
    curvature_from_wavelengths,
    interpolation_matrix,
    spline_matrix,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Status = Literal["ok", "interpolated", "failed"]

MAX_MISSING_FRACTION = 1.0 / 3.0
MAX_CONSECUTIVE_MISSING = 3


@dataclass(frozen=True)
class ShapeResult:
    """Reconstructed shape of one fiber in its local frame (origin at shape index 0).

    ``status``: ``"ok"`` (all gratings read), ``"interpolated"`` (some
    gratings filled in, see ``missing_gratings``) or ``"failed"`` (too many
    lost; ``points``, ``frames`` and ``curvature_k1k2`` are None and
    ``message`` says why). Local frame: T = +x, N1 = +y, N2 = +z at index 0.
    """

    status: Status
    message: str
    points: FloatArray | None  # (n_points, 3) mm
    curvature_k1k2: FloatArray | None  # (n_points, 2) 1/mm at every shape sample
    grating_k1k2: FloatArray  # (n_gratings, 2) 1/mm; filled where missing (NaN if failed)
    common_mode_strain: FloatArray  # (n_gratings,) NaN where missing
    missing_gratings: BoolArray  # (n_gratings,)
    frames: FloatArray | None = None  # (n_points, 3, 3) columns T, N1, N2; with_frames=True

    @property
    def ok(self) -> bool:
        """True when a shape was produced (status "ok" or "interpolated")."""
        return self.status != "failed"


def missing_policy(missing: ArrayLike) -> str | None:
    """Why a set of missing gratings (bool mask, grating order) is unusable, or None."""
    m = np.asarray(missing, dtype=bool)
    n = m.size
    count = int(m.sum())
    if count > MAX_MISSING_FRACTION * n:
        return f"{count} of {n} gratings missing (more than {MAX_MISSING_FRACTION:.0%})"
    if n >= 2 and m[0] and m[1]:
        return "the two distal gratings (0 and 1) are both missing"
    if n >= 2 and m[-1] and m[-2]:
        return f"the two proximal gratings ({n - 2} and {n - 1}) are both missing"
    run = longest = 0
    for flag in m:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    if longest > MAX_CONSECUTIVE_MISSING:
        return f"{longest} adjacent gratings missing (more than {MAX_CONSECUTIVE_MISSING})"
    return None


@lru_cache(maxsize=256)
def _fill_matrix(knots_mm: tuple[float, ...], missing: tuple[bool, ...]) -> FloatArray:
    """Spline through the valid gratings, evaluated at the missing ones (cached per mask)."""
    s = np.array(knots_mm)
    m = np.array(missing)
    w = spline_matrix(s[~m], s[m])
    w.setflags(write=False)
    return w


def reconstruct_shape(wavelengths_pm: ArrayLike, fiber: FiberSpec, *,
                      with_frames: bool = False) -> ShapeResult:
    """Reconstruct one fiber's shape from its Bragg wavelengths.

    Parameters
    ----------
    wavelengths_pm:
        (3, n_gratings) [core, grating] in pm; grating 0 distal; NaN = peak
        lost by the interrogator.
    fiber:
        The fiber description.
    with_frames:
        Also return the Bishop frames (n_points, 3, 3).

    Pipeline: per-grating least squares (:func:`curvature_from_wavelengths`),
    missing-grating policy (module docstring), cubic spline to the 1 mm
    samples (:func:`interpolation_matrix`), exact constant-curvature Bishop
    integration (:func:`integrate_bishop`). Lost peaks are not errors: they
    give status "interpolated" or "failed". Cost: O(n_points * n_gratings)
    for the spline product plus O(n_points log n_points) for the
    integration; about 0.2 ms per fiber in CPython/numpy.
    Raises ValueError for a wrong shape, a non-numeric array, +-inf, or
    values that are not plausibly pm.
    """
    solved = curvature_from_wavelengths(wavelengths_pm, fiber)
    missing = solved.missing
    grating_k = solved.k1k2_per_mm.copy()

    status: Status = "ok"
    message = "all gratings read"
    if missing.any():
        reason = missing_policy(missing)
        if reason is not None:
            return ShapeResult("failed", reason, None, None, grating_k,
                               solved.common_mode_strain, missing)
        fill = _fill_matrix(tuple(float(v) for v in fiber.grating_arclength_mm),
                            tuple(bool(v) for v in missing))
        grating_k[missing] = fill @ grating_k[~missing]
        status = "interpolated"
        message = "interpolated missing grating(s) " + ", ".join(
            str(int(i)) for i in np.flatnonzero(missing))

    dense_k = interpolation_matrix(fiber) @ grating_k
    points, frames = integrate_bishop(dense_k, fiber.spacing_mm)
    return ShapeResult(status, message, points, dense_k, grating_k, solved.common_mode_strain,
                       missing, frames if with_frames else None)
