"""FastSLAM 2.0's per-particle EKF steps in NumPy, entrywise over all particles at once.

Prediction by a composed motion increment (:func:`apply_increment`), the pose proposal from the
re-observed landmarks (:func:`proposal_batch`, linearised at the predicted pose; Bailey's
sequential form :func:`proposal_relinearised`), the landmark EKF updates at the sampled poses
(:func:`update_landmarks`) and the initialisation of new landmarks
(:func:`initialise_landmarks`). With :class:`~mrslam.slam.FastSlam2` ``(compiled=False)`` every
step runs here: this is the reference the compiled kernels (:mod:`mrslam.slam._kernels`) agree
with to rounding, and the path for unknown association and the relinearised proposal.
"""

from __future__ import annotations

import numpy as np

from mrslam.arrays import FloatArray, IntArray
from mrslam.geometry import wrap_angle, wrap_angle_fast
from mrslam.slam._linalg import (
    _LOG_2PI,
    Sym3,
    _chol3,
    _innovation,
    _inv2,
    _lower3_sandwich,
    _obs_jacobians,
    _sym3_congruence,
    _sym3_det,
    _sym3_full,
    _sym3_inv,
)
from mrslam.slam.association import Matches
from mrslam.slam.particles import ParticleSet


def apply_increment(ps: ParticleSet, delta: FloatArray, S: FloatArray) -> None:
    """Prediction by a body-frame increment ``delta`` ``(3,)`` with covariance ``S``, in place:
    ``x' = x (+) delta``, ``P' = J_1 P J_1^T + J_2 S J_2^T`` with
    ``J_1 = [[1, 0, -(R delta)_y], [0, 1, (R delta)_x], [0, 0, 1]]`` and
    ``J_2 = diag(R(phi), 1)`` (:meth:`mrslam.slam.FastSlam2.predict_unicycle`)."""
    x = ps.pose
    c = np.cos(x[:, 2])
    s = np.sin(x[:, 2])
    dxw = c * delta[0]
    dxw -= s * delta[1]
    dyw = s * delta[0]
    dyw += c * delta[1]
    p00, p01, p02, p11, p12, p22 = ps.pose_cov_rows()
    # J_1 P J_1^T with J_1 = I + [[0, 0, -dyw], [0, 0, dxw], 0], plus J_2 S J_2^T with
    # J_2 = diag(R(phi), 1): R S_xy R^T in double-angle form
    s00, s01, s02, s11, s12, s22 = (float(S[0, 0]), float(S[0, 1]), float(S[0, 2]),
                                    float(S[1, 1]), float(S[1, 2]), float(S[2, 2]))
    c2 = c * c
    c2 -= s * s
    s2 = c * s
    s2 *= 2.0
    hs, hd = 0.5 * (s00 + s11), 0.5 * (s00 - s11)
    rot = hd * c2
    rot -= s01 * s2  # (R S R^T)_00 - hs
    n02 = p02 - dyw * p22
    n12 = dxw * p22
    n12 += p12
    n00 = p02 + n02
    n00 *= dyw
    np.subtract(p00, n00, out=n00)
    n00 += hs
    n00 += rot
    n11 = p12 + n12
    n11 *= dxw
    n11 += p11
    n11 += hs
    n11 -= rot
    n01 = dxw * p02
    n01 += p01
    n01 -= dyw * n12
    n01 += hd * s2
    n01 += s01 * c2
    n02 += c * s02
    n02 -= s * s12
    n12 += s * s02
    n12 += c * s12
    ps.set_pose_cov_rows((n00, n01, n02, n11, n12, p22 + s22))
    x[:, 0] += dxw
    x[:, 1] += dyw
    x[:, 2] = wrap_angle(x[:, 2] + delta[2])


def proposal_batch(ps: ParticleSet, matches: Matches, R: FloatArray, full: bool = True,
                   marginal: bool = True
                   ) -> tuple[FloatArray, FloatArray | Sym3, FloatArray | None]:
    """Pose proposal from all re-observed landmarks, linearised at the predicted pose.

    For Jacobians evaluated at the predicted pose, the sequential EKF updates by each
    re-observed landmark (conditionally independent given the pose) compose into one
    information-form update (``R`` the range-bearing covariance)::

        Pv^-1 <- Pv^-1 + sum_k H_x,k^T Sf_k^-1 H_x,k
        xv    <- xv + Pv sum_k H_x,k^T Sf_k^-1 v_k,    Sf_k = H_m,k P_k H_m,k^T + R

    which this computes in one pass over all observations at once (``Pv`` as
    ``(M, 3, 3)``, or with ``full=False`` its unique entries as :func:`_sym3` gives them).
    With ``marginal`` it also returns the log of the marginal likelihood
    ``N(v; 0, H_x Pv H_x^T + blockdiag(Sf))`` of the re-observations given the predicted
    pose (Woodbury and the determinant lemma on the same quantities), else None.
    """
    M = ps.n_particles
    # H_m = [[a, b], [c, e]];  H_x = -h,  h = [[a, b, 0], [c, e, 1]]
    v0, v1, (a_, b_, c_, e_), _, _ = matches.innovation(ps, R)
    # Sf^-1 = [[i00, -m01], [-m01, i11]] (zero where a particle does not match), t = Sf^-1 v
    det, i00, m01, i11, t0, t1 = matches.sf_solve(ps, R)
    # J = sum_k h^T Sf^-1 h (3x3 symmetric) and g = -sum_k h^T Sf^-1 v, their terms stacked
    # for one reduction over k; U = Sf^-1 h[:, :2]
    T = np.empty((9,) + det.shape)
    u00 = i00 * a_
    u00 -= m01 * c_
    u10 = i11 * c_
    u10 -= m01 * a_
    u01 = i00 * b_
    u01 -= m01 * e_
    u11 = i11 * e_
    u11 -= m01 * b_
    np.multiply(a_, u00, out=T[0])
    T[0] += c_ * u10
    np.multiply(a_, u01, out=T[1])
    T[1] += c_ * u11
    np.multiply(c_, i11, out=T[2])
    T[2] -= a_ * m01
    np.multiply(b_, u01, out=T[3])
    T[3] += e_ * u11
    np.multiply(e_, i11, out=T[4])
    T[4] -= b_ * m01
    T[5] = i11
    np.multiply(a_, t0, out=T[6])
    T[6] += c_ * t1
    np.multiply(b_, t0, out=T[7])
    T[7] += e_ * t1
    T[8] = t1
    sums = T.sum(axis=1)
    del T, u00, u01, u10, u11
    J = (sums[0], sums[1], sums[2], sums[3], sums[4], sums[5])
    g0, g1, g2 = -sums[6], -sums[7], -sums[8]
    # Pn = (P0^-1 + J)^-1 in square-root form, never inverting P0 (which after a single
    # control step is rank 2 plus POSE_RESET_VAR I, condition number ~1e10):
    #   P0 = L L^T,  Pn = L (I + L^T J L)^-1 L^T,
    # the inner matrix has eigenvalues >= 1, so Pn is positive semi-definite by construction
    L = _chol3(ps.pose_cov_rows(), jitter=0.0)
    Jm = _sym3_congruence(L, J)
    inner = (1.0 + Jm[0], Jm[1], Jm[2], 1.0 + Jm[3], Jm[4], 1.0 + Jm[5])
    Pn = _lower3_sandwich(L, _sym3_inv(inner))
    dx = np.empty((M, 3))
    dx[:, 0] = Pn[0] * g0 + Pn[1] * g1 + Pn[2] * g2
    dx[:, 1] = Pn[1] * g0 + Pn[3] * g1 + Pn[4] * g2
    dx[:, 2] = Pn[2] * g0 + Pn[4] * g1 + Pn[5] * g2
    xv = ps.pose + dx
    Pout = _sym3_full(Pn) if full else Pn
    if not marginal:
        return xv, Pout, None
    valid = 1.0 if matches.valid is None else matches.valid
    quad = np.sum(v0 * t0 + v1 * t1, axis=0)
    quad -= g0 * dx[:, 0] + g1 * dx[:, 1] + g2 * dx[:, 2]
    n_obs = np.sum(np.broadcast_to(valid, det.shape), axis=0)
    # determinant lemma: det(H_x P0 H_x^T + Sf) = det(Sf) det(I + L^T J L)
    logdet = (np.sum(np.where(np.broadcast_to(valid, det.shape) > 0, np.log(det), 0.0),
                     axis=0) + np.log(_sym3_det(inner)))
    log_marginal = -0.5 * quad - 0.5 * logdet - n_obs * _LOG_2PI
    return xv, Pout, log_marginal


def proposal_relinearised(ps: ParticleSet, A: IntArray, z: FloatArray, R: FloatArray
                          ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Bailey's ``sample_proposal``: one EKF update of the pose per re-observed landmark, in
    turn, each relinearised at the pose mean the previous one left (``A`` ``(M, K)``: the slot
    of each observation ``z`` ``(K, 2)`` in each particle, negative for none).

    Also returns the log marginal likelihood of the re-observations, the sum of the
    innovations' log densities ``N(v_k; 0, S_k)`` along the chain.
    """
    xv = ps.pose.copy()
    Pv = ps.pose_cov.copy()
    rows_all = np.arange(ps.n_particles)
    log_marginal = np.zeros(ps.n_particles)
    for k in range(A.shape[1]):
        a = A[:, k]
        mask = a >= 0
        if not mask.any():
            continue
        rows = rows_all[mask]
        s = a[rows]
        mu = ps.gather("mean", rows, s)
        P = ps.gather("cov", rows, s)
        x = xv[rows]
        Pr = Pv[rows]
        zhat, Hx, Hm = _obs_jacobians(x, mu)
        Sf = Hm @ P @ np.swapaxes(Hm, 1, 2) + R
        PHt = Pr @ np.swapaxes(Hx, 1, 2)  # (n, 3, 2)
        S = Hx @ PHt + Sf
        Sinv, detS = _inv2(S)
        G = PHt @ Sinv  # (n, 3, 2) pose gain
        v = z[k] - zhat
        v[:, 1] = wrap_angle_fast(v[:, 1])
        xv[rows] = x + (G @ v[:, :, None])[:, :, 0]
        Pv[rows] = Pr - G @ np.swapaxes(PHt, 1, 2)
        log_marginal[rows] += (-0.5 * np.einsum("ni,nij,nj->n", v, Sinv, v)
                               - 0.5 * np.log(detS) - _LOG_2PI)
    return xv, 0.5 * (Pv + np.swapaxes(Pv, 1, 2)), log_marginal


def update_landmarks(ps: ParticleSet, matches: Matches, xs: FloatArray, R: FloatArray
                     ) -> FloatArray:
    """EKF updates of the associated landmarks at the sampled poses ``xs``.

    Returns the log-likelihood ``(M,)`` of the associated observations,
    ``sum_k log N(v_k; 0, H_m P H_m^T + R)``, evaluated before the update (Bailey's
    ``likelihood_given_xv``).
    """
    mu = matches.gather(ps, "mean")
    P = matches.gather(ps, "cov")
    v0, v1, hm, (q00, q01, q10, q11), (s00, s01, s11) = _innovation(
        xs, mu, P, matches.z, R)
    del hm  # (the temporaries of a large scan: every (K, M) array freed when unused)
    det = s00 * s11
    det -= s01 * s01
    idet = 1.0 / det
    # S^-1 = [[i00, -m01], [-m01, i11]] in place of S;  t = S^-1 v
    i00, m01, i11 = s11, s01, s00
    i00 *= idet
    m01 *= idet
    i11 *= idet
    del idet
    t0 = i00 * v0
    t0 -= m01 * v1
    t1 = i11 * v1
    t1 -= m01 * v0
    # -2 log N(v; 0, S) - 2 log(2 pi) = v^T S^-1 v + log det S
    ll = np.log(det, out=det)
    ll += v0 * t0
    ll += v1 * t1
    valid = matches.valid
    if valid is None:
        log_like = ll.sum(axis=0)
        log_like *= -0.5
        log_like -= ll.shape[0] * _LOG_2PI
    else:
        log_like = -0.5 * np.where(valid, ll, 0.0).sum(axis=0)
        log_like -= _LOG_2PI * np.count_nonzero(valid, axis=0)
    del ll, det, v0, v1
    # mean += W v = (P H_m^T) t;  P -= W (P H_m^T)^T with the gain W = P H_m^T S^-1
    new_mu = np.empty(mu.shape)
    np.multiply(q00, t0, out=new_mu[..., 0])
    new_mu[..., 0] += q01 * t1
    new_mu[..., 0] += mu[..., 0]
    np.multiply(q10, t0, out=new_mu[..., 1])
    new_mu[..., 1] += q11 * t1
    new_mu[..., 1] += mu[..., 1]
    del t0, t1
    w00 = q00 * i00
    w00 -= q01 * m01
    w01 = q01 * i11
    w01 -= q00 * m01
    w10 = q10 * i00
    w10 -= q11 * m01
    w11 = q11 * i11
    w11 -= q10 * m01
    del i00, m01, i11
    new_P = np.empty(P.shape)
    out = new_P[..., 0, 0]
    np.multiply(w00, q00, out=out)
    out += w01 * q01
    np.subtract(P[..., 0, 0], out, out=out)
    out = new_P[..., 0, 1]
    np.multiply(w00, q10, out=out)
    out += w01 * q11
    np.subtract(P[..., 0, 1], out, out=out)
    new_P[..., 1, 0] = out
    out = new_P[..., 1, 1]
    np.multiply(w10, q10, out=out)
    out += w11 * q11
    np.subtract(P[..., 1, 1], out, out=out)
    cnt = matches.gather(ps, "count") + 1
    values = {"mean": new_mu, "cov": new_P, "count": cnt}
    if matches.sig.any() or ps.has_signatures:  # else the running mean stays zero
        old = matches.gather(ps, "sig")
        values["sig"] = old + (matches.sig[:, None] - old) / cnt[..., None]
    matches.scatter(ps, values)
    return log_like


def initialise_landmarks(ps: ParticleSet, rr: IntArray, kk: IntArray, ss: IntArray,
                         z: FloatArray, sig: FloatArray, tags: IntArray, R: FloatArray) -> None:
    """Initialise landmarks in particles ``rr`` at slots ``ss`` from observations ``kk`` of
    ``z`` through the inverse sensor model ``g``, with covariance ``G_z R G_z^T``; ``sig`` and
    ``tags`` ``(K,)`` are each observation's signature and landmark id (or creation tag)."""
    x = ps.pose[rr]
    zz = z[kk]
    a = zz[:, 1] + x[:, 2]
    c, s_ = np.cos(a), np.sin(a)
    r = zz[:, 0]
    mean = np.stack([x[:, 0] + r * c, x[:, 1] + r * s_], -1)
    Gz = np.empty((rr.size, 2, 2))
    Gz[:, 0, 0] = c
    Gz[:, 0, 1] = -r * s_
    Gz[:, 1, 0] = s_
    Gz[:, 1, 1] = r * c
    cov = Gz @ R @ np.swapaxes(Gz, 1, 2)
    tag = tags[kk]
    ps.scatter(rr, ss, {"mean": mean, "cov": cov, "sig": sig[kk],
                        "count": np.ones(rr.size, np.int64), "id": tag,
                        "miss": np.zeros(rr.size, np.int64)})
