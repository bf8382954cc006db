"""Landmarks tracked relative to the robot, for margins from the uncertainty that matters.

A robot localising on a merged map shares the map's common-mode error (the drift of the whole
neighbourhood relative to the leader's start, the uncertainty of an alignment transform): the
map's marginal landmark covariances, metres on a long mission, say where a landmark is in the
leader's frame, not where it is relative to the robot. What a collision depends on is the
landmark's position relative to the robot. :class:`RelativeLandmarks` estimates exactly that for
the landmarks the robot has seen, from its own sensor and odometry only:

- state per landmark: ``d``, its position in the robot's body frame ``(2,)`` [m], with covariance
  ``P`` ``(2, 2)``; each landmark is its own filter (the estimate of one landmark uses its own
  observations and the odometry, so its marginal covariance is not over-confident; what the
  other landmarks' observations would add is left out);
- motion: the vehicle's increment since the last update, ``(dx, dy, dphi)`` in the body frame of
  that update, is accumulated with Bailey's model and the commanded controls, its covariance
  through ``F_x`` and ``F_u`` with the control noise (as :class:`~mrslam.planning.localise.
  EkfLocaliser` does for the pose); applying it, ``d' = R(-dphi) (d - (dx, dy))`` and
  ``P' = A P A^T + B C B^T`` (``A = R(-dphi)``, ``B`` the Jacobian in the increment, ``C`` its
  covariance);
- observation: range and bearing of ``d`` with the sensor noise; a landmark seen for the first
  time starts at the inverse sensor model with covariance ``G_z R G_z^T``, a tracked one gets a
  Kalman update (Joseph form);
- landmarks farther than ``max_distance_m`` from the robot are dropped.

:meth:`RelativeLandmarks.in_map_frame` expresses the tracked landmarks in the map's frame through
the robot's *estimated* pose ``(x, y, phi)``: centre ``(x, y) + R(phi) d``, covariance
``R(phi) P R(phi)^T``. A plan made in the map's frame from that estimate and those centres is
driven by tracking the same estimate, so a heading or position error of the estimate moves plan
and landmarks alike; the relative covariance is all that separates the robot from the landmark
(no localisation covariance is added). Which of the two estimates of a landmark the planner uses
is decided in :func:`mrslam.planning.margins.select_relative`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray, IntArray
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle
from mrslam.planning.margins import RelativeEstimates


class RelativeLandmarks:
    """Robot-centric landmark filters (see the module docstring).

    Args:
        sigma_speed_mps, sigma_steer_rad: control noise standard deviations.
        sigma_range_m, sigma_bearing_rad: observation noise standard deviations.
        wheelbase_m: the vehicle's wheelbase [m].
        max_distance_m: landmarks farther than this from the robot are forgotten [m].
    """

    def __init__(self, *, sigma_speed_mps: float, sigma_steer_rad: float, sigma_range_m: float,
                 sigma_bearing_rad: float, wheelbase_m: float, max_distance_m: float) -> None:
        for name, v in (("sigma_speed_mps", sigma_speed_mps), ("sigma_steer_rad", sigma_steer_rad),
                        ("sigma_range_m", sigma_range_m),
                        ("sigma_bearing_rad", sigma_bearing_rad)):
            if not (math.isfinite(v) and v >= 0.0):
                raise InputError(f"RelativeLandmarks: {name} must be finite and >= 0, got {v}")
        if not (math.isfinite(wheelbase_m) and wheelbase_m > 0.0):
            raise InputError(f"RelativeLandmarks: wheelbase_m must be > 0, got {wheelbase_m}")
        if not max_distance_m > 0.0:
            raise InputError(f"RelativeLandmarks: max_distance_m must be > 0, got "
                             f"{max_distance_m}")
        self.control_cov = np.diag([sigma_speed_mps**2, sigma_steer_rad**2])
        # a tiny floor keeps the innovation covariance invertible with noise-free sensors
        self.range_bearing_cov = np.diag([max(sigma_range_m, 1e-6) ** 2,
                                          max(sigma_bearing_rad, 1e-6) ** 2])
        self.wheelbase_m = wheelbase_m
        self.max_distance_m = max_distance_m
        self.rows: IntArray = np.zeros(0, np.int64)
        self.d: FloatArray = np.zeros((0, 2))
        self.P: FloatArray = np.zeros((0, 2, 2))
        self._q = (float(self.control_cov[0, 0]), float(self.control_cov[1, 1]))
        self._inc_xyphi: tuple[float, float, float] = (0.0, 0.0, 0.0)
        # the increment's covariance, upper triangle (xx, xy, xphi, yy, yphi, phiphi)
        self._inc_c: tuple[float, ...] = (0.0,) * 6
        #: incremented by every :meth:`update` (the estimates changed)
        self.version = 0

    def increment(self) -> tuple[FloatArray, FloatArray]:
        """The motion since the last update, ``(dx, dy, dphi)`` in that update's body frame,
        and its covariance ``(3, 3)``."""
        xx, xy, xp, yy, yp, pp = self._inc_c
        return (np.asarray(self._inc_xyphi, dtype=float),
                np.array([[xx, xy, xp], [xy, yy, yp], [xp, yp, pp]]))

    def __len__(self) -> int:
        return int(self.rows.shape[0])

    def predict(self, speed_mps: float, steer_rad: float, dt_s: float) -> None:
        """Accumulate one control period of motion (commanded controls) into the increment.

        ``C' = F_x C F_x^T + F_u Q F_u^T`` in scalar form (this runs every control period):
        ``F_x = I`` but for the heading column ``(a, b, 1)``, ``Q`` diagonal.
        """
        x, y, phi = self._inc_xyphi
        a_ = steer_rad + phi
        ca, sa = math.cos(a_), math.sin(a_)
        vdt = speed_mps * dt_s
        wb = self.wheelbase_m
        self._inc_xyphi = (x + vdt * ca, y + vdt * sa, phi + vdt * math.sin(steer_rad) / wb)
        cxx, cxy, cxp, cyy, cyp, cpp = self._inc_c
        a, b = -vdt * sa, vdt * ca
        # F_x C F_x^T: row/column 0 += a * (row/column 2), row/column 1 += b * (row/column 2)
        nxp, nyp = cxp + a * cpp, cyp + b * cpp
        nxx = cxx + 2.0 * a * cxp + a * a * cpp
        nxy = cxy + a * cyp + b * cxp + a * b * cpp
        nyy = cyy + 2.0 * b * cyp + b * b * cpp
        # F_u Q F_u^T with the columns u = (dt cos, dt sin, dt sin(G)/WB) for the speed and
        # w = (-vdt sin, vdt cos, vdt cos(G)/WB) for the steer
        qv, qg = self._q
        ux, uy, up = dt_s * ca, dt_s * sa, dt_s * math.sin(steer_rad) / wb
        wx, wy, wp = a, b, vdt * math.cos(steer_rad) / wb
        self._inc_c = (nxx + qv * ux * ux + qg * wx * wx, nxy + qv * ux * uy + qg * wx * wy,
                       nxp + qv * ux * up + qg * wx * wp, nyy + qv * uy * uy + qg * wy * wy,
                       nyp + qv * uy * up + qg * wy * wp, cpp + qv * up * up + qg * wp * wp)

    def _flush(self) -> None:
        """Move every landmark into the current body frame and reset the increment."""
        inc, C = self.increment()
        self._inc_xyphi, self._inc_c = (0.0, 0.0, 0.0), (0.0,) * 6
        if not len(self) or (not np.any(inc) and not np.any(C)):
            return
        c, s = math.cos(float(inc[2])), math.sin(float(inc[2]))
        A = np.array([[c, s], [-s, c]])  # R(-dphi)
        dA = np.array([[-s, c], [-c, -s]])  # d R(-dphi) / d dphi
        r = self.d - inc[:2]
        B = np.concatenate([np.broadcast_to(-A, (len(self), 2, 2)),
                            (r @ dA.T)[:, :, None]], axis=2)  # (K, 2, 3)
        self.d = r @ A.T
        P = A @ self.P @ A.T + B @ C @ B.transpose(0, 2, 1)
        self.P = 0.5 * (P + P.transpose(0, 2, 1))

    def update(self, rows: ArrayLike, z: ArrayLike) -> None:
        """Observations ``z (K, 2)`` (range [m], bearing [rad]) of the map rows ``rows (K,)``;
        rows ``< 0`` are ignored."""
        rows_a = np.asarray(rows, dtype=np.int64).reshape(-1)
        zz = np.asarray(z, dtype=float).reshape(-1, 2)
        if rows_a.shape[0] != zz.shape[0]:
            raise InputError(f"RelativeLandmarks.update: {rows_a.shape[0]} rows for "
                             f"{zz.shape[0]} observations")
        self._flush()
        keep = rows_a >= 0
        rows_a, zz = rows_a[keep], zz[keep]
        rows_a, first = np.unique(rows_a, return_index=True)  # one observation per landmark
        zz = zz[first]
        R = self.range_bearing_cov
        pos = {int(r): i for i, r in enumerate(self.rows)}
        old = np.asarray([pos.get(int(r), -1) for r in rows_a], dtype=np.int64)
        seen = old >= 0
        if np.any(seen):
            i = old[seen]
            d, P, zo = self.d[i], self.P[i], zz[seen]
            rng = np.hypot(d[:, 0], d[:, 1])
            r2 = np.maximum(rng**2, 1e-12)
            H = np.empty((i.size, 2, 2))
            H[:, 0, 0], H[:, 0, 1] = d[:, 0] / np.sqrt(r2), d[:, 1] / np.sqrt(r2)
            H[:, 1, 0], H[:, 1, 1] = -d[:, 1] / r2, d[:, 0] / r2
            nu = zo - np.stack([rng, np.arctan2(d[:, 1], d[:, 0])], axis=1)
            nu[:, 1] = wrap_angle(nu[:, 1])
            Ht = H.transpose(0, 2, 1)
            S = H @ P @ Ht + R
            K = np.linalg.solve(S, H @ P).transpose(0, 2, 1)  # P H^T S^-1 (S symmetric)
            self.d[i] = d + np.einsum("kij,kj->ki", K, nu)
            IKH = np.eye(2) - K @ H
            Pn = IKH @ P @ IKH.transpose(0, 2, 1) + K @ R @ K.transpose(0, 2, 1)
            self.P[i] = 0.5 * (Pn + Pn.transpose(0, 2, 1))
        if np.any(~seen):
            zn = zz[~seen]
            c, s = np.cos(zn[:, 1]), np.sin(zn[:, 1])
            G = np.empty((zn.shape[0], 2, 2))
            G[:, 0, 0], G[:, 0, 1] = c, -zn[:, 0] * s
            G[:, 1, 0], G[:, 1, 1] = s, zn[:, 0] * c
            self.rows = np.concatenate([self.rows, rows_a[~seen]])
            self.d = np.concatenate([self.d, zn[:, :1] * np.stack([c, s], axis=1)])
            self.P = np.concatenate([self.P, G @ R @ G.transpose(0, 2, 1)])
        near = np.hypot(self.d[:, 0], self.d[:, 1]) <= self.max_distance_m
        if not np.all(near):
            self.rows, self.d, self.P = self.rows[near], self.d[near], self.P[near]
        self.version += 1

    def in_map_frame(self, pose: ArrayLike) -> RelativeEstimates:
        """The tracked landmarks in the map's frame through the estimated pose ``(3,)``."""
        self._flush()
        p = np.asarray(pose, dtype=float).reshape(-1)
        c, s = math.cos(float(p[2])), math.sin(float(p[2]))
        Rp = np.array([[c, -s], [s, c]])
        return RelativeEstimates(rows=self.rows.copy(), means=p[:2] + self.d @ Rp.T,
                                 covs=Rp @ self.P @ Rp.T)
