"""The whole fiber in the hub frame, from a grating registration and the known tunnel.

Algorithm 1 reconstructs the fiber from its gratings alone (curvature splined
through all 26, Bishop integration from the proximal end) and moves that
shape rigidly onto the tunnel: the spline's errors along the tunnel, where
the fiber's shape is in fact known, turn the free part and carry into the
tip. Here the tube is taken to lie in its bore. With the tunnel's start s on
the fiber and the roll phi of the fiber's Bishop frame against the tunnel's
(:func:`~fiberhand.registration.gratings.register_gratings`), fiber index i
(1 mm apart, index 0 proximal) is placed in the hub frame as

    i <  s          the straight run past the outlet: p_T(0) - (s - i) T_T(0)
    s <= i <= s_h   the tunnel's centerline at arc i - s, s_h = s + length_T - bore
    i >  s_h        Bishop integration (``shape.bishop.integrate_bishop``) from
                    the centerline's point and tangent at s_h, the tunnel's
                    Bishop frame rolled by phi, of the curvature splined
                    through the held knot and the valid gratings more than
                    ``END_MARGIN_MM`` past s_h.

The bore (:data:`glove.HUB_BORE_LENGTH_MM`) is the tunnel's last stretch
before its entrance, where the tube may tilt within the bore's play: its
curvature there is its own, so it is measured, not assumed; taking the
centerline to the entrance instead turned the tilt at the mouth (a few
degrees) into millimetres at the tip (README, "The bore"). The held knot is
the tunnel's own curvature at s_h, rotated into the fiber's frame. Gratings
before s_h never enter the free part's spline, and neither do those within
the margin past it: there they read the step the rod's clamp puts in its
curvature, and a knot 0.4 mm from the held knot with a value 4x off throws
the spline far out. README ("Fiber in the hub frame") compares this with a
spline through the free gratings alone. No state, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from fiberhand.glove import HUB_BORE_LENGTH_MM, FiberSpec, TunnelSpec
from fiberhand.registration.gratings import (
    END_MARGIN_MM,
    GratingRegistration,
    tunnel_bishop,
    tunnel_points_and_range,
)
from fiberhand.registration.kernels import FloatArray
from fiberhand.registration.tables import TunnelTable
from fiberhand.shape.bishop import integrate_bishop
from fiberhand.shape.curvature import spline_matrix
from fiberhand.shape.forward import CurveCurvature
from fiberhand.shape.reconstruct import BoolArray, missing_policy

HubShapeStatus = Literal["ok", "interpolated", "failed"]


@dataclass(frozen=True, eq=False)
class HubShape:
    """The fiber of one frame in the hub frame (:func:`fiber_in_hub`).

    ``status``: ``"ok"``, ``"interpolated"`` (gratings past the held point
    were lost and the spline bridged them; see ``missing_gratings``) or
    ``"failed"`` (``message`` says why; the arrays are NaN).
    ``fiber_hub_mm`` (n_points, 3): index 0 proximal, 1 mm apart, as
    :attr:`RegistrationResult.fiber_hub_mm`. ``rotation`` (3, 3) and
    ``translation_mm`` (3,): the fiber's local frame at index 0 (the
    convention of ``shape.reconstruct_shape``: origin at index 0, T = +x,
    N1 = +y, N2 = +z) in the hub frame, ``p_hub = R p + t``; it places
    index 0 and the outlet run, but ``fiber_hub_mm`` is *not*
    ``reconstruct_shape(...).points`` moved by it: the shapes differ along
    the tunnel and beyond. ``start_index_mm``, ``roll_rad``: the
    registration's; ``entrance_index_mm`` = start + the tunnel's arc length
    (the distal end of the bore), ``held_index_mm`` = the entrance less the
    bore (where the tube leaves the centerline). ``free_gratings``
    (n_gratings,): the gratings more than the margin past the held point,
    which shape the rest; ``missing_gratings``: those of them that were lost.
    ``registration``: the grating registration used (None when none was
    run).
    """

    status: HubShapeStatus
    message: str
    fiber_hub_mm: FloatArray
    rotation: FloatArray
    translation_mm: FloatArray
    start_index_mm: float
    roll_rad: float
    entrance_index_mm: float
    held_index_mm: float
    free_gratings: BoolArray
    missing_gratings: BoolArray
    registration: GratingRegistration | None = None

    @property
    def ok(self) -> bool:
        """True when a fiber was placed (status "ok" or "interpolated")."""
        return self.status != "failed"


def failed_hub_shape(message: str, fiber: FiberSpec,
                     registration: GratingRegistration | None = None) -> HubShape:
    """A ``status="failed"`` :class:`HubShape` carrying ``message`` (NaN arrays and floats)."""
    none = np.zeros(fiber.n_gratings, dtype=bool)
    return HubShape("failed", message, np.full((fiber.n_points, 3), np.nan),
                    np.full((3, 3), np.nan), np.full(3, np.nan), math.nan, math.nan, math.nan,
                    math.nan, none, none.copy(), registration)


def _fiber_frame(curve: CurveCurvature, sample: int, roll_rad: float) -> FloatArray:
    """Columns T, N1, N2 of the fiber's Bishop frame at a fine sample of the tunnel.

    The fiber's N1 is cos(phi) N1_T + sin(phi) N2_T (``GratingRegistration``)."""
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    n1, n2 = curve.n1[sample], curve.n2[sample]
    return np.column_stack([curve.tangent[sample], c * n1 + s * n2, c * n2 - s * n1])


def _integrate_from(point: FloatArray, frame: FloatArray, k1k2: FloatArray,
                    arc_mm: FloatArray) -> FloatArray:
    """Points at ``arc_mm[1:]`` by Bishop integration from ``point`` / ``frame`` at ``arc_mm[0]``.

    ``arc_mm``: the start, then samples 1 mm (any equal step) apart; the
    first step may be shorter. ``integrate_bishop`` takes equal steps, so
    the first is integrated on its own.
    """
    first_p, first_f = integrate_bishop(k1k2[:2], float(arc_mm[1] - arc_mm[0]))
    p1 = point + frame @ first_p[1]
    f1 = frame @ first_f[1]
    if arc_mm.size == 2:
        return p1[None, :]
    rest, _ = integrate_bishop(k1k2[1:], float(arc_mm[2] - arc_mm[1]))
    return np.asarray(p1 + rest @ f1.T)


def fiber_in_hub(
    k1k2: ArrayLike,
    valid: ArrayLike,
    fiber: FiberSpec,
    tunnel: TunnelSpec | TunnelTable,
    registration: GratingRegistration,
    margin_mm: float = END_MARGIN_MM,
    bore_mm: float = HUB_BORE_LENGTH_MM,
) -> HubShape:
    """The whole fiber in the hub frame (module docstring) from the tunnel and the gratings.

    ``k1k2`` (n_gratings, 2) 1/mm, grating 0 distal, and ``valid``
    (n_gratings,) bool, as for :func:`register_gratings`; ``tunnel`` the
    one ``registration`` was found on (a table's 1 mm knots, so with its
    alignment); ``bore_mm`` the bore's length before the entrance (0: the
    tube follows the centerline to the entrance). Only the gratings more
    than ``margin_mm`` past the held point (the entrance less the bore)
    shape the fiber (with none there, the held point's curvature is kept to
    the distal end). Lost ones there are
    bridged by the spline through the valid ones (the same spline
    ``shape.reconstruct_shape``'s fill gives) with the policy of
    :func:`shape.missing_policy` over those gratings plus the held knot
    (never lost): the fiber fails when more than a third of them are lost,
    the two distal ones both, or more than 3 adjacent ones.

    Failures are returned (status "failed"), never raised: a failed
    registration, wrong shapes or a non-bool ``valid``, a valid grating past
    the held point with a non-finite value, a start off the fiber, and the
    lost-grating policy above, a negative margin, a negative bore or one
    longer than the tunnel.

    Cost: one not-a-knot spline matrix (free gratings + 1 knots to the
    ~100-200 free samples), two ``integrate_bishop`` calls over those
    samples and one cubic evaluation of the tunnel's points; the tunnel's
    Bishop frame is cached (:func:`tunnel_bishop`).
    """
    if not registration.ok:
        return failed_hub_shape(f"registration failed: {registration.message}", fiber,
                                registration)
    try:
        k = np.asarray(k1k2, dtype=np.float64)
        ok = np.asarray(valid)
    except (TypeError, ValueError) as exc:
        return failed_hub_shape(f"curvature is not a numeric array ({exc})", fiber, registration)
    n_g = fiber.n_gratings
    if k.shape != (n_g, 2) or ok.shape != (n_g,) or ok.dtype != np.bool_:
        return failed_hub_shape(f"need k1k2 ({n_g}, 2) and a bool valid ({n_g},), got "
                                f"{k.shape} and {ok.shape} {ok.dtype}", fiber, registration)
    arc = np.arange(fiber.n_points) * fiber.spacing_mm
    start, roll = registration.start_index_mm, registration.roll_rad
    s = start * fiber.spacing_mm
    if not (math.isfinite(margin_mm) and margin_mm >= 0.0):
        return failed_hub_shape(f"margin_mm must be >= 0, got {margin_mm!r}", fiber,
                                registration)
    if not (math.isfinite(s) and math.isfinite(roll) and 0.0 <= s <= arc[-1]):
        return failed_hub_shape(f"tunnel start {start!r} is not on the fiber", fiber,
                                registration)
    if not (math.isfinite(bore_mm) and bore_mm >= 0.0):
        return failed_hub_shape(f"bore_mm must be >= 0, got {bore_mm!r}", fiber, registration)
    points, _, _ = tunnel_points_and_range(tunnel)
    curve = tunnel_bishop(points)
    if bore_mm > curve.length_mm - 1.0:
        return failed_hub_shape(f"bore of {bore_mm} mm in a {curve.length_mm:.1f} mm tunnel",
                                fiber, registration)
    # The fine sample where the bore begins: the tube is held on the centerline up to it.
    held = int(np.argmin(np.abs(curve.arclength_mm - (curve.length_mm - bore_mm))))
    s_h = s + float(curve.arclength_mm[held])
    s_e = s + curve.length_mm
    free = fiber.grating_arclength_mm > s_h + margin_mm
    use = free & ok
    if not np.all(np.isfinite(k[use])):
        return failed_hub_shape("a valid grating past the tunnel's held point has non-finite "
                                "curvature", fiber, registration)
    lost = free & ~ok
    # Grating order (distal first) with the held knot last: it is never lost.
    reason = missing_policy(np.append(lost[free], False)) if free.any() else None
    if reason is not None:
        return failed_hub_shape(f"past the tunnel's held point: {reason}", fiber, registration)

    out = np.empty((fiber.n_points, 3))
    before = arc < s
    # The tube leaves the outlet straight (fiberpath's outlet run).
    out[before] = points[0] + np.outer(arc[before] - s, curve.tangent[0])
    inside = (arc >= s) & (arc <= s_h)
    out[inside] = curve.point_at(np.minimum(arc[inside] - s, curve.length_mm))
    after = arc > s_h
    if after.any():
        c, sn = math.cos(roll), math.sin(roll)
        # The tunnel's curvature in the fiber's frame: a measured vector is the tunnel's
        # rotated by -phi.
        held_k = np.array([[c, sn], [-sn, c]]) @ curve.k1k2[held]
        at = np.concatenate([[s_h], arc[after]])
        if use.any():
            knots = np.concatenate([[s_h], fiber.grating_arclength_mm[use]])
            dense = spline_matrix(knots, at) @ np.vstack([held_k, k[use]])
        else:
            dense = np.tile(held_k, (at.size, 1))
        out[after] = _integrate_from(curve.points_mm[held], _fiber_frame(curve, held, roll),
                                     dense, at)
    status: HubShapeStatus = "interpolated" if lost.any() else "ok"
    message = ("bridged lost grating(s) " + ", ".join(str(int(i)) for i in np.flatnonzero(lost))
               if lost.any() else "")
    return HubShape(status, message, out, _fiber_frame(curve, 0, roll), out[0].copy(), start,
                    roll, s_e / fiber.spacing_mm, s_h / fiber.spacing_mm, free, lost,
                    registration)
