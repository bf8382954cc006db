"""Compiled (Numba) kernels of FastSLAM 2.0's hot path under known association.

Each kernel is one loop over the particles that does, in registers, what the NumPy path
(:mod:`mrslam.slam.particle_ekf`, :mod:`mrslam.slam.association`, :mod:`mrslam.slam.fastslam2`)
does with several hundred small NumPy calls per scan: the same expressions in the same order,
so the two agree to rounding (the tests hold them to 1e-9). The NumPy code stays the reference
and the path for unknown association (``FastSlam2(compiled=False)`` selects it everywhere); the
Python side of the compiled path is :mod:`mrslam.slam.compiled`.

Compiled once per machine and cached beside this file (``cache=True``), or ahead of time into
an extension module that needs no Numba at run time (:mod:`mrslam.slam.aot`); either is loaded
only when a filter first takes the compiled path (:func:`mrslam.slam.aot.kernels`), so
commands that never run FastSLAM do not pay for it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mrslam.slam._linalg import (
    _LOG_2PI,
    _PIVOT_FLOOR,
    GATE,
    GROW,
    NOT_FINITE,
    OK,
    POSE_RESET_VAR,
)

_TWO_PI = 2.0 * math.pi
_INV_2PI = 1.0 / _TWO_PI
_jit = njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _at_least(x: float, lo: float) -> float:
    """``np.maximum(x, lo)`` (NaN stays NaN)."""
    return lo if x < lo else x


@_jit
def _clip(x: float, lo: float, hi: float) -> float:
    """``np.minimum(np.maximum(x, lo), hi)`` (NaN stays NaN)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@_jit
def _wrap_fast(a: float) -> float:
    return a - _TWO_PI * np.rint(a * _INV_2PI)


@_jit
def _chol3(a: float, b: float, c: float, d: float, e: float, f: float, j: float
           ) -> tuple[float, float, float, float, float, float]:
    """:func:`mrslam.slam._linalg._chol3` of one matrix."""
    floor = j if j > _PIVOT_FLOOR else _PIVOT_FLOOR
    sd = math.sqrt(_at_least(d + j, 0.0))
    sf = math.sqrt(_at_least(f + j, 0.0))
    l00 = math.sqrt(_at_least(a + j, floor))
    l10 = _clip(b / l00, -sd, sd)
    l20 = _clip(c / l00, -sf, sf)
    l11 = math.sqrt(_at_least(d + j - l10 * l10, floor))
    l21 = _clip((e - l20 * l10) / l11, -sf, sf)
    l22 = math.sqrt(_at_least(f + j - l20 * l20 - l21 * l21, floor))
    return l00, l10, l20, l11, l21, l22


@_jit
def _innovation(mean: np.ndarray, cov: np.ndarray, f: int, x: float, y: float, th: float,
                r: float, bearing: float, R: np.ndarray
                ) -> tuple[float, float, float, float, float, float, float, float, float,
                           float, float, float, float, float, float, float]:
    """One re-observation ``(r, bearing)`` of the landmark at pool position ``f`` from the pose
    ``(x, y, th)``, as :func:`mrslam.slam._linalg._innovation` computes it: the innovation
    ``(v0, v1)``, ``H_m = [[a, b], [c, e]]``, the landmark covariance ``(l00, l01, l11)``,
    ``P H_m^T = [[q00, q01], [q10, q11]]`` and ``Sf = H_m P H_m^T + R`` ``(s00, s01, s11)``."""
    dx = mean[f, 0] - x
    dy = mean[f, 1] - y
    d2 = dx * dx + dy * dy
    d = math.sqrt(d2)
    v0 = r - d
    v1 = _wrap_fast(bearing + th - math.atan2(dy, dx))
    inv_d = 1.0 / d
    a = dx * inv_d
    b = dy * inv_d
    e = a * inv_d
    c = -(b * inv_d)
    l00, l01, l11 = cov[f, 0, 0], cov[f, 0, 1], cov[f, 1, 1]
    q00 = l00 * a + l01 * b
    q01 = l00 * c + l01 * e
    q10 = l01 * a + l11 * b
    q11 = l01 * c + l11 * e
    s00 = a * q00 + b * q10 + R[0, 0]
    s01 = a * q01 + b * q11 + R[0, 1]
    s11 = c * q01 + e * q11 + R[1, 1]
    return v0, v1, a, b, c, e, l00, l01, l11, q00, q01, q10, q11, s00, s01, s11


@_jit
def apply_increment(pose: np.ndarray, pcov: np.ndarray, delta: np.ndarray, S: np.ndarray
                    ) -> tuple[np.ndarray, bool]:
    """:func:`mrslam.slam.particle_ekf.apply_increment`: moves ``pose`` ``(M, 3)`` in place and
    returns the new entry-major pose covariances ``(3, 3, M)``; False (and nothing moved) when
    ``delta`` or ``S`` is not finite."""
    M = pose.shape[0]
    for i in range(3):
        if not math.isfinite(delta[i]):
            return pcov, False
        for j in range(3):
            if not math.isfinite(S[i, j]):
                return pcov, False
    out = np.empty((3, 3, M))
    s00, s01, s02 = S[0, 0], S[0, 1], S[0, 2]
    s11, s12, s22 = S[1, 1], S[1, 2], S[2, 2]
    hs, hd = 0.5 * (s00 + s11), 0.5 * (s00 - s11)
    for m in range(M):
        c = math.cos(pose[m, 2])
        s = math.sin(pose[m, 2])
        dxw = c * delta[0] - s * delta[1]
        dyw = s * delta[0] + c * delta[1]
        p00, p01, p02 = pcov[0, 0, m], pcov[0, 1, m], pcov[0, 2, m]
        p11, p12, p22 = pcov[1, 1, m], pcov[1, 2, m], pcov[2, 2, m]
        c2 = c * c - s * s
        s2 = c * s * 2.0
        rot = hd * c2 - s01 * s2
        n02 = p02 - dyw * p22
        n12 = dxw * p22 + p12
        n00 = p00 - (p02 + n02) * dyw + hs + rot
        n11 = (p12 + n12) * dxw + p11 + hs - rot
        n01 = dxw * p02 + p01 - dyw * n12 + hd * s2 + s01 * c2
        n02 = n02 + c * s02 - s * s12
        n12 = n12 + s * s02 + c * s12
        n22 = p22 + s22
        out[0, 0, m] = n00
        out[0, 1, m] = n01
        out[1, 0, m] = n01
        out[0, 2, m] = n02
        out[2, 0, m] = n02
        out[1, 1, m] = n11
        out[1, 2, m] = n12
        out[2, 1, m] = n12
        out[2, 2, m] = n22
        pose[m, 0] += dxw
        pose[m, 1] += dyw
        h = pose[m, 2] + delta[2]
        pose[m, 2] = (h + math.pi) % _TWO_PI - math.pi
    return out, True


@_jit
def gate_votes(pose: np.ndarray, pcov: np.ndarray, flat: np.ndarray, mean: np.ndarray,
               cov: np.ndarray, z: np.ndarray, R: np.ndarray, w: np.ndarray, gate: float
               ) -> np.ndarray:
    """The weight ``(K,)`` of the particles inside the known-id gate of each re-observation by
    the whole innovation covariance ``S = Sf + H_x P_v H_x^T``
    (:func:`mrslam.slam.association.known_gate`, when the gate by ``Sf`` alone in
    :func:`predicted_terms` has not passed them all)."""
    K, M = flat.shape
    inside = np.zeros(K)
    for m in range(M):
        x0, y0, th0 = pose[m, 0], pose[m, 1], pose[m, 2]
        p00, p01, p02 = pcov[0, 0, m], pcov[0, 1, m], pcov[0, 2, m]
        p11, p12, p22 = pcov[1, 1, m], pcov[1, 2, m], pcov[2, 2, m]
        for k in range(K):
            f = flat[k, m]
            (v0, v1, a, b, c, e, _, _, _, _, _, _, _, s00, s01,
             s11) = _innovation(mean, cov, f, x0, y0, th0, z[k, 0], z[k, 1],
                                R)
            y0_ = a * p00 + b * p01
            y1_ = a * p01 + b * p11
            S00 = a * y0_ + b * y1_ + s00
            u0 = c * p00 + e * p01 + p02
            u1 = c * p01 + e * p11 + p12
            S01 = a * u0 + b * u1 + s01
            S11 = c * p02 + e * p12 + p22 + c * u0 + e * u1 + s11
            num = (v0 * S11 - (2.0 * v1) * S01) * v0 + (v1 * v1) * S00
            if num < (S00 * S11 - S01 * S01) * gate:
                inside[k] += w[m]
    return inside


@_jit
def predicted_terms(pose: np.ndarray, flat: np.ndarray, mean: np.ndarray, cov: np.ndarray,
                    z: np.ndarray, R: np.ndarray, log_w: np.ndarray, gate: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The re-observations ``K`` at the predicted poses, one pass for the gate and the proposal
    (:func:`mrslam.slam.particle_ekf.proposal_batch`): per particle ``(M, 11)`` the sums
    ``J = sum_k h^T Sf^-1 h`` (6 unique entries), ``G = sum_k h^T Sf^-1 v`` (3),
    ``sum_k v^T Sf^-1 v`` and ``sum_k log det Sf``; and the weight ``(K,)`` of the particles
    for which each re-observation lies inside the known-id gate by ``Sf`` alone
    (:func:`mrslam.slam.association.known_gate`; the weights from the log-weights ``log_w``,
    some of which must be finite; ``gate`` <= 0 skips the votes)."""
    K, M = flat.shape
    terms = np.empty((M, 11))
    inside = np.zeros(K)
    w = weights_of(log_w) if gate > 0.0 else log_w
    for m in range(M):
        x0, y0, th0 = pose[m, 0], pose[m, 1], pose[m, 2]
        J0 = J1 = J2 = J3 = J4 = J5 = 0.0
        G0 = G1 = G2 = 0.0
        quad = 0.0
        logdet = 0.0
        for k in range(K):
            f = flat[k, m]
            (v0, v1, a, b, c, e, _, _, _, _, _, _, _, s00, s01,
             s11) = _innovation(mean, cov, f, x0, y0, th0, z[k, 0], z[k, 1],
                                R)
            det = s00 * s11 - s01 * s01
            iw = 1.0 / det
            i00 = s11 * iw
            m01 = s01 * iw
            i11 = s00 * iw
            t0 = i00 * v0 - m01 * v1
            t1 = i11 * v1 - m01 * v0
            u00 = i00 * a - m01 * c
            u10 = i11 * c - m01 * a
            u01 = i00 * b - m01 * e
            u11 = i11 * e - m01 * b
            J0 += a * u00 + c * u10
            J1 += a * u01 + c * u11
            J2 += c * i11 - a * m01
            J3 += b * u01 + e * u11
            J4 += e * i11 - b * m01
            J5 += i11
            G0 += a * t0 + c * t1
            G1 += b * t0 + e * t1
            G2 += t1
            nis = v0 * t0 + v1 * t1
            quad += nis
            logdet += math.log(det)
            if nis < gate:
                inside[k] += w[m]
        t = terms[m]
        t[0], t[1], t[2], t[3], t[4], t[5] = J0, J1, J2, J3, J4, J5
        t[6], t[7], t[8], t[9], t[10] = G0, G1, G2, quad, logdet
    return terms, inside


# one function: one compiled call per scan. A kernel call that has not run recently costs
# 15-45 us of cold caches, so the scan (proposal, sample, weights, landmark updates) is
# fused into this one kernel; do not split it.
@_jit
def known_update(pose: np.ndarray, pcov: np.ndarray, log_w: np.ndarray, terms: np.ndarray,
                 flat: np.ndarray, mean: np.ndarray, cov: np.ndarray, count: np.ndarray,
                 sig: np.ndarray, z: np.ndarray, zsig: np.ndarray, R: np.ndarray,
                 eps: np.ndarray, marginal: bool, signatures: bool
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, np.ndarray]:
    """One scan of re-observations ``K`` under known association, every particle matching the
    same landmarks (at the owned pool positions ``flat`` ``(K, M)``): the proposal
    (:func:`mrslam.slam.particle_ekf.proposal_batch`) from their :func:`predicted_terms`, the sample
    ``x_s = x_v + chol(P_v) eps``, the weights and the landmark EKF updates at ``x_s``
    (:func:`mrslam.slam.particle_ekf.update_landmarks`), written into the pool in place.

    Returns the sampled poses ``(M, 3)``, the unnormalised log-weights ``(M,)``, which
    particles' samples were not finite (their pose is the predicted one, as in the NumPy path)
    and how many, and the pose covariances reset to ``POSE_RESET_VAR I`` ``(3, 3, M)``.

    (Over 100 lines on purpose: one pass over the particles whose per-particle state, some
    twenty scalars of the proposal, sample and weight, stays in registers across the steps;
    split into functions it would have to be passed around, and the statements mirror the
    NumPy reference one for one.)
    """
    K, M = flat.shape
    xs_out = np.empty((M, 3))
    lw_out = np.empty(M)
    bad = np.zeros(M, np.bool_)
    n_bad = 0
    reset = np.zeros((3, 3, M))
    for m in range(M):
        x0, y0, th0 = pose[m, 0], pose[m, 1], pose[m, 2]
        p00, p01, p02 = pcov[0, 0, m], pcov[0, 1, m], pcov[0, 2, m]
        p11, p12, p22 = pcov[1, 1, m], pcov[1, 2, m], pcov[2, 2, m]
        reset[0, 0, m] = reset[1, 1, m] = reset[2, 2, m] = POSE_RESET_VAR
        # ---- proposal at the predicted pose from J = sum h^T Sf^-1 h, G = sum h^T Sf^-1 v
        t = terms[m]
        J0, J1, J2, J3, J4, J5 = t[0], t[1], t[2], t[3], t[4], t[5]
        G0, G1, G2, quad, logdet = t[6], t[7], t[8], t[9], t[10]
        g0, g1, g2 = -G0, -G1, -G2
        # Pn = L (I + L^T J L)^-1 L^T with P0 = L L^T (never inverting P0)
        l00, l10, l20, l11, l21, l22 = _chol3(p00, p01, p02, p11, p12, p22, 0.0)
        a00 = J0 * l00 + J1 * l10 + J2 * l20
        a10 = J1 * l00 + J3 * l10 + J4 * l20
        a20 = J2 * l00 + J4 * l10 + J5 * l20
        a01 = J1 * l11 + J2 * l21
        a11 = J3 * l11 + J4 * l21
        a21 = J4 * l11 + J5 * l21
        a02 = J2 * l22
        a12 = J4 * l22
        a22 = J5 * l22
        n0 = 1.0 + (l00 * a00 + l10 * a10 + l20 * a20)
        n1 = l00 * a01 + l10 * a11 + l20 * a21
        n2 = l00 * a02 + l10 * a12 + l20 * a22
        n3 = 1.0 + (l11 * a11 + l21 * a21)
        n4 = l11 * a12 + l21 * a22
        n5 = 1.0 + l22 * a22
        cA = n3 * n5 - n4 * n4
        cB = n2 * n4 - n1 * n5
        cC = n1 * n4 - n2 * n3
        det3 = n0 * cA + n1 * cB + n2 * cC
        i0 = cA / det3
        i1 = cB / det3
        i2 = cC / det3
        i3 = (n0 * n5 - n2 * n2) / det3
        i4 = (n1 * n2 - n0 * n4) / det3
        i5 = (n0 * n3 - n1 * n1) / det3
        b00 = l00 * i0
        b01 = l00 * i1
        b02 = l00 * i2
        b10 = l10 * i0 + l11 * i1
        b11 = l10 * i1 + l11 * i3
        b12 = l10 * i2 + l11 * i4
        b20 = l20 * i0 + l21 * i1 + l22 * i2
        b21 = l20 * i1 + l21 * i3 + l22 * i4
        b22 = l20 * i2 + l21 * i4 + l22 * i5
        P0_ = b00 * l00
        P1_ = b00 * l10 + b01 * l11
        P2_ = b00 * l20 + b01 * l21 + b02 * l22
        P3_ = b10 * l10 + b11 * l11
        P4_ = b10 * l20 + b11 * l21 + b12 * l22
        P5_ = b20 * l20 + b21 * l21 + b22 * l22
        dx0 = P0_ * g0 + P1_ * g1 + P2_ * g2
        dx1 = P1_ * g0 + P3_ * g1 + P4_ * g2
        dx2 = P2_ * g0 + P4_ * g1 + P5_ * g2
        xv0, xv1, xv2 = x0 + dx0, y0 + dx1, th0 + dx2
        # ---- the sample
        q0, q1, q2, q3, q4, q5 = _chol3(P0_, P1_, P2_, P3_, P4_, P5_, POSE_RESET_VAR)
        e0, e1, e2 = eps[m, 0], eps[m, 1], eps[m, 2]
        xs0 = q0 * e0 + xv0
        xs1 = q1 * e0 + q3 * e1 + xv1
        xs2 = q2 * e0 + q4 * e1 + q5 * e2 + xv2
        xs2 = (xs2 + math.pi) % _TWO_PI - math.pi
        if not (math.isfinite(xs0) and math.isfinite(xs1) and math.isfinite(xs2)):
            bad[m] = True
            n_bad += 1
            xs0, xs1, xs2 = x0, y0, th0
        xs_out[m, 0] = xs0
        xs_out[m, 1] = xs1
        xs_out[m, 2] = xs2
        # ---- weight
        if marginal:
            quad -= g0 * dx0 + g1 * dx1 + g2 * dx2
            logdet += math.log(det3)
            lw = log_w[m] + (-0.5 * quad - 0.5 * logdet - K * _LOG_2PI)
        else:
            r0, r1, r2, r3, r4, r5 = _chol3(p00, p01, p02, p11, p12, p22, POSE_RESET_VAR)
            d0 = xs0 - x0
            d1 = xs1 - y0
            dh = _wrap_fast(xs2 - th0)
            y0s = d0 / r0
            y1s = (d1 - r1 * y0s) / r3
            y2s = (dh - r2 * y0s - r4 * y1s) / r5
            lw = e0 * e0 + e1 * e1 + e2 * e2
            lw -= y0s * y0s + y1s * y1s + y2s * y2s
            lw *= 0.5
            lw += math.log((q0 * q3 * q5) / (r0 * r3 * r5))
            lw += log_w[m]
        # ---- landmark EKF updates at the sample, and their likelihood
        ll_sum = 0.0
        for k in range(K):
            f = flat[k, m]
            mx, my = mean[f, 0], mean[f, 1]
            (v0, v1, _, _, _, _, l00, l01, l11, q00, q01, q10, q11, s00, s01,
             s11) = _innovation(mean, cov, f, xs0, xs1, xs2, z[k, 0], z[k, 1],
                                R)
            det = s00 * s11 - s01 * s01
            idet = 1.0 / det
            i00 = s11 * idet
            m01 = s01 * idet
            i11 = s00 * idet
            t0 = i00 * v0 - m01 * v1
            t1 = i11 * v1 - m01 * v0
            if not marginal:
                ll_sum += math.log(det) + v0 * t0 + v1 * t1
            mean[f, 0] = q00 * t0 + q01 * t1 + mx
            mean[f, 1] = q10 * t0 + q11 * t1 + my
            w00 = q00 * i00 - q01 * m01
            w01 = q01 * i11 - q00 * m01
            w10 = q10 * i00 - q11 * m01
            w11 = q11 * i11 - q10 * m01
            c01 = l01 - (w00 * q10 + w01 * q11)
            cov[f, 0, 0] = l00 - (w00 * q00 + w01 * q01)
            cov[f, 0, 1] = c01
            cov[f, 1, 0] = c01
            cov[f, 1, 1] = l11 - (w10 * q10 + w11 * q11)
            n = count[f] + 1
            count[f] = n
            if signatures:
                sig[f, 0] = sig[f, 0] + (zsig[k, 0] - sig[f, 0]) / n
                sig[f, 1] = sig[f, 1] + (zsig[k, 1] - sig[f, 1]) / n
        if not marginal:
            lw += -0.5 * ll_sum - K * _LOG_2PI
        lw_out[m] = lw
    return xs_out, lw_out, bad, n_bad, reset


@_jit
def pose_stats(pose: np.ndarray, log_w: np.ndarray, pcov: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, bool]:
    """:func:`mrslam.slam.fastslam2.weighted_pose_stats` with the pose covariances, the
    weights from the log-weights ``log_w``; the flag is False (the rest meaningless) when no
    log-weight is finite."""
    M = pose.shape[0]
    if not _some_finite(log_w):
        return np.empty(3), np.empty((3, 3)), False
    w = weights_of(log_w)
    mx = my = sn = cs = 0.0
    for m in range(M):
        mx += w[m] * pose[m, 0]
        my += w[m] * pose[m, 1]
        sn += w[m] * math.sin(pose[m, 2])
        cs += w[m] * math.cos(pose[m, 2])
    mean = np.empty(3)
    mean[0] = mx
    mean[1] = my
    mean[2] = math.atan2(sn, cs)
    out = np.zeros((3, 3))
    for m in range(M):
        d0 = pose[m, 0] - mx
        d1 = pose[m, 1] - my
        d2 = _wrap_fast(pose[m, 2] - mean[2])
        wm = w[m]
        out[0, 0] += wm * (d0 * d0) + pcov[0, 0, m] * wm
        out[0, 1] += wm * (d0 * d1) + pcov[0, 1, m] * wm
        out[0, 2] += wm * (d0 * d2) + pcov[0, 2, m] * wm
        out[1, 1] += wm * (d1 * d1) + pcov[1, 1, m] * wm
        out[1, 2] += wm * (d1 * d2) + pcov[1, 2, m] * wm
        out[2, 2] += wm * (d2 * d2) + pcov[2, 2, m] * wm
    out[1, 0] = out[0, 1]
    out[2, 0] = out[0, 2]
    out[2, 1] = out[1, 2]
    return mean, out, True


@_jit
def _some_finite(log_w: np.ndarray) -> bool:
    """Whether the largest log-weight is finite (what the weights need)."""
    top = -np.inf
    for m in range(log_w.shape[0]):
        if log_w[m] > top:
            top = log_w[m]
    return math.isfinite(top)


@_jit
def weights_of(log_w: np.ndarray) -> np.ndarray:
    """:func:`mrslam.slam.resampling.normalise_log_weights` (the caller checks that some
    log-weight is finite)."""
    M = log_w.shape[0]
    mx = -np.inf
    for m in range(M):
        if log_w[m] > mx:
            mx = log_w[m]
    w = np.empty(M)
    total = 0.0
    for m in range(M):
        w[m] = math.exp(log_w[m] - mx)
        total += w[m]
    for m in range(M):
        w[m] /= total
    return w


@_jit
def normalise(lw: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """Normalised log-weights, the weights and ``N_eff = 1 / sum w^2`` from unnormalised
    log-weights ``lw``, as :meth:`mrslam.slam.FastSlam2._normalise_weights` computes them when
    every weight is finite; the flag is False (and the rest meaningless) when one is not."""
    M = lw.shape[0]
    mx = -np.inf
    log_w = np.empty(M)
    w = np.empty(M)
    for m in range(M):
        x = lw[m]
        if x != x:
            return log_w, w, 0.0, False
        if x > mx:
            mx = x
    if not math.isfinite(mx):
        return log_w, w, 0.0, False
    total = 0.0
    for m in range(M):
        e = math.exp(lw[m] - mx)
        w[m] = e
        total += e
    if not math.isfinite(total):
        return log_w, w, 0.0, False
    shift = mx + math.log(total)
    sq = 0.0
    for m in range(M):
        log_w[m] = lw[m] - shift
        w[m] /= total
        sq += w[m] * w[m]
    return log_w, w, 1.0 / sq, True


@_jit
def systematic(w: np.ndarray, u: float) -> np.ndarray:
    """:func:`mrslam.slam.resampling.systematic_resample` with the offset ``u`` drawn (the
    pointers ``(u + i) / M`` against the cumulative weights, the last one set to 1)."""
    M = w.shape[0]
    total = 0.0
    for m in range(M):
        total += w[m]
    cumulative = np.empty(M)
    acc = 0.0
    for m in range(M):
        acc += w[m] / total
        cumulative[m] = acc
    cumulative[M - 1] = 1.0
    out = np.empty(M, np.intp)
    j = 0
    for i in range(M):
        pos = (u + i) / M
        while j < M and cumulative[j] <= pos:  # searchsorted(side="right")
            j += 1
        out[i] = j if j < M else M - 1
    return out


@_jit
def _positions(table: np.ndarray, slots: np.ndarray, block: int) -> np.ndarray:
    """Flat pool positions ``(K, M)`` of ``slots`` in every particle (``locate_all``)."""
    K = slots.shape[0]
    M = table.shape[0]
    flat = np.empty((K, M), np.int64)
    for k in range(K):  # (the table is column-major: a column is contiguous)
        col = slots[k] // block
        off = slots[k] % block
        for m in range(M):
            flat[k, m] = table[m, col] * block + off
    return flat


@_jit
def known_scan(pose: np.ndarray, pcov: np.ndarray, log_w: np.ndarray, table: np.ndarray,
               refs: np.ndarray, free: np.ndarray, pool_mean: np.ndarray,
               pool_cov: np.ndarray, pool_count: np.ndarray, pool_sig: np.ndarray,
               pool_id: np.ndarray, slots: np.ndarray, cols: np.ndarray, z: np.ndarray,
               zsig: np.ndarray, R: np.ndarray, eps: np.ndarray, gate: float,
               marginal: bool, signatures: bool, stale: bool
               ) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int,
                          np.ndarray, np.ndarray, np.ndarray, float, bool]:
    """One scan of known-id re-observations (the same ``slots`` ``(K,)`` in every particle), in
    one call: the known-id gate by ``Sf`` (:func:`predicted_terms`), copy-on-write of the
    blocks to be written (table columns ``cols``, as :meth:`mrslam.slam.ParticleSet.own_all`: a
    block shared by ``r`` particles goes on with one of them, the others get copies from
    ``free``),
    the proposal, sample, weights and landmark updates (:func:`known_update`) and the
    normalised weights (:func:`normalise`).

    Returns ``(status, used, inside, xs, lw, bad, n_bad, pcov, log_w, w, n_eff, ok)``:
    ``status`` is :data:`OK`, or, with nothing changed but blocks copied (which changes no
    value), :data:`NOT_FINITE` (an observation is NaN or infinite), :data:`GATE` (some
    re-observation is outside the gate by ``Sf`` for half of the weight: ``inside`` holds the
    weights, for the full gate) or :data:`GROW` (``free`` ran out). ``used`` free blocks were
    taken from the front of ``free`` in every case. With ``stale`` (reference counts left
    stale by a compiled resampling) the blocks of the columns ``cols`` are recounted first:
    a block belongs to one table column, so the count of a column is exact for its blocks.
    """
    K = slots.shape[0]
    M = pose.shape[0]
    P, B = pool_mean.shape[0], pool_mean.shape[1]
    e3 = np.empty((0, 3))
    e1 = np.empty(0)
    eb = np.zeros(0, np.bool_)
    e33 = np.empty((3, 3, 0))
    for k in range(K):
        if not (math.isfinite(z[k, 0]) and math.isfinite(z[k, 1]) and math.isfinite(zsig[k, 0])
                and math.isfinite(zsig[k, 1])):
            return NOT_FINITE, 0, e1, e3, e1, eb, 0, e33, e1, e1, 0.0, False
    mean = pool_mean.reshape(P * B, 2)
    cov = pool_cov.reshape(P * B, 2, 2)
    count = pool_count.reshape(P * B)
    sig = pool_sig.reshape(P * B, 2)
    terms, inside = predicted_terms(pose, _positions(table, slots, B), mean, cov, z, R, log_w,
                                    gate)
    if gate > 0.0:
        for k in range(K):
            if not inside[k] >= 0.5:
                return GATE, 0, inside, e3, e1, eb, 0, e33, e1, e1, 0.0, False
    if stale:
        for j in range(cols.shape[0]):
            for m in range(M):
                refs[table[m, cols[j]]] = 0
        for j in range(cols.shape[0]):
            for m in range(M):
                refs[table[m, cols[j]]] += 1
        refs[0] = 0
    used = 0
    for j in range(cols.shape[0]):  # (column by column, as the table is stored)
        c = cols[j]
        for m in range(M):
            b = table[m, c]
            if b != 0 and refs[b] <= 1:
                continue
            if used == free.shape[0]:
                return GROW, used, inside, e3, e1, eb, 0, e33, e1, e1, 0.0, False
            nb = free[used]
            used += 1
            pool_mean[nb] = pool_mean[b]
            pool_cov[nb] = pool_cov[b]
            pool_count[nb] = pool_count[b]
            pool_sig[nb] = pool_sig[b]
            pool_id[nb] = pool_id[b]
            if b != 0:
                refs[b] -= 1
            refs[nb] = 1
            table[m, c] = nb
    xs, lw, bad, n_bad, reset = known_update(
        pose, pcov, log_w, terms, _positions(table, slots, B), mean, cov, count, sig, z, zsig,
        R, eps, marginal, signatures)
    if n_bad:
        return OK, used, inside, xs, lw, bad, n_bad, reset, e1, e1, 0.0, False
    log_w_new, w, n_eff, ok = normalise(lw)
    return OK, used, inside, xs, lw, bad, n_bad, reset, log_w_new, w, n_eff, ok


@_jit
def resample(w: np.ndarray, u: float, pose: np.ndarray, pcov: np.ndarray, n_lm: np.ndarray,
             table: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`mrslam.slam.resampling.systematic_resample` with the offset ``u`` drawn, then the
    chosen particles' pose, covariance, landmark count and block table (the reference counts
    are left to :meth:`mrslam.slam.ParticleSet.resample_systematic`'s caller to recount)."""
    index = systematic(w, u)
    M = index.shape[0]
    nb = table.shape[1]
    new_pose = np.empty((M, 3))
    new_pcov = np.empty((3, 3, M))
    new_n = np.empty(M, np.int64)
    new_table = np.empty((nb, M), np.int64).T  # (column-major, as the table is stored)
    for i in range(M):
        s = index[i]
        for a in range(3):
            new_pose[i, a] = pose[s, a]
            for b in range(3):
                new_pcov[a, b, i] = pcov[a, b, s]
        new_n[i] = n_lm[s]
    for c in range(nb):
        for i in range(M):
            new_table[i, c] = table[index[i], c]
    return new_pose, new_pcov, new_n, new_table


def warm_up() -> None:
    """Call every kernel once on a tiny problem, so that each is loaded from the cache (or
    compiled, on a machine's first run) now, not on the first scan that needs it: a filter's
    first resampling would otherwise pay the loading (milliseconds) mid-run
    (:func:`mrslam.slam.aot.kernels` calls it; importing this module compiles nothing)."""
    M, K, B = 2, 1, 8
    pose = np.zeros((M, 3))
    pose[:, 0] = 1.0
    pcov = np.zeros((3, 3, M))
    for i in range(3):
        pcov[i, i] = 1e-4
    log_w = np.full(M, -math.log(M))
    R = np.eye(2) * 1e-2
    table = np.zeros((M, 2), np.int64, order="F")  # (as stored: column-major)
    refs = np.zeros(1 + M, np.int64)
    pool_mean = np.zeros((1 + M, B, 2))
    pool_mean[:, :, 0] = 5.0
    pool_cov = np.zeros((1 + M, B, 2, 2))
    pool_cov[:, :, 0, 0] = pool_cov[:, :, 1, 1] = 1.0
    z = np.array([[4.0, 0.0]])
    slots = np.zeros(K, np.int64)
    apply_increment(pose, pcov, np.zeros(3), np.eye(3) * 1e-6)
    known_scan(pose, pcov, log_w, table, refs, np.arange(1, 1 + M), pool_mean, pool_cov,
               np.ones((1 + M, B), np.int64), np.zeros((1 + M, B, 2)),
               np.zeros((1 + M, B), np.int64), slots, slots, z, np.zeros((K, 2)), R,
               np.zeros((M, 3)), 1.0, False, False, True)
    gate_votes(pose, pcov, _positions(table, slots, B), pool_mean.reshape(-1, 2),
               pool_cov.reshape(-1, 2, 2), z, R, np.full(M, 0.5), 1.0)
    resample(np.full(M, 0.5), 0.5, pose, pcov, np.zeros(M, np.int64), table)
    pose_stats(pose, log_w, pcov)

