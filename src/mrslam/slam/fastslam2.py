"""FastSLAM 2.0, vectorised over particles.

The algorithm follows Montemerlo's FastSLAM 2.0 as Tim Bailey implements it
(``fastslam2_sim.m``), which the paper uses:

1. **Prediction** (every control step): each particle's pose mean is moved with the noisy
   controls and its pose covariance grows, ``P = F_x P F_x^T + F_u motion_cov F_u^T``.
2. **Proposal** (every observation step): for each re-observed landmark in turn, a sequential EKF
   update of the particle's pose mean and covariance, relinearised at the updated mean; then one
   sample from that Gaussian. Particles that re-observe nothing sample from the prediction.
3. **Weights**: ``w *= p(z | x_s, m) p(x_s | x_{t-1}, u) / q(x_s)``, in log form.
4. **Landmark updates**: EKF updates of the re-observed landmarks at the sampled pose, and
   initialisation of new landmarks through the inverse sensor model ``g`` with covariance
   ``G_z range_bearing_cov G_z^T``.
5. **Resampling**: systematic, when ``N_eff < resample_threshold * M``.

Data association is known (observations carry landmark ids) or unknown: per particle, nearest
neighbour by normalised innovation squared, accepted below ``gate_reject`` and a new landmark
above ``gate_augment`` (between the two the observation is ignored). Under known association a
re-observation is still chi-square gated (:meth:`FastSlam2._gate_known`), so an outlier of a
known id is dropped instead of pulling the pose and the landmark. Under unknown association
an observation that a particle explains by a new landmark (or ignores) contributes the constant
likelihood ``p0`` of an innovation at the ``gate_augment`` boundary.

Spurious landmarks (unknown association, ``drop_misses > 0``): Montemerlo's landmark existence
in counting form. Each landmark counts the scans in which it was in view (within
``view_range_m`` and ``view_half_angle_rad`` of the predicted pose) while no observation of the
scan came near it (every NIS above ``gate_augment``) and it was not matched; a particle drops it
once those misses reach ``drop_misses`` times its observations, i.e. the log-odds of existence
``count - misses / drop_misses`` fell to zero. A detection seen once and never again is dropped
after ``drop_misses`` such scans; a tree seen ``n`` times survives ``n drop_misses`` of them.
Per particle, vectorised (:meth:`FastSlam2._count_misses`,
:meth:`~mrslam.slam.particles.ParticleSet.remove_landmarks`).

State layout (arrays, see :class:`~mrslam.slam.particles.ParticleSet`): no per-particle objects
and no Python loop over particles; the only Python loop is over the few observations of a step
(the sequential proposal). Landmark storage grows by doubling as landmarks are found. Under known
association (the default proposal) a scan, a prediction, a resampling and the pose estimate each
run as one call into the compiled kernels of :mod:`mrslam.slam._kernels` (driven by
:mod:`mrslam.slam.compiled`); the NumPy code is their reference (``compiled=False``) and the path
for everything else.

This module is the filter: :class:`FastSlam2` runs the steps in order (:meth:`FastSlam2.predict`,
:meth:`FastSlam2.update`: associate, propose, sample, weigh, update landmarks, add new ones,
resample). The pieces live beside it: the motion models in :mod:`mrslam.motion`, the particle set
in :mod:`mrslam.slam.particles`, data association in :mod:`mrslam.slam.association`, the NumPy
EKF steps in :mod:`mrslam.slam.particle_ekf` and their small linear algebra in
:mod:`mrslam.slam._linalg`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.arrays import FloatArray, IntArray
from mrslam.config import MapCombineConfig
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle, wrap_angle_fast
from mrslam.maps import LandmarkMap, handoff_map
from mrslam.motion.bicycle import bicycle_increment_of_steps, compose_step
from mrslam.motion.unicycle import unicycle_increment
from mrslam.slam import particle_ekf
from mrslam.slam._linalg import (
    _LOG_2PI,
    POSE_RESET_VAR,
    Sym3,
    _chol3,
    _lower3_mul,
    _lower3_solve,
)
from mrslam.slam.association import (
    IGNORE,
    NEW,
    Matches,
    count_misses,
    in_view_unmatched,
    known_gate,
    known_row,
    nearest_neighbour,
    one_observation_per_landmark,
    signature_loop_closure,
)
from mrslam.slam.compiled import kernels, known_scan
from mrslam.slam.models import FilterNoise
from mrslam.slam.particles import BLOCK, ParticleSet, _morton_order
from mrslam.slam.resampling import effective_sample_size, systematic_resample

log = logging.getLogger(__name__)



#: new landmarks initialised per batch (bounds the temporaries of a large first scan)
_ADD_CHUNK = 1 << 12


@dataclass
class StepInfo:
    """What one observation step did (for logging and tests)."""

    n_observations: int
    n_reobserved: int
    n_new: int
    resampled: bool
    n_eff: float


@dataclass
class FastSlam2:
    """FastSLAM 2.0 filter for one robot, in the robot's own frame.

    Args:
        n_particles: ``M``.
        noise: the filter's noise models.
        rng: the generator for every draw the filter makes.
        association: ``"known"`` (observations carry ids) or ``"unknown"``.
        resample_threshold: resample when ``N_eff < resample_threshold * M``.
        gate_reject, gate_augment: normalised-innovation-squared gates (unknown association).
        initial_pose: the start pose, by default the frame's origin.
        relinearise: build the proposal as Bailey does, one EKF update per re-observed landmark
            relinearised at the updated pose (a Python loop over the observations of a scan);
            by default all re-observed landmarks update the pose at once, linearised at the
            predicted pose, which equals the sequential EKF updates with that linearisation.
        loop_closure_radius_m, signature_gate: signature loop closure of unknown association
            (see :meth:`_signature_loop_closure`; radius 0 disables it); 13.82 is the 99.9 %
            quantile of a chi-square with 2 degrees of freedom.
        known_gate_probability: chi-square(2) probability of the gate on known-id
            re-observations (:meth:`_gate_known`); 1 disables it.
        weighting: ``"sampled"`` (Bailey's ``fastslam2_sim``): ``w *= p(z | x_s) p(x_s) / q(x_s)``
            at the sampled pose; ``"marginal"`` (Montemerlo's FastSLAM 2.0): ``w *=`` the
            re-observations' likelihood with the pose marginalised under its prediction,
            ``N(z; h(x_pred), H_x Pv H_x^T + H_m P H_m^T + R)``, the same expectation with less
            variance.
        drop_misses: unknown association: drop a landmark once the scans in which it was in
            view with no observation near it reach ``drop_misses`` times its observations (see
            the module docstring; 0 disables).
        view_range_m, view_half_angle_rad: the view a miss is counted in: range [m] and half the
            field of view [rad] about the heading.
        compiled: run the hot path (prediction, the known-id gate, proposal, sampling,
            weights and landmark updates of known association, the pose estimate) in the
            compiled kernels of :mod:`mrslam.slam._kernels`, which agree with the NumPy code to
            rounding; False keeps every step in NumPy (the reference implementation).
    """

    n_particles: int
    noise: FilterNoise
    rng: np.random.Generator
    association: str = "known"
    resample_threshold: float = 0.75
    gate_reject: float = 4.0
    gate_augment: float = 25.0
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    relinearise: bool = False
    weighting: str = "sampled"
    loop_closure_radius_m: float = 15.0
    signature_gate: float = 13.82
    known_gate_probability: float = 0.999
    drop_misses: int = 0
    view_range_m: float = math.inf
    view_half_angle_rad: float = math.pi
    compiled: bool = True
    _ps: ParticleSet = field(init=False)
    _pending: list[tuple[float, float, float]] = field(init=False, default_factory=list)
    #: the pending steps composed into one body-frame increment (x, y, phi), kept as they come
    _pending_delta: tuple[float, float, float] = field(init=False, default=(0.0, 0.0, 0.0))
    #: (weights, poses, the weighted sums of x, y, cos phi and sin phi) for
    #: :meth:`pending_pose_mean`, dropped whenever the poses may change
    _mean_sums: tuple[FloatArray, FloatArray, float, float, float, float] | None = field(
        init=False, default=None, repr=False)
    _slot_of_id: dict[int, int] = field(init=False, default_factory=dict)
    _next_tag: int = field(init=False, default=0)
    _log_p0: float = field(init=False, default=0.0)
    n_resamples: int = field(init=False, default=0)
    #: (log-weights, their weights) for :meth:`pose_mean`
    _weights_of: tuple[FloatArray, FloatArray] | None = field(init=False, default=None)
    #: known-id re-observations rejected by :meth:`_gate_known`
    n_gated: int = field(init=False, default=0)
    #: landmarks dropped as spurious, summed over the particles
    n_dropped: int = field(init=False, default=0)
    #: the landmarks each particle had in view unmatched at this scan's association, (M, C)
    _missed: NDArray[np.bool_] | None = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        if self.weighting not in ("sampled", "marginal"):
            raise InputError(f"weighting must be 'sampled' or 'marginal', got {self.weighting!r}")
        if self.association not in ("known", "unknown"):
            raise InputError(f"association must be 'known' or 'unknown', got {self.association!r}")
        if self.n_particles < 1:
            raise InputError(f"n_particles must be >= 1, got {self.n_particles}")
        if not 0.0 < self.known_gate_probability <= 1.0:
            raise InputError(f"known_gate_probability must be in (0, 1], got "
                             f"{self.known_gate_probability}")
        R = np.asarray(self.noise.range_bearing_cov, dtype=float)
        Q = np.asarray(self.noise.motion_cov, dtype=float)
        if R.shape != (2, 2) or Q.shape != (2, 2):
            raise InputError("motion_cov and range_bearing_cov must be 2x2")
        if self.drop_misses < 0:
            raise InputError(f"drop_misses must be >= 0, got {self.drop_misses}")
        if self.drop_misses and self.association != "unknown":
            raise InputError("drop_misses: dropping spurious landmarks needs association "
                             "'unknown' (known ids are never spurious)")
        if not (self.view_range_m > 0 and 0 < self.view_half_angle_rad <= math.pi):
            raise InputError(f"view_range_m must be > 0 and view_half_angle_rad in (0, pi], got "
                             f"{self.view_range_m} and {self.view_half_angle_rad}")
        self._ps = ParticleSet.create(self.n_particles, self.initial_pose)
        # likelihood of an observation explained by a new landmark: a Gaussian innovation with the
        # sensor covariance at the augment gate
        det_R = max(float(np.linalg.det(R)), 1e-300)
        self._log_p0 = -0.5 * self.gate_augment - _LOG_2PI - 0.5 * math.log(det_R)
        if self.compiled:
            kernels()  # loaded (or compiled, said so) now, before the run's first tick

    # ------------------------------------------------------------------ prediction
    @property
    def particles(self) -> ParticleSet:
        """The particle set, with every control step given so far applied."""
        self._predict_pending()
        self._mean_sums = None  # the caller may change the poses
        return self._ps

    def predict(self, speed_mps: float, steer_rad: float, dt_s: float) -> None:
        """Move every particle's pose mean with the controls and grow its covariance.

        The bicycle model (Bailey's ``predict_true``) with wheelbase ``WB``::

            x' = x + V dt cos(G + phi),  y' = y + V dt sin(G + phi),  phi' = phi + V dt sin(G) / WB
            P' = F_x P F_x^T + F_u motion_cov F_u^T

        Control steps are recorded and applied together, composed exactly
        (:func:`mrslam.motion.bicycle.bicycle_increment`), when the particles are next needed
        (the next :meth:`update` or a read of :attr:`particles`); the result equals one EKF
        prediction per step.
        """
        v, g, dt = float(speed_mps), float(steer_rad), float(dt_s)
        if not (math.isfinite(v) and math.isfinite(g) and math.isfinite(dt)):
            raise InputError("controls contain NaN or infinite values")
        self._pending.append((v, g, dt))
        self._pending_delta = compose_step(self._pending_delta, v, g, dt, self.noise.wheelbase_m)

    def _predict_pending(self) -> None:
        """Apply the control steps recorded by :meth:`predict`, composed into one increment."""
        if not self._pending:
            return
        steps = self._pending
        self._pending = []
        self._pending_delta = (0.0, 0.0, 0.0)
        delta, S = bicycle_increment_of_steps(steps, self.noise.motion_cov,
                                              self.noise.wheelbase_m)
        self._apply_increment(delta, S)

    def pending_pose_mean(self, weights: FloatArray) -> FloatArray:
        """Weighted mean pose ``(3,)`` of the particles with the pending control steps applied,
        without applying them (every particle moves by the same body-frame increment, so the
        mean follows from the weighted sums of the particles' positions and headings)."""
        ps = self._ps
        dx, dy, dth = self._pending_delta  # composed in the body frame as the steps came
        sums = self._mean_sums
        if sums is None or sums[0] is not weights or sums[1] is not ps.pose:
            w = np.asarray(weights, dtype=float)
            sums = (weights, ps.pose, float(w @ ps.pose[:, 0]), float(w @ ps.pose[:, 1]),
                    float(w @ np.cos(ps.pose[:, 2])), float(w @ np.sin(ps.pose[:, 2])))
            self._mean_sums = sums
        _, _, wx, wy, wc, ws = sums
        out = np.empty(3)
        out[0] = wx + wc * dx - ws * dy
        out[1] = wy + ws * dx + wc * dy
        ch, sh = math.cos(dth), math.sin(dth)
        out[2] = math.atan2(ws * ch + wc * sh, wc * ch - ws * sh)
        return out

    def predict_unicycle(self, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike,
                         motion_cov: ArrayLike | None = None) -> FloatArray:
        """Move every particle with measured odometry ``(v, w)`` (unicycle model); returns the
        composed increment ``delta``.

        Scalars are one step of :func:`mrslam.motion.unicycle.unicycle_f`; arrays ``(K,)`` are
        ``K`` consecutive steps, composed exactly
        (:func:`mrslam.motion.unicycle.unicycle_increment`) into one body-frame increment
        ``delta`` with covariance ``S`` and applied at once, which equals ``K`` single-step
        calls::

            x' = x (+) delta,   P' = J_1 P J_1^T + J_2 S J_2^T
            J_1 = [[1, 0, -(R delta)_y], [0, 1, (R delta)_x], [0, 0, 1]],  J_2 = diag(R(phi), 1)

        For one step ``J_1 = F_x`` and ``J_2 S J_2^T = F_u motion_cov F_u^T``.

        Args:
            v_mps: forward velocity [m/s], scalar or ``(K,)``.
            w_radps: angular velocity [rad/s], scalar or ``(K,)``.
            dt_s: duration of each step [s], scalar or ``(K,)``.
            motion_cov: ``(2, 2)`` per-step (v, w) covariance; default ``noise.motion_cov``.
        """
        Q = self.noise.motion_cov if motion_cov is None else np.asarray(motion_cov, dtype=float)
        if np.shape(Q) != (2, 2):
            raise InputError("motion_cov must be 2x2")
        delta, S = unicycle_increment(v_mps, w_radps, dt_s, Q)
        if not self.compiled and not (np.isfinite(delta).all() and np.isfinite(S).all()):
            raise InputError("odometry contains NaN or infinite values")
        self._predict_pending()
        self._apply_increment(delta, S)  # (compiled: checks that both are finite first)
        return delta

    def predict_increment(self, delta: ArrayLike, cov: ArrayLike) -> None:
        """Move every particle by a composed body-frame increment ``delta`` ``(3,)`` with
        covariance ``cov`` ``(3, 3)`` (any motion model's
        :meth:`~mrslam.motion.MotionModel.increment`), as :meth:`predict_unicycle` does with the
        unicycle's."""
        d = np.asarray(delta, dtype=float)
        S = np.asarray(cov, dtype=float)
        if d.shape != (3,) or S.shape != (3, 3):
            raise InputError(f"predict_increment: expected a (3,) increment and a (3, 3) "
                             f"covariance, got {d.shape} and {S.shape}")
        if not self.compiled and not (np.isfinite(d).all() and np.isfinite(S).all()):
            raise InputError("odometry contains NaN or infinite values")
        self._predict_pending()
        self._apply_increment(d, S)  # (compiled: checks that both are finite first)

    def _apply_increment(self, delta: FloatArray, S: FloatArray) -> None:
        """``x' = x (+) delta``, ``P' = J_1 P J_1^T + J_2 S J_2^T`` for a body-frame increment
        ``delta`` ``(3,)`` with covariance ``S`` (see :meth:`predict_unicycle`)."""
        ps = self._ps
        self._mean_sums = None
        if self.compiled:
            pcov, ok = kernels().apply_increment(ps.contiguous_pose(), ps._pcov,
                                                 np.asarray(delta, dtype=float),
                                                 np.asarray(S, dtype=float))
            if not ok:
                raise InputError("odometry contains NaN or infinite values")
            ps._pcov = pcov
            return
        particle_ekf.apply_increment(ps, delta, S)

    # ------------------------------------------------------------------ association
    def _associate(self, z: FloatArray, ids: IntArray | None,
                   sig: FloatArray | None = None) -> IntArray:
        """Slot of each observation in each particle, ``(M, K)``; ``NEW`` or ``IGNORE`` else."""
        ps = self.particles
        M = ps.n_particles
        K = z.shape[0]
        if self.association == "known":
            return self._associate_known(z, ids, np.zeros((K, 2)))[0][None].repeat(M, 0)
        found = nearest_neighbour(ps, z, self.noise.range_bearing_cov, self.gate_reject,
                                  self.gate_augment)
        if found is None:
            return np.full((M, K), NEW, np.int64)
        A, best_nis, mu, exists, near = found
        if sig is not None:
            self._signature_loop_closure(A, z, sig, mu, exists, best_nis)
        one_observation_per_landmark(A, best_nis)
        if self.drop_misses:
            self._missed = in_view_unmatched(self._ps.pose, A, mu, exists & ~near,
                                             self.view_range_m, self.view_half_angle_rad)
        return A

    def _count_misses(self) -> None:
        """Add this scan's misses and drop the landmarks whose misses reached ``drop_misses``
        times their observations (:func:`~mrslam.slam.association.count_misses`)."""
        missed, self._missed = self._missed, None
        if missed is not None:
            self.n_dropped += count_misses(self._ps, missed, self.drop_misses)

    def _signature_loop_closure(self, A: IntArray, z: FloatArray, sig: FloatArray,
                                mu: FloatArray, exists: NDArray[np.bool_],
                                best_nis: FloatArray) -> None:
        """Re-identify landmarks the pose gates would map again (in place on ``A``): the
        :func:`~mrslam.slam.association.signature_loop_closure` with the filter's settings
        (none without a ``signature_cov`` or with ``loop_closure_radius_m`` 0)."""
        cov = self.noise.signature_cov
        if self.loop_closure_radius_m <= 0 or cov is None:
            return
        signature_loop_closure(self.particles, A, z, sig, mu, exists, best_nis, cov,
                               self.loop_closure_radius_m, self.signature_gate,
                               self.gate_reject)

    def _associate_known(self, z: FloatArray, ids: IntArray | None, sig: FloatArray
                         ) -> tuple[IntArray, Matches]:
        """Known association: the slots ``(K,)`` (the same for every particle) and the
        re-observations that pass :meth:`_gate_known`."""
        if ids is None:
            raise InputError("known association needs landmark ids with the observations")
        row = np.array(known_row(self._slot_of_id, ids), dtype=np.int64)
        cols = np.flatnonzero(row >= 0)
        matches = Matches(True, z[cols], sig[cols], row[cols], None)
        if cols.size:
            keep = self._gate_known(matches)
            if not keep.all():
                row[cols[~keep]] = IGNORE
                self.n_gated += int(np.count_nonzero(~keep))
                matches = matches.subset(keep)
        return row, matches

    def _gate_known(self, matches: Matches) -> NDArray[np.bool_]:
        """:func:`~mrslam.slam.association.known_gate` of ``matches`` with the filter's sensor
        noise and ``known_gate_probability``: which re-observations to keep ``(K',)``."""
        return known_gate(self._ps, matches, self.noise.range_bearing_cov,
                          self.known_gate_probability)

    # ------------------------------------------------------------------ update
    def update(self, z_range_bearing: ArrayLike, signatures: ArrayLike | None = None,
               ids: ArrayLike | None = None) -> StepInfo:
        """One observation step: proposal, sampling, weights, landmark updates, resampling.

        Args:
            z_range_bearing: ``(K, 2)`` observations (range [m], bearing [rad]).
            signatures: ``(K, 2)`` measured (width [m], z [m]) of each observation.
            ids: ``(K,)`` true landmark ids (needed for known association, ignored otherwise).
        """
        z = np.asarray(z_range_bearing, dtype=float).reshape(-1, 2)
        K = z.shape[0]
        sig = (np.zeros((K, 2)) if signatures is None
               else np.asarray(signatures, dtype=float).reshape(K, 2))
        id_arr = None if ids is None else np.asarray(ids, dtype=np.int64).reshape(K)
        if self.compiled and self.association == "known" and not self.relinearise and K:
            info = self._update_known_compiled(z, sig, signatures is not None, id_arr)
            if info is not None:
                return info
        finite = bool(np.isfinite(z).all() and (signatures is None or np.isfinite(sig).all()))
        if not finite:
            raise InputError("observations contain NaN or infinite values")
        ps = self.particles
        M = ps.n_particles
        if K == 0:
            return StepInfo(0, 0, 0, False, effective_sample_size(ps.weights))
        # --- association
        row: IntArray | None = None
        if self.association == "known":
            row, matches = self._associate_known(z, id_arr, sig)
            A = np.broadcast_to(row, (M, K))
        else:
            A = self._associate(z, id_arr, None if signatures is None else sig)
            matches = Matches.build(A, z, sig, uniform=False)
        # --- proposal, sample, weights, landmark updates
        xv0 = ps.pose
        Pv0 = ps.pose_cov_rows()
        xv, Pv, log_marginal = self._propose(A, z, matches)
        xs, eps, Lq, bad_pose = self._sample(xv, Pv, xv0)
        lw = self._weigh(xs, eps, Lq, xv0, Pv0, log_marginal)
        n_re = matches.slots.size if matches.uniform else int((A >= 0).any(axis=0).sum())
        if not matches.empty:
            log_like = self._update_landmarks(matches, xs)
            if self.weighting != "marginal":
                lw += log_like
        n_bad = int(np.count_nonzero(bad_pose))
        ps.pose = xs
        ps.reset_pose_cov(POSE_RESET_VAR)
        if self.association == "unknown":
            lw += self._log_p0 * np.count_nonzero(A < 0, axis=1)
        w, n_eff, bad = self._normalise_weights(lw, bad_pose if n_bad else None)
        # --- new landmarks through the inverse sensor model
        if row is not None:
            new_cols = np.flatnonzero(row == NEW)
            n_new = new_cols.size
            if n_new:
                self._add_known_landmarks(new_cols, z, sig, id_arr)
        else:
            new = A == NEW
            n_new = int(new.any(axis=0).sum())
            if n_new:
                self._add_landmarks(new, z, sig, id_arr)
        # creation tags: the k-th observation of the n-th non-empty scan has tag
        # (observations in earlier non-empty scans) + k
        self._next_tag += K
        self._count_misses()
        resampled = self._resample(w, n_eff, bad, compiled=False)
        return StepInfo(K, n_re, n_new, resampled, n_eff)

    def _propose(self, A: IntArray, z: FloatArray, matches: Matches
                 ) -> tuple[FloatArray, FloatArray | Sym3, FloatArray | None]:
        """The proposal: each particle's pose EKF-updated by its re-observed landmarks, as
        pose means ``(M, 3)``, covariances and (for the marginal weighting, or from the
        relinearised chain) the re-observations' log marginal likelihood ``(M,)``."""
        ps = self._ps
        if self.relinearise:
            return self._proposal_relinearised(A, z)
        if matches.empty:
            return ps.pose, ps.pose_cov_rows(), np.zeros(ps.n_particles)
        out = self._proposal_batch(matches, full=False, marginal=self.weighting == "marginal")
        matches.drop_predicted()  # (their memory: the landmark update needs its own)
        return out

    def _sample(self, xv: FloatArray, Pv: FloatArray | Sym3, xv0: FloatArray
                ) -> tuple[FloatArray, FloatArray, Sym3, NDArray[np.bool_]]:
        """One pose per particle from the proposal ``N(xv, Pv)``: the samples, the standard
        normal draws ``eps`` behind them, the proposal's Cholesky factors and which samples
        were not finite (those are reset to the predicted pose ``xv0`` so that the landmark
        updates stay finite; they get weight zero)."""
        eps = self.rng.standard_normal((self._ps.n_particles, 3))
        Lq = _chol3(Pv)
        xs = _lower3_mul(Lq, eps)
        xs += xv
        xs[:, 2] = wrap_angle(xs[:, 2])
        bad_pose = np.asarray(~np.isfinite(xs).all(axis=1))
        if bad_pose.any():  # keep the landmark updates finite: such particles get weight zero
            xs[bad_pose] = xv0[bad_pose]
        return xs, eps, Lq, bad_pose

    def _weigh(self, xs: FloatArray, eps: FloatArray, Lq: Sym3, xv0: FloatArray, Pv0: Sym3,
               log_marginal: FloatArray | None) -> FloatArray:
        """Unnormalised log-weights without the measurement likelihood (which
        :meth:`_update_landmarks` gives): Bailey's ``p(x_s | x_{t-1}, u) / q(x_s)`` at the
        samples ``xs`` (prediction ``N(xv0, Pv0)``, proposal factors ``Lq``), or the
        re-observations' marginal likelihood ``log_marginal`` (``weighting="marginal"``)."""
        ps = self._ps
        if self.weighting == "marginal":
            assert log_marginal is not None
            return ps.log_w + log_marginal
        # log p(x_s | x_{t-1}, u) - log q(x_s) (the Gaussians' constants cancel)
        d0 = xs - xv0
        d0[:, 2] = wrap_angle_fast(d0[:, 2])
        L0 = _chol3(Pv0)
        y0 = _lower3_solve(L0, d0)
        lw = np.square(eps).sum(axis=1)
        lw -= np.square(y0).sum(axis=1)
        lw *= 0.5
        lw += np.log((Lq[0] * Lq[3] * Lq[5]) / (L0[0] * L0[3] * L0[5]))
        lw += ps.log_w
        return lw

    def _resample(self, w: FloatArray, n_eff: float, failed: bool, compiled: bool) -> bool:
        """Systematic resampling by the normalised weights ``w`` when
        ``N_eff < resample_threshold * M`` or a particle failed numerically; whether it
        resampled. ``compiled``: in one compiled pass (:meth:`ParticleSet.resample_systematic`)."""
        ps = self._ps
        if not (n_eff < self.resample_threshold * ps.n_particles or failed):
            return False
        if compiled:
            ps.resample_systematic(w, self.rng.random())
        else:
            ps.resample(systematic_resample(w, self.rng))
        self.n_resamples += 1
        return True

    def _update_known_compiled(self, z: FloatArray, sig: FloatArray, sig_given: bool,
                               ids: IntArray | None) -> StepInfo | None:
        """:meth:`update` under known association in one compiled pass per scan
        (:func:`mrslam.slam._kernels.known_scan`), the same steps as the NumPy path: the
        known-id gate, copy-on-write, proposal, sample, weights, landmark updates; then new
        landmarks and resampling. None (nothing changed) when no observation re-observes a
        landmark: the NumPy path takes such a scan."""
        if ids is None:
            raise InputError("known association needs landmark ids with the observations")
        ps = self.particles
        M, K = ps.n_particles, z.shape[0]
        row = known_row(self._slot_of_id, ids)
        cols = [k for k in range(K) if row[k] >= 0]
        if not cols:
            return None
        if len(cols) < K:
            if not (np.isfinite(z).all() and np.isfinite(sig).all()):
                raise InputError("observations contain NaN or infinite values")
            zc, sc = z[cols], sig[cols]
        else:
            zc, sc = z, sig
        gate = (-2.0 * math.log1p(-self.known_gate_probability)
                if self.known_gate_probability < 1.0 and len(cols) > 1 else 0.0)
        signatures = ps.has_signatures or (sig_given and bool(sc.any()))
        R = np.asarray(self.noise.range_bearing_cov, dtype=float)
        eps = self.rng.standard_normal((M, 3))
        scan = known_scan(ps, row, cols, zc, sc, R, eps, gate, self.weighting == "marginal",
                          signatures)
        self.n_gated += scan.n_gated
        ps.pose, ps._pcov = scan.xs, scan.pcov
        if signatures:
            ps.has_signatures = True
        if scan.ok:
            ps.log_w = scan.log_w
            w, n_eff, failed = scan.w, scan.n_eff, False
        else:
            w, n_eff, failed = self._normalise_weights(scan.lw,
                                                       scan.bad if scan.n_bad else None)
        new_cols = [k for k in range(K) if row[k] == NEW]
        if new_cols:
            self._add_known_landmarks(np.array(new_cols, dtype=np.int64), z, sig, ids)
        self._next_tag += K
        resampled = self._resample(w, n_eff, failed, compiled=True)
        return StepInfo(K, len(scan.cols), len(new_cols), resampled, n_eff)

    def _normalise_weights(self, lw: FloatArray, bad_pose: NDArray[np.bool_] | None
                           ) -> tuple[FloatArray, float, bool]:
        """Store the normalised log-weights ``lw`` and return the weights, the effective
        sample size and whether some particle failed numerically (a non-finite weight, or a
        pose in ``bad_pose``): such a particle gets weight zero and is replaced by resampling;
        the filter goes on with the others (with uniform weights if none is left)."""
        ps = self._ps
        M = lw.size
        mx = lw.max()
        finite = math.isfinite(mx)
        if finite and bad_pose is None:
            e = np.exp(lw - mx)
            total = e.sum()
            if math.isfinite(total):  # no NaN among the weights
                ps.log_w = lw - (mx + math.log(total))
                w = e / total
                return w, effective_sample_size(w), False
        bad = ~np.isfinite(lw) & ~(lw == -np.inf)
        if bad_pose is not None:
            bad |= bad_pose
        if bad.any():
            lw = np.where(bad, -np.inf, lw)
            log.warning("FastSLAM: %d of %d particles had a non-finite weight or pose; given "
                        "weight zero", int(bad.sum()), M)
        mx = np.max(lw)
        if not np.isfinite(mx):
            log.warning("FastSLAM: no particle has a finite weight; weights reset to uniform")
            lw = np.zeros(M)
            mx = 0.0
        e = np.exp(lw - mx)
        total = e.sum()
        ps.log_w = lw - (mx + math.log(total))
        w = e / total
        return w, effective_sample_size(w), bool(bad.any())

    def _proposal_batch(self, matches: Matches, full: bool = True, marginal: bool = True
                        ) -> tuple[FloatArray, FloatArray | Sym3, FloatArray | None]:
        """The pose proposal from all re-observed landmarks, linearised at the predicted pose
        (:func:`~mrslam.slam.particle_ekf.proposal_batch`)."""
        return particle_ekf.proposal_batch(self.particles, matches,
                                           self.noise.range_bearing_cov, full, marginal)

    def _proposal_relinearised(self, A: IntArray, z: FloatArray
                               ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Bailey's sequential pose proposal
        (:func:`~mrslam.slam.particle_ekf.proposal_relinearised`)."""
        return particle_ekf.proposal_relinearised(self.particles, A, z,
                                                  self.noise.range_bearing_cov)

    def _update_landmarks(self, matches: Matches, xs: FloatArray) -> FloatArray:
        """EKF updates of the associated landmarks at the sampled poses ``xs``; the
        observations' log-likelihood ``(M,)`` before them
        (:func:`~mrslam.slam.particle_ekf.update_landmarks`)."""
        return particle_ekf.update_landmarks(self.particles, matches, xs,
                                             self.noise.range_bearing_cov)

    def _add_landmarks(self, new: NDArray[np.bool_], z: FloatArray, sig: FloatArray,
                       ids: IntArray | None) -> None:
        ps = self.particles
        if self.association == "known":
            self._add_known_landmarks(np.flatnonzero(new[0]), z, sig, ids)
            return
        rank = np.cumsum(new, axis=1) - 1  # order of each new landmark within its particle
        slots = ps.n_lm[:, None] + rank
        ps.ensure_capacity(int((ps.n_lm + new.sum(axis=1)).max()))
        rr, kk = np.nonzero(new)
        ss = slots[rr, kk]
        # in chunks, so that mapping many landmarks at once (a first scan of a large map) needs
        # temporaries of a bounded size, not several times the new landmarks' storage
        if rr.size > _ADD_CHUNK:
            ps.reserve(rr, ss)
        for c0 in range(0, rr.size, _ADD_CHUNK):
            sl = slice(c0, c0 + _ADD_CHUNK)
            self._add_chunk(rr[sl], kk[sl], ss[sl], z, sig, ids)
        ps.n_lm = ps.n_lm + new.sum(axis=1)

    def _add_known_landmarks(self, cols: IntArray, z: FloatArray, sig: FloatArray,
                             ids: IntArray | None) -> None:
        """Known association: every particle maps the observations ``cols`` at the same new
        slots, initialised a bounded number of particles at a time (no ``(M, K)`` index
        arrays). Many new landmarks at once get their slots in the Morton order of where they
        are (:func:`_morton_order`), so that landmarks near each other share storage blocks
        and a later scan of a neighbourhood writes few blocks (slots are internal: maps are
        keyed by id)."""
        assert ids is not None
        ps = self._ps
        M, K = ps.n_particles, cols.size
        if K > BLOCK:
            x = ps.pose[0]
            a = z[cols, 1] + x[2]
            cols = cols[_morton_order(x[0] + z[cols, 0] * np.cos(a),
                                      x[1] + z[cols, 0] * np.sin(a))]
        n0 = int(ps.n_lm[0])  # every particle holds the same landmarks
        slots = n0 + np.arange(K)
        ps.ensure_capacity(n0 + K)
        for k, slot in zip(cols.tolist(), slots.tolist(), strict=True):
            self._slot_of_id[int(ids[k])] = slot
        if M * K > _ADD_CHUNK:
            ps.reserve_all(slots)
        per = max(1, _ADD_CHUNK // K)
        for r0 in range(0, M, per):
            n = min(per, M - r0)
            self._add_chunk(np.repeat(np.arange(r0, r0 + n), K), np.tile(cols, n),
                            np.tile(slots, n), z, sig, ids)
        ps.n_lm = ps.n_lm + K

    def _add_chunk(self, rr: IntArray, kk: IntArray, ss: IntArray, z: FloatArray,
                   sig: FloatArray, ids: IntArray | None) -> None:
        """Initialise landmarks in particles ``rr`` at slots ``ss`` from observations ``kk``
        (:func:`~mrslam.slam.particle_ekf.initialise_landmarks`), tagged with their ids under
        known association, else with creation tags."""
        if self.association == "known":
            assert ids is not None
            tags = ids
        else:
            tags = self._next_tag + np.arange(z.shape[0])
        particle_ekf.initialise_landmarks(self._ps, rr, kk, ss, z, sig, tags,
                                          self.noise.range_bearing_cov)

    # ------------------------------------------------------------------ estimates
    def pose_estimate(self) -> tuple[FloatArray, FloatArray]:
        """Weighted mean ``(3,)`` and covariance ``(3, 3)`` of the particles' poses.

        The heading mean is the circular mean; the covariance is the weighted sample
        covariance of the particles around it (what the pose NEES uses).
        """
        ps = self.particles
        if self.compiled:
            mean, cov, ok = kernels().pose_stats(ps.contiguous_pose(), ps.checked_log_w(),
                                                 ps._pcov)
            if ok:
                return mean, cov
        return weighted_pose_stats(ps.pose, ps.weights, ps.pose_cov)

    def pose_mean(self) -> FloatArray:
        """The weighted mean pose ``(3,)`` with every control step given so far, without
        applying the pending ones (:meth:`pending_pose_mean` with the current weights)."""
        lw = self._ps.log_w  # always replaced, never written in place
        if self._weights_of is None or self._weights_of[0] is not lw:
            self._weights_of = (lw, self._ps.weights)
        return self.pending_pose_mean(self._weights_of[1])

    def pose_samples(self) -> FloatArray:
        """The particles' poses ``(M, 3)``."""
        return self.particles.pose

    def handoff_map(self, combine: MapCombineConfig, robot_id: int) -> LandmarkMap:
        """The one map the particles hand over (:func:`~mrslam.maps.handoff_map`: the
        combination ``combine.method``, the particles' spread included)."""
        return handoff_map(self.particles, combine.method, robot_id, combine.handoff_covariance)

    def handoff_pose(self, combine: MapCombineConfig) -> tuple[FloatArray, FloatArray]:
        """The pose estimate that goes with the single map of ``combine.method`` (section V.A).

        - ``max_weight``: the maximum-weight particle's pose and its own covariance (the map is
          that particle's);
        - ``weighted``: the weighted mean (circular in heading) with ``sum_p w_p^2 P_p``, the
          combination of eq. 14-15 applied to the pose;
        - ``moment_matched``: the weighted mean with the mixture covariance.
        """
        ps = self.particles
        w = ps.weights
        method = combine.method
        if method == "max_weight":
            m = int(np.argmax(w))
            return ps.pose[m].copy(), ps.pose_cov[m].copy()
        if method == "weighted":
            mean, _ = weighted_pose_stats(ps.pose, w)
            return mean, np.einsum("m,mij->ij", w * w, ps.pose_cov)
        if method == "moment_matched":
            return weighted_pose_stats(ps.pose, w, ps.pose_cov)
        raise InputError(f"map.method: unknown map combination method {method!r}")

    def counters(self) -> dict[str, int]:
        """``resamples``: how often the particles were resampled; ``landmarks_dropped``
        (with ``drop_misses``): spurious landmarks dropped, summed over the particles."""
        out = {"resamples": self.n_resamples}
        if self.drop_misses:
            out["landmarks_dropped"] = self.n_dropped
        return out

    @property
    def tags_are_ids(self) -> bool:
        """True when landmark ids are the true ids (known association)."""
        return self.association == "known"


def weighted_pose_stats(poses: FloatArray, weights: FloatArray,
                        pose_covs: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Weighted mean (circular in heading) and covariance of poses ``(M, 3)``.

    With ``pose_covs`` ``(M, 3, 3)`` the covariance is the moment-matched mixture
    ``sum_m w_m (P_m + d_m d_m^T)``: between scans FastSLAM 2.0 particles carry their
    uncertainty in their own covariance, not in their spread.
    """
    w = np.asarray(weights, dtype=float)
    mean = np.empty(3)
    mean[:2] = w @ poses[:, :2]
    mean[2] = math.atan2(float(w @ np.sin(poses[:, 2])), float(w @ np.cos(poses[:, 2])))
    d = poses - mean
    d[:, 2] = wrap_angle_fast(d[:, 2])
    cov = (d * w[:, None]).T @ d
    if pose_covs is not None:
        # (3, 3, M) @ (M,): contiguous for the filter's entry-major storage
        cov += np.asarray(pose_covs).transpose(1, 2, 0) @ w
    return mean, cov
