"""PythonRobotics' FastSLAM 2.0 filter, transcribed for a side-by-side benchmark.

Source: AtsushiSakai/PythonRobotics, ``SLAM/FastSLAM2/fast_slam2.py`` (author Atsushi Sakai),
commit b38c510e083d69a5755d98d0680bd50f3d9a91fa, and ``utils/angle.py`` (``angle_mod``).

    The MIT License (MIT)

    Copyright (c) 2016 - now Atsushi Sakai and other contributors:
    https://github.com/AtsushiSakai/PythonRobotics/contributors

    Permission is hereby granted, free of charge, to any person obtaining a copy
    of this software and associated documentation files (the "Software"), to deal
    in the Software without restriction, including without limitation the rights
    to use, copy, modify, merge, publish, distribute, sublicense, and/or sell
    copies of the Software, and to permit persons to whom the Software is
    furnished to do so, subject to the following conditions:

    The above copyright notice and this permission notice shall be included in all
    copies or substantial portions of the Software.

    THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR
    IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY,
    FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE
    AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER
    LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE, ARISING FROM,
    OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS IN THE
    SOFTWARE.

The filter functions below are the original's, statement for statement (one Python object per
particle, a Python loop over particles inside a loop over observations). The only changes:

- the module constants ``N_PARTICLE`` and ``NTH = N_PARTICLE / 1.5`` become the attribute
  ``n_particles`` of :class:`PythonRoboticsFastSlam2` (passed down to the functions), so one
  process can run several particle counts;
- ``np.random.randn`` / ``np.random.rand`` (the global generator) become draws from an explicit
  ``numpy.random.Generator`` (``rng.standard_normal`` / ``rng.random``, the same distributions);
- the simulation, plotting and ``main`` are left out: the benchmark feeds the filter the stream of
  :func:`mrslam.sim.circle.circle_stream` (the same scenario and noise);
- ``fix_resampling=True`` (off by default) replaces the resampling copy described below by a
  real copy of each drawn particle (pose, ``P`` and both landmark arrays); everything else is
  unchanged.

**The resampling bug** (``resampling``, kept as is by default)::

    tmp_particles = particles[:]
    for i in range(len(indexes)):
        particles[i].x = tmp_particles[indexes[i]].x
        ...
        particles[i].lm = tmp_particles[indexes[i]].lm[:, :]
        particles[i].lmP = tmp_particles[indexes[i]].lmP[:, :]

1. ``particles[:]`` copies the list, not the particles: ``tmp_particles[k] is particles[k]``.
   The loop overwrites the particles in place in index order, so when ``indexes[i] = k < i``
   particle ``i`` copies particle ``k`` *after* ``k`` was itself overwritten by
   ``indexes[k]``: the pose it gets is that of ``indexes[indexes[...[i]]]`` followed down to an
   index not yet overwritten, not the ancestor the low-variance draw picked (e.g.
   ``indexes = [0, 0, 1, ...]`` gives particle 2 the pose of particle 0, and particle 1's
   pose is lost although it was drawn).
2. ``lm[:, :]`` and ``lmP[:, :]`` are NumPy *views*, not copies: every particle given the same
   source (and that source, if it survives) now holds the same landmark arrays. The landmark
   EKF update (``update_landmark``) writes into them in place (``particle.lm[lm_id, :] = ...``),
   so a map shared by ``k`` particles is updated ``k`` times per observation, once with each
   sharer's pose and with the covariance already shrunk by the others: the shared maps become
   over-confident, and sharing only grows with every resampling (no particle ever gets its own
   copy back). The pose covariance ``P`` is not copied at all (each object keeps its own).

Also as in the original: ``P`` starts at ``I`` and is never grown by the prediction (each
re-observation shrinks it, ``P = (H_v^T S^-1 H_v + P^-1)^-1``), and the proposal moves the
pose to the proposal mean without drawing a sample from it.
"""

# ruff: noqa: RUF059  (the original unpacks Jacobians it does not use; kept as written)
from __future__ import annotations

import copy
import math

import numpy as np

# Fast SLAM covariance
Q = np.diag([3.0, np.deg2rad(10.0)]) ** 2
R = np.diag([1.0, np.deg2rad(20.0)]) ** 2

DT = 0.1  # time tick [s]
STATE_SIZE = 3  # State size [x,y,yaw]
LM_SIZE = 2  # LM state size [x,y]


def angle_mod(x, zero_2_2pi=False, degree=False):
    """``utils/angle.py``: angle modulo, default range ``[-pi, pi)``."""
    if isinstance(x, float):
        is_float = True
    else:
        is_float = False

    x = np.asarray(x).flatten()
    if degree:
        x = np.deg2rad(x)

    if zero_2_2pi:
        mod_angle = x % (2 * np.pi)
    else:
        mod_angle = (x + np.pi) % (2 * np.pi) - np.pi

    if degree:
        mod_angle = np.rad2deg(mod_angle)

    if is_float:
        return mod_angle.item()
    else:
        return mod_angle


class Particle:

    def __init__(self, n_landmark, n_particle):
        self.w = 1.0 / n_particle
        self.x = 0.0
        self.y = 0.0
        self.yaw = 0.0
        self.P = np.eye(3)
        # landmark x-y positions
        self.lm = np.zeros((n_landmark, LM_SIZE))
        # landmark position covariance
        self.lmP = np.zeros((n_landmark * LM_SIZE, LM_SIZE))


def fast_slam2(particles, u, z, n_particle, rng, fix_resampling=False):
    particles = predict_particles(particles, u, n_particle, rng)

    particles = update_with_observation(particles, z, n_particle)

    particles = resampling(particles, n_particle, rng, fix_resampling)

    return particles


def normalize_weight(particles, n_particle):
    sum_w = sum([p.w for p in particles])

    try:
        for i in range(n_particle):
            particles[i].w /= sum_w
    except ZeroDivisionError:
        for i in range(n_particle):
            particles[i].w = 1.0 / n_particle

        return particles

    return particles


def calc_final_state(particles, n_particle):
    x_est = np.zeros((STATE_SIZE, 1))

    particles = normalize_weight(particles, n_particle)

    for i in range(n_particle):
        x_est[0, 0] += particles[i].w * particles[i].x
        x_est[1, 0] += particles[i].w * particles[i].y
        x_est[2, 0] += particles[i].w * particles[i].yaw

    x_est[2, 0] = pi_2_pi(x_est[2, 0])

    return x_est


def predict_particles(particles, u, n_particle, rng):
    for i in range(n_particle):
        px = np.zeros((STATE_SIZE, 1))
        px[0, 0] = particles[i].x
        px[1, 0] = particles[i].y
        px[2, 0] = particles[i].yaw
        ud = u + (rng.standard_normal((1, 2)) @ R ** 0.5).T  # add noise
        px = motion_model(px, ud)
        particles[i].x = px[0, 0]
        particles[i].y = px[1, 0]
        particles[i].yaw = px[2, 0]

    return particles


def add_new_lm(particle, z, Q_cov):
    r = z[0]
    b = z[1]
    lm_id = int(z[2])

    s = math.sin(pi_2_pi(particle.yaw + b))
    c = math.cos(pi_2_pi(particle.yaw + b))

    particle.lm[lm_id, 0] = particle.x + r * c
    particle.lm[lm_id, 1] = particle.y + r * s

    # covariance
    dx = r * c
    dy = r * s
    d2 = dx ** 2 + dy ** 2
    d = math.sqrt(d2)
    Gz = np.array([[dx / d, dy / d],
                   [-dy / d2, dx / d2]])
    particle.lmP[2 * lm_id:2 * lm_id + 2] = np.linalg.inv(
        Gz) @ Q_cov @ np.linalg.inv(Gz.T)

    return particle


def compute_jacobians(particle, xf, Pf, Q_cov):
    dx = xf[0, 0] - particle.x
    dy = xf[1, 0] - particle.y
    d2 = dx ** 2 + dy ** 2
    d = math.sqrt(d2)

    zp = np.array(
        [d, pi_2_pi(math.atan2(dy, dx) - particle.yaw)]).reshape(2, 1)

    Hv = np.array([[-dx / d, -dy / d, 0.0],
                   [dy / d2, -dx / d2, -1.0]])

    Hf = np.array([[dx / d, dy / d],
                   [-dy / d2, dx / d2]])

    Sf = Hf @ Pf @ Hf.T + Q_cov

    return zp, Hv, Hf, Sf


def update_kf_with_cholesky(xf, Pf, v, Q_cov, Hf):
    PHt = Pf @ Hf.T
    S = Hf @ PHt + Q_cov

    S = (S + S.T) * 0.5
    SChol = np.linalg.cholesky(S).T
    SCholInv = np.linalg.inv(SChol)
    W1 = PHt @ SCholInv
    W = W1 @ SCholInv.T

    x = xf + W @ v
    P = Pf - W1 @ W1.T

    return x, P


def update_landmark(particle, z, Q_cov):
    lm_id = int(z[2])
    xf = np.array(particle.lm[lm_id, :]).reshape(2, 1)
    Pf = np.array(particle.lmP[2 * lm_id:2 * lm_id + 2])

    zp, Hv, Hf, Sf = compute_jacobians(particle, xf, Pf, Q_cov)

    dz = z[0:2].reshape(2, 1) - zp
    dz[1, 0] = pi_2_pi(dz[1, 0])

    xf, Pf = update_kf_with_cholesky(xf, Pf, dz, Q, Hf)

    particle.lm[lm_id, :] = xf.T
    particle.lmP[2 * lm_id:2 * lm_id + 2, :] = Pf

    return particle


def compute_weight(particle, z, Q_cov):
    lm_id = int(z[2])
    xf = np.array(particle.lm[lm_id, :]).reshape(2, 1)
    Pf = np.array(particle.lmP[2 * lm_id:2 * lm_id + 2])
    zp, Hv, Hf, Sf = compute_jacobians(particle, xf, Pf, Q_cov)

    dz = z[0:2].reshape(2, 1) - zp
    dz[1, 0] = pi_2_pi(dz[1, 0])

    try:
        invS = np.linalg.inv(Sf)
    except np.linalg.LinAlgError:  # the original spells it np.linalg.linalg.LinAlgError
        return 1.0

    num = np.exp(-0.5 * dz.T @ invS @ dz)[0, 0]
    den = 2.0 * math.pi * math.sqrt(np.linalg.det(Sf))

    w = num / den

    return w


def proposal_sampling(particle, z, Q_cov):
    lm_id = int(z[2])
    xf = particle.lm[lm_id, :].reshape(2, 1)
    Pf = particle.lmP[2 * lm_id:2 * lm_id + 2]
    # State
    x = np.array([particle.x, particle.y, particle.yaw]).reshape(3, 1)
    P = particle.P
    zp, Hv, Hf, Sf = compute_jacobians(particle, xf, Pf, Q_cov)

    Sfi = np.linalg.inv(Sf)
    dz = z[0:2].reshape(2, 1) - zp
    dz[1] = pi_2_pi(dz[1])

    Pi = np.linalg.inv(P)

    particle.P = np.linalg.inv(Hv.T @ Sfi @ Hv + Pi)  # proposal covariance
    x += particle.P @ Hv.T @ Sfi @ dz  # proposal mean

    particle.x = x[0, 0]
    particle.y = x[1, 0]
    particle.yaw = x[2, 0]

    return particle


def update_with_observation(particles, z, n_particle):
    for iz in range(len(z[0, :])):
        landmark_id = int(z[2, iz])

        for ip in range(n_particle):
            # new landmark
            if abs(particles[ip].lm[landmark_id, 0]) <= 0.01:
                particles[ip] = add_new_lm(particles[ip], z[:, iz], Q)
            # known landmark
            else:
                w = compute_weight(particles[ip], z[:, iz], Q)
                particles[ip].w *= w

                particles[ip] = update_landmark(particles[ip], z[:, iz], Q)
                particles[ip] = proposal_sampling(particles[ip], z[:, iz], Q)

    return particles


def resampling(particles, n_particle, rng, fix_resampling=False):
    """
    low variance re-sampling
    """

    particles = normalize_weight(particles, n_particle)

    pw = []
    for i in range(n_particle):
        pw.append(particles[i].w)

    pw = np.array(pw)

    n_eff = 1.0 / (pw @ pw.T)  # Effective particle number

    if n_eff < n_particle / 1.5:  # resampling (NTH = N_PARTICLE / 1.5)
        w_cum = np.cumsum(pw)
        base = np.cumsum(pw * 0.0 + 1 / n_particle) - 1 / n_particle
        resample_id = base + rng.random(base.shape[0]) / n_particle

        indexes = []
        index = 0
        for ip in range(n_particle):
            while (index < w_cum.shape[0] - 1) \
                    and (resample_id[ip] > w_cum[index]):
                index += 1
            indexes.append(index)

        if fix_resampling:  # not in the original: copy the drawn particles, then assign
            tmp_particles = [copy.deepcopy(p) for p in particles]
            for i in range(len(indexes)):
                particles[i].x = tmp_particles[indexes[i]].x
                particles[i].y = tmp_particles[indexes[i]].y
                particles[i].yaw = tmp_particles[indexes[i]].yaw
                particles[i].P = tmp_particles[indexes[i]].P.copy()
                particles[i].lm = tmp_particles[indexes[i]].lm.copy()
                particles[i].lmP = tmp_particles[indexes[i]].lmP.copy()
                particles[i].w = 1.0 / n_particle
            return particles

        tmp_particles = particles[:]
        for i in range(len(indexes)):
            particles[i].x = tmp_particles[indexes[i]].x
            particles[i].y = tmp_particles[indexes[i]].y
            particles[i].yaw = tmp_particles[indexes[i]].yaw
            particles[i].lm = tmp_particles[indexes[i]].lm[:, :]
            particles[i].lmP = tmp_particles[indexes[i]].lmP[:, :]
            particles[i].w = 1.0 / n_particle

    return particles


def motion_model(x, u):
    F = np.array([[1.0, 0, 0],
                  [0, 1.0, 0],
                  [0, 0, 1.0]])

    B = np.array([[DT * math.cos(x[2, 0]), 0],
                  [DT * math.sin(x[2, 0]), 0],
                  [0.0, DT]])

    x = F @ x + B @ u

    x[2, 0] = pi_2_pi(x[2, 0])

    return x


def pi_2_pi(angle):
    return angle_mod(angle)


class PythonRoboticsFastSlam2:
    """The transcribed filter behind a step interface: ``step(u, z, ids)`` runs the original's
    ``fast_slam2(particles, ud, z)`` and ``calc_final_state(particles)`` for one tick.

    Args:
        n_particles: ``N_PARTICLE`` (the original's 100).
        n_landmarks: the size of each particle's landmark table (the original's 8).
        rng: the generator of the prediction noise and the resampling offset.
        fix_resampling: copy the particles when resampling instead of aliasing them.
    """

    def __init__(self, n_particles: int, n_landmarks: int, rng: np.random.Generator,
                 fix_resampling: bool = False) -> None:
        self.n_particles = n_particles
        self.rng = rng
        self.fix_resampling = fix_resampling
        self.particles = [Particle(n_landmarks, n_particles) for _ in range(n_particles)]

    def step(self, v: float, w: float, z_range_bearing: np.ndarray, ids: np.ndarray
             ) -> np.ndarray:
        """One tick: odometry ``(v, w)`` then the scan ``(K, 2)`` with ids ``(K,)``; returns
        the weighted mean pose ``(3,)``."""
        u = np.array([v, w]).reshape(2, 1)
        z = np.vstack([np.asarray(z_range_bearing, dtype=float).T.reshape(2, -1),
                       np.asarray(ids, dtype=float).reshape(1, -1)])
        self.particles = fast_slam2(self.particles, u, z, self.n_particles, self.rng,
                                    self.fix_resampling)
        return calc_final_state(self.particles, self.n_particles)[:, 0]

    def shared_maps(self) -> int:
        """Number of particles whose landmark array is another particle's (aliasing)."""
        bases = [p.lm.base if p.lm.base is not None else p.lm for p in self.particles]
        return len(bases) - len({id(b) for b in bases})
