"""A smoothing back-end: one robot's poses and landmarks as a GTSAM factor graph (iSAM2).

The graph, in the robot's own frame (its start pose is the origin):

- keyframe poses ``X(k)``: one at every scan and at least every ``keyframe_every`` control steps;
- a prior pinning ``X(0)`` at the start pose (the frame's definition, not a measurement);
- motion factors ``BetweenFactorPose2(X(k), X(k+1))``: the control steps between two keyframes
  composed with the project's own motion models (:func:`mrslam.motion.bicycle.f`, Bailey's
  bicycle; :func:`mrslam.motion.unicycle.unicycle_increment` for odometry), the control noise
  propagated
  through them (``P' = F_x P F_x^T + F_u motion_cov F_u^T``, the EKF prediction started at zero)
  and expressed in the tangent space of the increment, which is GTSAM's ``Pose2`` error;
- landmark factors ``BearingRangeFactor2D(X(k), L(id))`` with the sensor noise
  (:func:`mrslam.slam.models.h` is the same function), optionally robust (Huber, Cauchy).

iSAM2 updates the estimate incrementally at every scan. The latest keyframe's pose is read from
its own marginal in the Bayes tree (``marginalFactor``: its mean and covariance, exact to
rounding), not by back-substituting the whole tree's delta at every scan, which grows with the
trajectory; iSAM2 refreshes the delta itself when its relinearisation check needs it. The
control steps between keyframes are recorded and composed in one pass when the keyframe closes.
The landmark map a robot hands over has its means from the full back-substitution and its
covariances from ``gtsam.Marginals`` over the whole graph: the marginal of each landmark, which
carries the pose uncertainty the map inherited (computed when a map is handed off, cached until
the next update). Per update, GTSAM 4.3's iSAM2 still costs time that grows with the
trajectory, so the per-scan cost is not flat (``benchmarks/bench_wait.py``, webmap driven 6
times): almost all of it is inside ``ISAM2.update``, mostly its relinearisation after the loop
closures (with relinearisation off the update stays ~0.4 ms, but the map is 3x worse), on a floor
that is linear even for a bare pose chain. ``relinearize_skip = 50`` about halves the 6th loop's
cost with maps equal to ~1 mm on webmap; a fixed-lag smoother (GTSAM's, old keyframes
marginalised) is flat but breaks at webmap's loop closures (maps off by metres), so it is not
offered.
Data association: known (the landmark id is the variable key) or unknown
(:meth:`Smoother._associate`): each observation to its nearest landmark by the Mahalanobis
distance on the current marginals (the pose's and the landmark's from iSAM2, the sensor noise,
and the signature's when the noise has a ``signature_cov``), greedily one observation per
landmark, accepted below ``gate_reject``, a new landmark above ``gate_augment`` (between them the
observation is left out); the landmark factors are then robust as ``settings.robust`` says
(Cauchy or Huber bound a wrong match's pull). A new landmark's id is its creation tag, as
FastSLAM's: the index of the observation that made it among every observation given so far.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray, IntArray
from mrslam.config import MapCombineConfig, SmootherConfig
from mrslam.errors import InputError
from mrslam.geometry import compose, rot, wrap_angle, wrap_angle_scalar
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.maps.shape import gauge_free_covariances
from mrslam.motion.bicycle import bicycle_increment_of_steps, compose_step
from mrslam.motion.unicycle import unicycle_increment
from mrslam.slam.association import clearly_nearest
from mrslam.slam.models import FilterNoise, H_m, H_x, g, h

#: the prior that defines the frame: the start pose, to ~micrometres
_PRIOR_SIGMA = 1e-4


def _gtsam() -> Any:
    try:
        import gtsam
    except ImportError:  # pragma: no cover - depends on the install
        raise InputError("the smoother needs GTSAM (a dependency of mrslam): "
                         "pip install 'gtsam>=4.3'") from None
    return gtsam


def compose_jacobians(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Jacobians ``(3, 3)`` of ``compose(a, b)`` with respect to ``a`` and ``b``."""
    c, s = math.cos(a[2]), math.sin(a[2])
    J_a = np.eye(3)
    J_a[0, 2] = -s * b[0] - c * b[1]
    J_a[1, 2] = c * b[0] - s * b[1]
    J_b = np.eye(3)
    J_b[:2, :2] = rot(a[2])
    return J_a, J_b


def to_tangent(delta: FloatArray, cov: FloatArray) -> FloatArray:
    """Covariance of an increment ``delta`` from additive ``(x, y, theta)`` coordinates to its
    own tangent space (GTSAM's ``Pose2`` retraction ``delta * Exp(xi)``): ``A cov A^T`` with
    ``A = diag(R(theta)^T, 1)`` (first order)."""
    A = np.eye(3)
    A[:2, :2] = rot(delta[2]).T
    return A @ cov @ A.T


def from_tangent(pose: FloatArray, cov: FloatArray) -> FloatArray:
    """Inverse of :func:`to_tangent`: a ``Pose2`` marginal into ``(x, y, theta)`` coordinates."""
    A = np.eye(3)
    A[:2, :2] = rot(pose[2])
    return A @ cov @ A.T


@dataclass(eq=False)
class Smoother:
    """Incremental smoothing and mapping of one robot (iSAM2), with the filter's interface:
    :meth:`predict` / :meth:`predict_unicycle` per control step, :meth:`update` per scan,
    :meth:`pose_estimate`, :meth:`landmark_map`.

    ``settings`` is the scenario's ``[smoother]`` table (:class:`mrslam.config.SmootherConfig`).
    Its relinearization defaults are iSAM2's own (above 0.1, checked every 10th update): 0.01 at
    every update gives the same maps on webmap and two_robots, 15x slower.
    """

    noise: FilterNoise
    settings: SmootherConfig = field(default_factory=SmootherConfig)
    association: str = "known"
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: variance added to every motion factor [m^2, m^2, rad^2]: a robot that stands still (or
    #: the nonholonomic lateral direction) has an increment known to numerical precision, which
    #: makes the system too ill-conditioned to solve (1e-8 fails on webmap's long stretches with
    #: one landmark in view: GTSAM's IndeterminateSystemException); 1e-6 is 1 mm per keyframe
    motion_var_floor: float = 1e-6
    #: unknown association: accept the nearest landmark below this Mahalanobis distance
    #: squared (range, bearing and, with a ``signature_cov``, the signature's width; 11.34 is
    #: chi-square(3)'s 99 % quantile), a new landmark above ``gate_augment``
    gate_reject: float = 11.34
    gate_augment: float = 25.0
    #: unknown association: landmarks farther than this from where an observation puts it
    #: are not candidates (bounds the marginals computed per scan) [m]
    candidate_radius_m: float = 30.0
    #: unknown association with a ``signature_cov``: an observation no gate explains is matched
    #: to the nearest landmark within this radius whose signature is compatible (below
    #: ``signature_gate``), if clearly nearer than the next (FastSLAM's signature loop closure,
    #: :func:`mrslam.slam.association.signature_loop_closure`; 0 disables) [m]
    loop_closure_radius_m: float = 15.0
    signature_gate: float = 13.82
    n_keyframes: int = field(init=False, default=1)

    def __post_init__(self) -> None:
        if self.association not in ("known", "unknown"):
            raise InputError("smoother: association must be 'known' or 'unknown', got "
                             f"{self.association!r}")
        if not 0.0 < self.gate_reject <= self.gate_augment:
            raise InputError(f"smoother: need 0 < gate_reject <= gate_augment, got "
                             f"{self.gate_reject} and {self.gate_augment}")
        if not isinstance(self.settings, SmootherConfig):
            raise InputError("smoother: settings must be a mrslam.config.SmootherConfig, got "
                             f"{type(self.settings).__name__}")
        gt = _gtsam()
        self._gt = gt
        params = gt.ISAM2Params()
        params.setRelinearizeThreshold(self.settings.relinearize_threshold)
        params.relinearizeSkip = self.settings.relinearize_skip
        self._isam = gt.ISAM2(params)
        self._X = gt.symbol_shorthand.X
        self._L = gt.symbol_shorthand.L
        R = np.asarray(self.noise.range_bearing_cov, dtype=float)
        # BearingRange's error is (bearing, range)
        base = gt.noiseModel.Gaussian.Covariance(np.array([[R[1, 1], R[1, 0]], [R[0, 1], R[0, 0]]]))
        if self.settings.robust == "huber":
            base = gt.noiseModel.Robust.Create(gt.noiseModel.mEstimator.Huber.Create(
                self.settings.robust_k), base)
        elif self.settings.robust == "cauchy":
            base = gt.noiseModel.Robust.Create(gt.noiseModel.mEstimator.Cauchy.Create(
                self.settings.robust_k), base)
        elif self.settings.robust != "none":
            raise InputError(f"smoother.robust: unknown kind {self.settings.robust!r}")
        self._obs_noise = base
        self._graph = gt.NonlinearFactorGraph()
        self._values = gt.Values()
        x0 = np.asarray(self.initial_pose, dtype=float)
        self._graph.add(gt.PriorFactorPose2(self._X(0), gt.Pose2(*x0),
                                            gt.noiseModel.Isotropic.Sigma(3, _PRIOR_SIGMA)))
        self._values.insert(self._X(0), gt.Pose2(*x0))
        self._k = 0
        self._kf_pose = x0.copy()  # current estimate of X(k)
        self._delta = np.zeros(3)  # motion since X(k), in X(k)'s frame
        self._delta_cov = np.zeros((3, 3))
        self._pending: list[tuple[float, float, float]] = []  # bicycle steps after _delta
        self._pending_mean = (0.0, 0.0, 0.0)  # their composition (the mean only)
        self._steps = 0
        self._kf_cov: tuple[int, FloatArray] | None = None  # (version, X(k)'s marginal)
        self._lm_sig: dict[int, FloatArray] = {}
        self._lm_count: dict[int, int] = {}
        self._map_cache: tuple[int, LandmarkMap] | None = None
        self._version = 0
        #: unknown association: every landmark's estimate (refreshed after each update for
        #: the landmarks it measured), by id
        self._lm_mean: dict[int, FloatArray] = {}
        #: unknown association: each landmark's marginal when it was last computed: (version,
        #: covariance, its largest eigenvalue [m^2]) (:meth:`_marginal`, :meth:`_may_gate`)
        self._lm_marg: dict[int, tuple[int, FloatArray, float]] = {}
        self._next_id = 0
        self.n_ignored = 0

    # ------------------------------------------------------------------ motion
    def predict(self, speed_mps: float, steer_rad: float, dt_s: float) -> None:
        """One bicycle step (the model of :mod:`mrslam.motion.bicycle`). The steps since the
        last keyframe are recorded (their mean composed as they come) and composed with their
        propagated covariance in one pass when the keyframe closes or the covariance is asked
        for (:func:`~mrslam.motion.bicycle.bicycle_increment_of_steps`: equal to one EKF
        prediction per step, to rounding)."""
        v, g, dt = float(speed_mps), float(steer_rad), float(dt_s)
        if not (math.isfinite(v) and math.isfinite(g) and math.isfinite(dt)):
            raise InputError("smoother: controls contain NaN or infinite values")
        self._pending.append((v, g, dt))
        self._pending_mean = compose_step(self._pending_mean, v, g, dt, self.noise.wheelbase_m)
        self._after_step()

    def _fold_pending(self) -> None:
        """Compose the recorded bicycle steps into the increment and its covariance."""
        if not self._pending:
            return
        inc, inc_cov = bicycle_increment_of_steps(self._pending, self.noise.motion_cov,
                                                  self.noise.wheelbase_m)
        self._pending = []
        self._pending_mean = (0.0, 0.0, 0.0)
        self._compose_increment(inc, inc_cov)

    def _compose_increment(self, inc: FloatArray, inc_cov: FloatArray) -> None:
        if not self._delta.any() and not self._delta_cov.any():  # right after a keyframe
            self._delta = np.array([inc[0], inc[1], wrap_angle_scalar(inc[2])])
            self._delta_cov = np.array(inc_cov, dtype=float)
            return
        J_a, J_b = compose_jacobians(self._delta, inc)
        self._delta = compose(self._delta, inc)
        self._delta_cov = J_a @ self._delta_cov @ J_a.T + J_b @ inc_cov @ J_b.T

    def predict_unicycle(self, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike,
                         motion_cov: ArrayLike | None = None) -> FloatArray:
        """``K`` unicycle odometry steps (:func:`unicycle_increment`) composed into the
        increment since the last keyframe; returns their increment."""
        Q = self.noise.motion_cov if motion_cov is None else np.asarray(motion_cov, float)
        inc, inc_cov = unicycle_increment(v_mps, w_radps, dt_s, Q)
        self.predict_increment(inc, inc_cov)
        return inc

    def predict_increment(self, delta: ArrayLike, cov: ArrayLike) -> None:
        """A composed body-frame increment ``(3,)`` with covariance ``(3, 3)`` (any motion
        model's :meth:`~mrslam.motion.MotionModel.increment`) added to the increment since the
        last keyframe."""
        inc, inc_cov = _checked_increment(delta, cov)
        self._fold_pending()
        self._compose_increment(inc, inc_cov)
        self._after_step()

    def _after_step(self) -> None:
        self._steps += 1
        if self._steps >= self.settings.keyframe_every:
            self._keyframe()

    def _keyframe(self) -> None:
        """Close the current increment into a motion factor and a new keyframe pose."""
        if self._steps == 0:
            return
        self._fold_pending()
        gt = self._gt
        cov = to_tangent(self._delta, 0.5 * (self._delta_cov + self._delta_cov.T))
        cov = cov + self.motion_var_floor * np.eye(3)
        k1 = self._k + 1
        self._graph.add(gt.BetweenFactorPose2(self._X(self._k), self._X(k1),
                                              gt.Pose2(*self._delta),
                                              gt.noiseModel.Gaussian.Covariance(cov)))
        self._kf_pose = compose(self._kf_pose, self._delta)
        self._values.insert(self._X(k1), gt.Pose2(*self._kf_pose))
        self._k = k1
        self.n_keyframes += 1
        self._delta = np.zeros(3)
        self._delta_cov = np.zeros((3, 3))
        self._steps = 0

    # ------------------------------------------------------------------ observations
    def update(self, z_range_bearing: ArrayLike, signatures: ArrayLike | None = None,
               ids: ArrayLike | None = None) -> None:
        """Add a scan at a new keyframe and update the estimate (one iSAM2 step).

        Args:
            z_range_bearing: ``(K, 2)`` range [m] and bearing [rad] of each observation.
            signatures: ``(K, 2)`` (width, z) of each observation (averaged per landmark).
            ids: ``(K,)`` the landmark ids (known association).
        """
        z = np.asarray(z_range_bearing, dtype=float).reshape(-1, 2)
        sig = (np.zeros((z.shape[0], 2)) if signatures is None
               else np.asarray(signatures, dtype=float).reshape(-1, 2))
        if not (np.isfinite(z).all() and np.isfinite(sig).all()):
            raise InputError("smoother: observations contain NaN or infinite values")
        if self.association == "unknown":
            lm = self._associate(z, sig if signatures is not None else None)
            keep = lm >= 0
            self.n_ignored += int(np.count_nonzero(~keep))
            z, sig, lm = z[keep], sig[keep], lm[keep]
        else:
            if ids is None:
                raise InputError("smoother: update needs the landmark ids (known association)")
            lm = np.asarray(ids, dtype=np.int64).reshape(-1)
            if lm.shape[0] != z.shape[0]:
                raise InputError(f"smoother: {z.shape[0]} observations but {lm.shape[0]} ids")
        self._keyframe()
        gt = self._gt
        xk = self._X(self._k)
        for (r, b), i, s in zip(z, lm, sig, strict=True):
            key = self._L(int(i))
            self._graph.add(gt.BearingRangeFactor2D(xk, key, gt.Rot2(float(b)), float(r),
                                                    self._obs_noise))
            if int(i) not in self._lm_count:
                if not self._values.exists(key):
                    self._values.insert(key, gt.Point2(*g(self._kf_pose, (r, b))))
                self._lm_count[int(i)] = 0
                self._lm_sig[int(i)] = np.zeros(2)
            n = self._lm_count[int(i)] + 1
            self._lm_count[int(i)] = n
            self._lm_sig[int(i)] += (s - self._lm_sig[int(i)]) / n
        self._flush()
        if self.association == "unknown":
            for i in lm.tolist():
                self._lm_mean[int(i)] = np.asarray(
                    self._isam.calculateEstimatePoint2(self._L(int(i))), dtype=float)

    def _associate(self, z: FloatArray, sig: FloatArray | None) -> IntArray:
        """Unknown association: each observation's landmark id ``(K,)``, a new id for a new
        landmark, -1 for one left out (see the module docstring)."""
        K = z.shape[0]
        out = np.full(K, -1, np.int64)
        ids = np.fromiter(self._lm_mean, np.int64, len(self._lm_mean))
        best = np.full(K, np.inf)
        if ids.size and K:
            x, P = self.pose_estimate()
            means = np.array([self._lm_mean[int(i)] for i in ids.tolist()])
            d2 = self._association_distances(x, P, z, sig, ids, means)
            best = d2.min(axis=1)
            taken: set[int] = set()
            for flat in np.argsort(d2, axis=None).tolist():  # greedy, nearest pairs first
                k, j = divmod(flat, ids.size)
                if d2[k, j] >= self.gate_reject:
                    break
                if out[k] < 0 and j not in taken:
                    out[k] = ids[j]
                    taken.add(j)
            if sig is not None:
                self._signature_loop_closure(x, z, sig, ids, means, best, out, taken)
        new = (out < 0) & (best > self.gate_augment)
        out[new] = self._next_id + np.flatnonzero(new)
        self._next_id += K
        return out

    def _signature_loop_closure(self, x: FloatArray, z: FloatArray, sig: FloatArray,
                                ids: IntArray, means: FloatArray, best: FloatArray,
                                out: IntArray, taken: set[int]) -> None:
        """Match the observations no gate explains (``best`` above ``gate_augment``) to a
        landmark by signature within ``loop_closure_radius_m`` (see the field), in place on
        ``out`` and ``taken``."""
        cov = self.noise.signature_cov
        if cov is None or self.loop_closure_radius_m <= 0:
            return
        var = np.diag(np.asarray(cov, dtype=float))
        n = np.array([self._lm_count[int(i)] for i in ids.tolist()], dtype=float)
        lsig = np.array([self._lm_sig[int(i)] for i in ids.tolist()])
        at = g(x, z)
        for k in np.flatnonzero((out < 0) & (best > self.gate_augment)).tolist():
            gap = np.hypot(*(means - at[k]).T)
            m2 = np.sum((sig[k] - lsig) ** 2 / var, axis=1) / (1.0 + 1.0 / n)
            ok = (gap < self.loop_closure_radius_m) & (m2 < self.signature_gate)
            ok[list(taken)] = False
            if not ok.any():
                continue
            d = np.sort(gap[ok])
            if d.size > 1 and not clearly_nearest(d[0], d[1]):
                continue  # ambiguous
            j = int(np.flatnonzero(ok)[np.argmin(gap[ok])])
            out[k] = ids[j]
            best[k] = self.gate_reject
            taken.add(j)

    def _association_distances(self, x: FloatArray, P: FloatArray, z: FloatArray,
                               sig: FloatArray | None, ids: IntArray, means: FloatArray
                               ) -> FloatArray:
        """Mahalanobis distances squared ``(K, N)`` of the observations ``z`` to the landmarks
        ``ids`` at ``means``: ``v^T S^-1 v`` with ``S = H_x P H_x^T + H_m P_l H_m^T + R``
        (``P`` the pose's marginal, ``P_l`` the landmark's from iSAM2), plus the signature's
        ``(w - w_l)^2 / (var (1 + 1/n_l))`` with a ``signature_cov``; inf beyond
        ``candidate_radius_m``."""
        K, N = z.shape[0], ids.size
        out = np.full((K, N), np.inf)
        at = g(x, z)  # where each observation puts its landmark
        gap = np.hypot(at[:, None, 0] - means[None, :, 0], at[:, None, 1] - means[None, :, 1])
        cand = np.flatnonzero((gap < self.candidate_radius_m).any(axis=0))
        R = np.asarray(self.noise.range_bearing_cov, dtype=float)
        cand = self._may_gate(x, P, z, R, ids, means, gap, cand)
        if cand.size == 0:
            return out
        mu = means[cand]
        Pl = np.array([self._marginal(int(i)) for i in ids[cand].tolist()])
        Hx, Hm = H_x(x, mu), H_m(x, mu)
        S = Hx @ P @ Hx.transpose(0, 2, 1) + Hm @ Pl @ Hm.transpose(0, 2, 1) + R
        Sinv = np.linalg.inv(S)
        v = z[:, None, :] - h(x, mu)[None]
        v[..., 1] = wrap_angle(v[..., 1])
        d2 = np.einsum("kni,nij,knj->kn", v, Sinv, v)
        cov = self.noise.signature_cov
        if sig is not None and cov is not None:
            var = float(np.asarray(cov, dtype=float)[0, 0])
            n = np.array([self._lm_count[int(i)] for i in ids[cand]], dtype=float)
            w = np.array([self._lm_sig[int(i)][0] for i in ids[cand]])
            d2 = d2 + (sig[:, None, 0] - w[None]) ** 2 / (var * (1.0 + 1.0 / n))[None]
        out[:, cand] = np.where(gap[:, cand] < self.candidate_radius_m, d2, np.inf)
        return out

    def _marginal(self, i: int) -> FloatArray:
        """Landmark ``i``'s marginal covariance, reused while it is at most
        ``settings.marginal_refresh_scans - 1`` scans old (1: computed at every scan)."""
        got = self._lm_marg.get(i)
        if got is not None and self._version - got[0] < self.settings.marginal_refresh_scans:
            return got[1]
        P = np.asarray(self._isam.marginalCovariance(self._L(i)), dtype=float)
        self._lm_marg[i] = (self._version, P, float(np.linalg.eigvalsh(P)[-1]))
        return P

    def _may_gate(self, x: FloatArray, P: FloatArray, z: FloatArray, R: FloatArray,
                  ids: IntArray, means: FloatArray, gap: FloatArray, cand: IntArray
                  ) -> IntArray:
        """The candidates whose Mahalanobis distance to some observation may lie below
        ``gate_augment``: the others are left out before their marginals are computed (each
        costs a back-substitution through the whole Bayes tree), which changes no association.

        A lower bound, without the landmark's marginal: in the landmark's polar frame about the
        robot (range ``r`` to the landmark, ``r_z`` the observation's), the innovation mapped
        through ``H_m^-1`` has length at least ``gap * sqrt(min(1, r / r_z))`` (``gap`` the
        distance from where the observation puts the landmark to its mean), and its covariance
        ``H_m^-1 S H_m^-T`` has largest eigenvalue at most ``lam_xy + 2 r |P_xtheta| + r^2
        P_thetatheta + lam_l + R_rr + r^2 R_bb`` (the pose's marginal ``P``, the landmark's
        ``lam_l``). ``lam_l`` is the largest eigenvalue of the landmark's marginal when it was
        last computed, doubled (information only shrinks a marginal; relinearisation may move
        it a little); a landmark never computed is always a candidate."""
        if cand.size == 0:
            return cand
        got = self._lm_marg
        lam_l = np.array([2.0 * got[i][2] if i in got else np.inf for i in ids[cand].tolist()])
        if not np.isfinite(lam_l).any():
            return cand
        r = np.hypot(means[cand, 0] - x[0], means[cand, 1] - x[1])
        lam_xy = float(np.linalg.eigvalsh(P[:2, :2])[-1])
        pose = lam_xy + 2.0 * r * float(np.hypot(P[0, 2], P[1, 2])) + r**2 * P[2, 2]
        bound = pose + lam_l + R[0, 0] + r**2 * R[1, 1]  # (C,)
        shrink = np.minimum(1.0, r[None, :] / np.maximum(z[:, 0:1], 1e-9))  # (K, C)
        lower = gap[:, cand] ** 2 * shrink / bound[None, :]
        return cand[(lower < self.gate_augment).any(axis=0)]

    def _flush(self) -> None:
        if self._graph.size() == 0 and self._values.size() == 0:
            return
        xk = self._X(self._k)
        fresh = self._values.exists(xk)
        theta = self._values.atPose2(xk) if fresh else None
        self._isam.update(self._graph, self._values)
        self._graph = self._gt.NonlinearFactorGraph()
        self._values = self._gt.Values()
        if theta is not None:
            cond = self._isam.marginalFactor(xk)
            p = theta.retract(cond.solve(self._gt.VectorValues()).at(xk))
        else:
            p = self._isam.calculateEstimatePose2(xk)
        self._kf_pose = np.array([p.x(), p.y(), p.theta()])
        self._version += 1

    # ------------------------------------------------------------------ estimates
    def pose_mean(self) -> FloatArray:
        """The current pose ``(3,)``: the latest keyframe's estimate and the increment since."""
        if self._pending:
            return compose(self._kf_pose, compose(self._delta, np.array(self._pending_mean)))
        return compose(self._kf_pose, self._delta)

    def pose_estimate(self) -> tuple[FloatArray, FloatArray]:
        """The current pose ``(3,)`` and its marginal covariance ``(3, 3)`` in ``(x, y, theta)``
        (the keyframe's iSAM2 marginal composed with the increment's covariance)."""
        self._flush()
        self._fold_pending()
        if self._kf_cov is None or self._kf_cov[0] != self._version:
            self._kf_cov = (self._version, from_tangent(
                self._kf_pose, np.asarray(self._isam.marginalCovariance(self._X(self._k)))))
        P = self._kf_cov[1]
        J_a, J_b = compose_jacobians(self._kf_pose, self._delta)
        cov = J_a @ P @ J_a.T + J_b @ self._delta_cov @ J_b.T
        return self.pose_mean(), 0.5 * (cov + cov.T)

    def landmark_map(self, robot_id: int = 0) -> LandmarkMap:
        """Every landmark: the current estimate and its ``gtsam.Marginals`` covariance."""
        self._flush()
        if self._map_cache is not None and self._map_cache[0] == self._version:
            return self._map_cache[1]
        ids = np.array(sorted(self._lm_count), dtype=np.int64)
        if ids.size == 0:
            return LandmarkMap.empty(robot_id)
        gt = self._gt
        est = self._isam.calculateBestEstimate()
        marg = gt.Marginals(self._isam.getFactorsUnsafe(), est)
        means = np.array([est.atPoint2(self._L(int(i))) for i in ids], dtype=float)
        covs = np.array([marg.marginalCovariance(self._L(int(i))) for i in ids], dtype=float)
        covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
        means = means.reshape(-1, 2)
        m = LandmarkMap(ids=ids, means=means, covs=covs,
                        signatures=np.array([self._lm_sig[int(i)] for i in ids]),
                        counts=np.array([self._lm_count[int(i)] for i in ids], np.int64),
                        robot_id=robot_id, meta={"estimator": "smoother"},
                        shape_covs=_shape_covs(gt, marg, [self._L(int(i)) for i in ids], means))
        self._map_cache = (self._version, m)
        return m

    def pose_samples(self) -> FloatArray:
        """The current pose alone ``(1, 3)``."""
        return self.pose_mean()[None]

    def handoff_map(self, combine: MapCombineConfig, robot_id: int) -> LandmarkMap:
        """The map the robot hands over: every landmark with its marginal covariance
        (:meth:`landmark_map`; ``combine`` is for particle filters)."""
        return self.landmark_map(robot_id)

    def handoff_pose(self, combine: MapCombineConfig) -> tuple[FloatArray, FloatArray]:
        """The pose that goes with :meth:`handoff_map`: :meth:`pose_estimate`."""
        return self.pose_estimate()

    def counters(self) -> dict[str, int]:
        """``keyframes``: the poses in the graph; ``ignored`` (unknown association): the
        observations between the gates, left out."""
        out = {"keyframes": self.n_keyframes}
        if self.association == "unknown":
            out["ignored"] = self.n_ignored
        return out

    @property
    def keyframe_index(self) -> int:
        """The latest keyframe's index ``k`` (its pose variable ``X(k)``; 0 the start): a
        horizon of :func:`joint_landmark_map`."""
        return self._k

    def landmarks_until(self, keyframe: int) -> set[int]:
        """The ids of the landmarks measured from keyframes ``0..keyframe``."""
        gt = _gtsam()
        self._flush()
        factors = self._isam.getFactorsUnsafe()
        out: set[int] = set()
        for i in range(factors.size()):
            fac = factors.at(i)
            if isinstance(fac, gt.BearingRangeFactor2D):
                keys = fac.keys()
                if gt.Symbol(keys[0]).index() <= keyframe:
                    out.add(int(gt.Symbol(keys[1]).index()))
        return out

    @property
    def tags_are_ids(self) -> bool:
        """Landmark ids are the true ids (known association), else creation order."""
        return self.association == "known"


def _robot_pose_key(gt: Any, robot_id: int, key: int) -> int:
    """A robot's keyframe key ``X(k)`` as a team-wide key: robot id in the index's upper bits."""
    k = gt.Symbol(key).index()
    return int(gt.symbol("x", (int(robot_id) << 32) | int(k)))


def landmarks_until(estimator: object, keyframe: int) -> set[int]:
    """:meth:`Smoother.landmarks_until` of an estimator that must be a smoother."""
    if not isinstance(estimator, Smoother):
        raise InputError(f"a keyframe horizon needs a smoother, not a {type(estimator).__name__}")
    return estimator.landmarks_until(keyframe)


def _copy_factors(gt: Any, graph: Any, sm: Smoother, r: int, T: FloatArray, is_leader: bool,
                  frame_prior_sigma: tuple[float, float, float], horizon: int | None
                  ) -> dict[int, int]:
    """Robot ``r``'s factors (up to keyframe ``horizon``) into the team's ``graph``: its pose
    keys made team-wide, its start prior kept for the leader and, for a follower, replaced by the
    weak prior at its transform ``T``. Returns, within a horizon, landmark id -> the number of
    its factors kept (empty without one)."""
    factors = sm._isam.getFactorsUnsafe()
    seen: dict[int, int] = {}  # within a horizon: landmark id -> its factors kept
    for i in range(factors.size()):
        fac = factors.at(i)
        if fac is None:
            continue
        keys = fac.keys()
        if horizon is not None and not isinstance(fac, gt.PriorFactorPose2):
            pose_key = keys[1] if isinstance(fac, gt.BetweenFactorPose2) else keys[0]
            if gt.Symbol(pose_key).index() > horizon:
                continue
            if isinstance(fac, gt.BearingRangeFactor2D):
                lid = int(gt.Symbol(keys[1]).index())
                seen[lid] = seen.get(lid, 0) + 1
        if isinstance(fac, gt.PriorFactorPose2):
            if is_leader:
                graph.add(gt.PriorFactorPose2(_robot_pose_key(gt, r, keys[0]), fac.prior(),
                                              fac.noiseModel()))
            else:
                p0 = fac.prior()
                graph.add(gt.PriorFactorPose2(
                    _robot_pose_key(gt, r, keys[0]),
                    gt.Pose2(*compose(T, np.array([p0.x(), p0.y(), p0.theta()]))),
                    gt.noiseModel.Diagonal.Sigmas(np.asarray(frame_prior_sigma, float))))
        elif isinstance(fac, gt.BetweenFactorPose2):
            graph.add(gt.BetweenFactorPose2(_robot_pose_key(gt, r, keys[0]),
                                            _robot_pose_key(gt, r, keys[1]),
                                            fac.measured(), fac.noiseModel()))
        elif isinstance(fac, gt.BearingRangeFactor2D):
            z = fac.measured()
            graph.add(gt.BearingRangeFactor2D(_robot_pose_key(gt, r, keys[0]), keys[1],
                                              z.bearing(), z.range(), fac.noiseModel()))
        else:
            raise InputError(f"joint map: robot {r}'s graph holds a "
                             f"{type(fac).__name__}, which it does not know")
    return seen


def joint_landmark_map(estimators: Mapping[int, object], transforms: dict[int, FloatArray],
                       leader_id: int,
                       frame_prior_sigma: tuple[float, float, float] = (1.0, 1.0, 0.5),
                       horizons: Mapping[int, int] | None = None) -> LandmarkMap:
    """The team's landmarks from one factor graph of every merged robot (leader frame).

    Each robot's smoother graph (motion and landmark factors) goes into one graph: keyframe
    keys become per robot, landmark keys stay the landmark id (known association: the same
    landmark is one variable for every robot that measured it), and only the leader's prior
    is kept (it defines the frame). A follower's frame is tied to the leader's by the shared
    landmarks: its accepted transform places its initial values and, with a weak prior
    (``frame_prior_sigma``, 1 m and 0.5 rad), keeps a follower that shares fewer than two
    landmarks with the others solvable (otherwise its frame could turn freely about one shared
    landmark); with shared landmarks, whose information on the frame is centimetres, the prior
    moves the map by a fraction ``(sigma_frame / sigma_prior)^2`` of the transform's error. A
    Levenberg-Marquardt batch solve and ``gtsam.Marginals`` give each landmark's mean and
    covariance with every robot's evidence counted once and the correlations between robots
    (common poses, common landmarks) kept, which fusing the robots' marginals one by one
    (eq. 12-13) cannot: their maps are not independent.

    Args:
        estimators: robot id -> that robot's estimator (the leader's among them); the
            robots whose estimator is a :class:`Smoother` take part.
        transforms: follower id -> ``(3,)`` accepted ``T_leader_follower``; followers without
            one are left out.
        leader_id: the robot whose frame the map is in.
        frame_prior_sigma: the weak prior on a follower's start pose at its transform
            ``(x [m], y [m], heading [rad])`` in the follower's start frame.
        horizons: robot id -> the last keyframe (:attr:`Smoother.keyframe_index`) whose evidence
            counts: a robot's motion and landmark factors after it are left out, as are the
            landmarks only they measured (the map a follower handed off at its last merged
            rendezvous, not what it measured after); a robot not named: its whole graph.

    Raises:
        InputError: the leader has no smoother, or a graph holds a factor type it does not know.
    """
    smoothers = {r: e for r, e in estimators.items() if isinstance(e, Smoother)}
    if leader_id not in smoothers:
        raise InputError(f"joint map: the leader {leader_id} has no smoother")
    gt = _gtsam()
    graph = gt.NonlinearFactorGraph()
    values = gt.Values()
    counts: dict[int, int] = {}
    sigs: dict[int, FloatArray] = {}
    for r, sm in smoothers.items():
        if r != leader_id and r not in transforms:
            continue
        T = np.zeros(3) if r == leader_id else np.asarray(transforms[r], dtype=float)
        sm._flush()
        est = sm._isam.calculateEstimate()
        horizon = None if horizons is None else horizons.get(r)
        seen = _copy_factors(gt, graph, sm, r, T, r == leader_id, frame_prior_sigma, horizon)
        for k in range((sm._k if horizon is None else min(sm._k, horizon)) + 1):
            p = est.atPose2(sm._X(k))
            values.insert(_robot_pose_key(gt, r, sm._X(k)),
                          gt.Pose2(*compose(T, np.array([p.x(), p.y(), p.theta()]))))
        for lid, n in (sm._lm_count if horizon is None else seen).items():
            key = sm._L(int(lid))
            if not values.exists(key):
                xy = compose(T, np.array([*est.atPoint2(key), 0.0]))[:2]
                values.insert(key, gt.Point2(*xy))
            m = counts.get(lid, 0)
            sigs[lid] = (m * sigs.get(lid, np.zeros(2)) + n * sm._lm_sig[lid]) / max(m + n, 1)
            counts[lid] = m + n
    ids = np.array(sorted(counts), dtype=np.int64)
    if ids.size == 0:
        return LandmarkMap.empty(leader_id)
    est = gt.LevenbergMarquardtOptimizer(graph, values, gt.LevenbergMarquardtParams()).optimize()
    marg = gt.Marginals(graph, est)
    L = gt.symbol_shorthand.L
    means = np.array([est.atPoint2(L(int(i))) for i in ids], dtype=float).reshape(-1, 2)
    covs = np.array([marg.marginalCovariance(L(int(i))) for i in ids], dtype=float)
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    return LandmarkMap(ids=ids, means=means, covs=covs,
                       signatures=np.array([sigs[int(i)] for i in ids]),
                       counts=np.array([counts[int(i)] for i in ids], np.int64),
                       robot_id=leader_id, meta={"estimator": "smoother", "map": "joint"},
                       shape_covs=_shape_covs(gt, marg, [L(int(i)) for i in ids], means))


def _shape_covs(gt: Any, marg: Any, keys: list[int], means: FloatArray) -> FloatArray:
    """The landmarks' shape covariances (:func:`mrslam.maps.shape.gauge_free_covariances`) from
    their joint marginal; ``keys`` in increasing order (GTSAM orders a joint marginal by key)."""
    if sorted(keys) != list(keys):
        raise InputError("shape covariances: landmark keys must be in increasing order")
    joint = np.asarray(marg.jointMarginalCovariance(gt.KeyVector(keys)).fullMatrix(), float)
    return gauge_free_covariances(means, 0.5 * (joint + joint.T))



def _checked_increment(delta: ArrayLike, cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
    d = np.asarray(delta, dtype=float)
    c = np.asarray(cov, dtype=float)
    if d.shape != (3,) or c.shape != (3, 3):
        raise InputError(f"predict_increment: expected a (3,) increment and a (3, 3) "
                         f"covariance, got {d.shape} and {c.shape}")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(c))):
        raise InputError("predict_increment: the increment or its covariance is not finite")
    return d, c
