"""Synthetic tunnels and fibers for the registration tests (test support, not API).

Curves are integrated from prescribed curvature kappa(s) and torsion tau(s)
(Frenet frame ODE dF/ds = F [w]x with body Darboux vector w = (tau, 0,
kappa)), sampled every 1 mm of arc length. A fiber "containing" a tunnel at
offset j0 is the tunnel's own points, continued on both sides by integrating
on from the tunnel's end frames while kappa and tau blend (C2 smootherstep
over ``BLEND_MM``) into a different profile. So fiber[j0 : j0 + N] is the
tunnel exactly, and the curve is smooth across the joins.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from fiberhand.registration.kernels import FloatArray

Profile = Callable[[FloatArray], FloatArray]
SUBSTEPS = 16
BLEND_MM = 12.0
_LOCAL_CACHE: dict[tuple[int, int], tuple[FloatArray, FloatArray]] = {}
_FIBER_CACHE: dict[tuple[int, int, int, int], FloatArray] = {}


def integrate(kappa: Profile, tau: Profile, s0: float, n: int, direction: float,
              x0: FloatArray, frame0: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Points (n, 3) and frames (n, 3, 3) at s0, s0 + d, ... (d = +-1 mm); row 0 is (x0, frame0).

    Each 1 mm step takes SUBSTEPS exact frame rotations exp([w(s_mid)]x ds)
    and trapezoidal position updates.
    """
    ds = direction / SUBSTEPS
    n_sub = (n - 1) * SUBSTEPS
    s_mid = np.asarray(s0 + (np.arange(n_sub) + 0.5) * ds, dtype=np.float64)
    w = np.stack([tau(s_mid), np.zeros(n_sub), kappa(s_mid)], axis=1) * ds
    steps = _rotvec_matrices(w)
    pts = np.empty((n, 3))
    frames = np.empty((n, 3, 3))
    x, f = x0.astype(np.float64).copy(), frame0.astype(np.float64).copy()
    pts[0], frames[0] = x, f
    for k in range(n_sub):
        f_new = f @ steps[k]
        x = x + 0.5 * ds * (f[:, 0] + f_new[:, 0])
        f = f_new
        if (k + 1) % SUBSTEPS == 0:
            pts[(k + 1) // SUBSTEPS], frames[(k + 1) // SUBSTEPS] = x, f
    return pts, frames


def _rotvec_matrices(v: FloatArray) -> FloatArray:
    """Rodrigues' formula exp([v_i]x) for each row of v (m, 3)."""
    th = np.linalg.norm(v, axis=1)
    k = np.zeros((v.shape[0], 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    safe = np.where(th > 1e-12, th, 1.0)
    a = np.where(th > 1e-12, np.sin(safe) / safe, 1.0)
    b = np.where(th > 1e-12, (1.0 - np.cos(safe)) / (safe * safe), 0.5)
    return np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)


def smootherstep(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


@dataclass(frozen=True)
class SyntheticTunnel:
    """A tunnel of ``n_points`` 1 mm samples with quasi-periodic kappa and tau."""

    n_points: int
    seed: int

    def _params(self) -> FloatArray:
        return np.random.default_rng(self.seed).uniform(0.0, 2.0 * np.pi, 4)

    def kappa_tunnel(self, s: FloatArray) -> FloatArray:
        p = self._params()
        return 0.045 + 0.02 * np.sin(2 * np.pi * s / 37.0 + p[0]) + 0.012 * np.sin(
            2 * np.pi * s / 13.0 + p[1])

    def tau_tunnel(self, s: FloatArray) -> FloatArray:
        p = self._params()
        return 0.02 + 0.015 * np.sin(2 * np.pi * s / 29.0 + p[2])

    @staticmethod
    def kappa_other(s: FloatArray) -> FloatArray:
        return 0.012 + 0.006 * np.sin(2 * np.pi * s / 71.0 + 0.3)

    @staticmethod
    def tau_other(s: FloatArray) -> FloatArray:
        return -0.01 + 0.0 * s

    def _weight(self, s: FloatArray) -> FloatArray:
        outside = np.maximum(-s, s - (self.n_points - 1))
        return 1.0 - smootherstep(outside / BLEND_MM)

    def kappa(self, s: FloatArray) -> FloatArray:
        w = self._weight(s)
        return w * self.kappa_tunnel(s) + (1 - w) * self.kappa_other(s)

    def tau(self, s: FloatArray) -> FloatArray:
        w = self._weight(s)
        return w * self.tau_tunnel(s) + (1 - w) * self.tau_other(s)

    def _local(self) -> tuple[FloatArray, FloatArray]:
        key = (self.n_points, self.seed)
        if key not in _LOCAL_CACHE:
            _LOCAL_CACHE[key] = integrate(self.kappa, self.tau, 0.0, self.n_points, 1.0,
                                          np.zeros(3), np.eye(3))
        return _LOCAL_CACHE[key]

    def hub_pose(self) -> tuple[FloatArray, FloatArray]:
        """A fixed pose placing the tunnel in the 'hub frame' (away from the origin)."""
        rng = np.random.default_rng(self.seed + 1000)
        return Rotation.random(random_state=rng).as_matrix(), rng.uniform(-40.0, 40.0, 3)

    def points_hub(self) -> FloatArray:
        r, t = self.hub_pose()
        return self._local()[0] @ r.T + t

    def fiber_hub(self, j0: int, n_fiber: int = 251) -> FloatArray:
        """A 1 mm fiber (n_fiber, 3), hub frame, whose points j0 .. j0 + N - 1 are the tunnel."""
        key = (self.n_points, self.seed, j0, n_fiber)
        if key not in _FIBER_CACHE:
            _FIBER_CACHE[key] = self._fiber_hub(j0, n_fiber)
        return _FIBER_CACHE[key].copy()

    def _fiber_hub(self, j0: int, n_fiber: int) -> FloatArray:
        n = self.n_points
        if not 0 <= j0 <= n_fiber - n:
            raise ValueError(f"j0 = {j0} does not fit a {n_fiber}-point fiber")
        pts, frames = self._local()
        before, _ = integrate(self.kappa, self.tau, 0.0, j0 + 1, -1.0, pts[0], frames[0])
        after, _ = integrate(self.kappa, self.tau, n - 1.0, n_fiber - j0 - n + 1, 1.0,
                             pts[-1], frames[-1])
        local = np.concatenate([before[:0:-1], pts, after[1:]])
        r, t = self.hub_pose()
        return local @ r.T + t


def random_rigid(rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """A random rotation (uniform) and translation (+-100 mm)."""
    return Rotation.random(random_state=rng).as_matrix(), rng.uniform(-100.0, 100.0, 3)


def extend_polyline(points: FloatArray, j0: int, n_fiber: int = 251) -> FloatArray:
    """Continue a given 1 mm polyline (e.g. a real tunnel) smoothly on both sides.

    The end frames (tangent, principal normal) and end curvatures come from
    the not-a-knot cubic through the points; from there kappa blends (C2,
    over ``BLEND_MM``) into :meth:`SyntheticTunnel.kappa_other` and tau from 0
    into ``tau_other``. Returns (n_fiber, 3) with rows j0 .. j0 + N - 1 equal
    to ``points``.
    """
    from scipy.interpolate import make_interp_spline

    p = np.asarray(points, dtype=np.float64)
    n = p.shape[0]
    spline = make_interp_spline(np.arange(n, dtype=np.float64), p, k=3)

    def end(u: float, sign: float) -> tuple[FloatArray, float]:
        d1 = spline.derivative(1)(u) * sign
        d2 = spline.derivative(2)(u)
        tang = d1 / np.linalg.norm(d1)
        curv_vec = (d2 - (d2 @ tang) * tang) / (d1 @ d1)
        k0 = float(np.linalg.norm(curv_vec))
        nrm = curv_vec / k0 if k0 > 1e-9 else np.cross(tang, [0.3, 0.5, 0.8])
        nrm = nrm / np.linalg.norm(nrm)
        return np.stack([tang, nrm, np.cross(tang, nrm)], axis=1), k0

    def profiles(k0: float) -> tuple[Profile, Profile]:
        def kappa(s: FloatArray) -> FloatArray:
            w = smootherstep(np.abs(s) / BLEND_MM)
            return (1 - w) * k0 + w * SyntheticTunnel.kappa_other(s)

        def tau(s: FloatArray) -> FloatArray:
            return smootherstep(np.abs(s) / BLEND_MM) * SyntheticTunnel.tau_other(s)

        return kappa, tau

    f_end, k_end = end(n - 1.0, 1.0)
    f_start, k_start = end(0.0, -1.0)  # walking backwards: tangent reversed
    after, _ = integrate(*profiles(k_end), 0.0, n_fiber - j0 - n + 1, 1.0, p[-1], f_end)
    before, _ = integrate(*profiles(k_start), 0.0, j0 + 1, 1.0, p[0], f_start)
    return np.concatenate([before[:0:-1], p, after[1:]])
