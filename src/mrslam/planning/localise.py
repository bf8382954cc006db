"""EKF localisation on a landmark map (the robot's pose in the map's frame, for closed-loop drives).

State: the pose ``(x [m], y [m], heading [rad])`` in the map's frame with covariance ``pose_cov``
``(3, 3)``. The map is fixed; each landmark's position covariance is added to the observation
noise (``S = H_x P H_x^T + H_m P_l H_m^T + range_bearing_cov``), so an uncertain landmark pulls
the pose less.

- ``predict``: Bailey's bicycle model (:func:`mrslam.motion.bicycle.f`, ``F_x``, ``F_u``, in scalar
  form) with the commanded controls; the control noise ``diag(sigma_speed^2, sigma_steer^2)``
  enters through ``F_u``.
- ``update``: every observation is associated with one map landmark, either by its id (known
  association: ``id_to_index`` maps a sensor id to a map row) or by nearest neighbour
  (smallest Mahalanobis distance among the map landmarks within sensor range, accepted below the
  chi-square gate ``gate`` unless a second landmark is inside the gate too). All accepted
  observations update the pose jointly (one stacked Kalman update, Joseph form). Observations
  without a landmark are returned to the caller (:class:`Association`), which may treat them as
  new obstacles.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from mrslam.arrays import FloatArray, IntArray
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle, wrap_angle_scalar
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.slam.models import H_m, H_x, h


@dataclass(frozen=True)
class Association:
    """Outcome of one :meth:`EkfLocaliser.update`.

    Attributes:
        map_index: ``(K,)`` the map row of each observation, ``-1`` when none was accepted.
        used: number of observations that updated the pose.
    """

    map_index: IntArray
    used: int


class EkfLocaliser:
    """Pose EKF against a fixed landmark map (see the module docstring).

    Args:
        landmarks: the map (means and covariances in the map's frame).
        pose: initial pose estimate ``(3,)`` in the map's frame.
        pose_cov: initial covariance ``(3, 3)``.
        sigma_speed_mps, sigma_steer_rad: control noise standard deviations.
        sigma_range_m, sigma_bearing_rad: observation noise standard deviations.
        wheelbase_m: the vehicle's wheelbase.
        id_to_index: known association (sensor id -> map row); ``None`` for nearest neighbour.
        gate: chi-square gate (2 degrees of freedom) of a nearest-neighbour association.
        max_range_m: sensor range, bounds the nearest-neighbour candidates.
    """

    def __init__(self, landmarks: LandmarkMap, pose: FloatArray, pose_cov: FloatArray, *,
                 sigma_speed_mps: float, sigma_steer_rad: float, sigma_range_m: float,
                 sigma_bearing_rad: float, wheelbase_m: float,
                 id_to_index: Mapping[int, int] | None = None, gate: float = 9.21,
                 max_range_m: float = 30.0) -> None:
        mu = np.asarray(pose, dtype=float).reshape(-1)
        P = np.asarray(pose_cov, dtype=float)
        if mu.shape != (3,) or not np.all(np.isfinite(mu)):
            raise InputError(f"EkfLocaliser: pose must be a finite (3,), got {pose!r}")
        if P.shape != (3, 3) or not np.all(np.isfinite(P)):
            raise InputError(f"EkfLocaliser: pose_cov must be a finite (3, 3), got {P.shape}")
        self.landmarks = landmarks
        self.pose = mu.copy()
        self.pose_cov = 0.5 * (P + P.T)
        self.control_cov = np.diag([sigma_speed_mps**2, sigma_steer_rad**2])
        # a tiny floor keeps S invertible with noise-free sensors
        self.range_bearing_cov = np.diag([max(sigma_range_m, 1e-6) ** 2,
                                          max(sigma_bearing_rad, 1e-6) ** 2])
        self.wheelbase_m = wheelbase_m
        self.id_to_index = None if id_to_index is None else dict(id_to_index)
        self.gate = gate
        self.max_range_m = max_range_m
        self._tree = cKDTree(landmarks.means) if len(landmarks) else None

    def refresh(self) -> None:
        """Rebuild the nearest-neighbour index after ``landmarks`` was replaced."""
        lm = self.landmarks
        self._tree = cKDTree(lm.means) if len(lm) else None

    def predict(self, speed_mps: float, steer_rad: float, dt_s: float) -> None:
        """Propagate the pose and its covariance by one control period."""
        # scalar forms of f, F_x and F_u (mrslam.motion.bicycle): this runs every control period
        x, y, phi = (float(v) for v in self.pose)
        a = steer_rad + phi
        ca, sa = math.cos(a), math.sin(a)
        vdt = speed_mps * dt_s
        Fx = np.array([[1.0, 0.0, -vdt * sa], [0.0, 1.0, vdt * ca], [0.0, 0.0, 1.0]])
        Fu = np.array([[dt_s * ca, -vdt * sa], [dt_s * sa, vdt * ca],
                       [dt_s * math.sin(steer_rad) / self.wheelbase_m,
                        vdt * math.cos(steer_rad) / self.wheelbase_m]])
        phi_new = phi + vdt * math.sin(steer_rad) / self.wheelbase_m
        self.pose = np.array([x + vdt * ca, y + vdt * sa,
                              wrap_angle_scalar(phi_new)])
        self.pose_cov = Fx @ self.pose_cov @ Fx.T + Fu @ self.control_cov @ Fu.T

    def _associate(self, z: FloatArray, ids: IntArray | None) -> IntArray:
        k = z.shape[0]
        idx = np.full(k, -1, np.int64)
        if k == 0 or self._tree is None:
            return idx
        if self.id_to_index is not None and ids is not None:
            for i, lid in enumerate(np.asarray(ids, dtype=np.int64)):
                idx[i] = self.id_to_index.get(int(lid), -1)
            return idx
        cand = np.asarray(self._tree.query_ball_point(self.pose[:2], self.max_range_m + 5.0),
                          dtype=np.int64)
        if cand.size == 0:
            return idx
        lm = self.landmarks.means[cand]
        zhat = h(self.pose, lm)  # (C, 2)
        Hx, Hm = H_x(self.pose, lm), H_m(self.pose, lm)
        S = (Hx @ self.pose_cov @ Hx.transpose(0, 2, 1)
             + Hm @ self.landmarks.covs[cand] @ Hm.transpose(0, 2, 1) + self.range_bearing_cov)
        Sinv = np.linalg.inv(S)  # (C, 2, 2)
        nu = z[:, None, :] - zhat[None, :, :]  # (K, C, 2)
        nu[..., 1] = wrap_angle(nu[..., 1])
        d2 = np.einsum("kci,cij,kcj->kc", nu, Sinv, nu)
        best = np.argmin(d2, axis=1)
        ok = d2[np.arange(k), best] < self.gate
        if d2.shape[1] > 1:  # ambiguous: a second landmark inside the gate too
            second = np.partition(d2, 1, axis=1)[:, 1]
            ok &= second >= self.gate
        idx[ok] = cand[best[ok]]
        return idx

    def update(self, z: FloatArray, ids: IntArray | None = None) -> Association:
        """Correct the pose with observations ``z (K, 2)`` (range [m], bearing [rad])."""
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        idx = self._associate(z, ids)
        use = np.flatnonzero(idx >= 0)
        if use.size == 0:
            return Association(idx, 0)
        lm = self.landmarks.means[idx[use]]
        nu = z[use] - h(self.pose, lm)
        nu[:, 1] = wrap_angle(nu[:, 1])
        Hx = H_x(self.pose, lm)  # (U, 2, 3)
        Hm = H_m(self.pose, lm)
        R_blocks = Hm @ self.landmarks.covs[idx[use]] @ Hm.transpose(0, 2, 1) + (
            self.range_bearing_cov)
        u = use.size
        H = Hx.reshape(2 * u, 3)
        R = np.zeros((2 * u, 2 * u))
        for i in range(u):
            R[2 * i:2 * i + 2, 2 * i:2 * i + 2] = R_blocks[i]
        P = self.pose_cov
        S = H @ P @ H.T + R
        K = np.linalg.solve(S, H @ P).T  # (3, 2U)
        self.pose = self.pose + K @ nu.reshape(-1)
        self.pose[2] = wrap_angle_scalar(self.pose[2])
        IKH = np.eye(3) - K @ H
        self.pose_cov = IKH @ P @ IKH.T + K @ R @ K.T
        return Association(idx, int(u))


def id_association(sources: tuple[Mapping[int, int], ...], robot_ids: list[int] | None = None
                   ) -> dict[int, int]:
    """Known association for a merged map: sensor (true) landmark id -> global map row.

    Under known association every robot's local landmark ids are the true ids, so each source
    entry ``robot -> local id`` names the true landmark behind a global row. ``robot_ids``
    restricts the sources used (all robots when ``None``). When two rows claim one id, the first
    wins.
    """
    out: dict[int, int] = {}
    for row, src in enumerate(sources):
        for rid, lid in src.items():
            if robot_ids is None or rid in robot_ids:
                out.setdefault(int(lid), row)
    return out
