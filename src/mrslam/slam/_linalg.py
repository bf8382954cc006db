"""FastSLAM 2.0's small linear algebra, entrywise over batches of particles (NumPy).

Closed forms for 2x2 and symmetric 3x3 matrices held as tuples of their unique entries (each
an array over particles or observations): these run as a few whole-array operations where
``np.linalg`` would loop over tiny matrices. Also the observation model's innovations and
Jacobians in the forms the filter needs, and the constants the compiled kernels share
(:mod:`mrslam.slam._kernels` imports them from here, never from the filter).
"""

from __future__ import annotations

import math

import numpy as np

from mrslam.arrays import FloatArray
from mrslam.geometry import wrap_angle_fast

#: log(2 pi): minus the constant of a bivariate Gaussian's log density
_LOG_2PI = math.log(2.0 * math.pi)
#: covariance given to a pose right after it has been sampled (Bailey uses eps * I)
POSE_RESET_VAR = 1e-12
#: smallest pivot of a Cholesky factor (a variance [m^2 or rad^2] far below any that matters)
_PIVOT_FLOOR = 1e-30
#: :func:`mrslam.slam._kernels.known_scan`'s status codes (here, so that the ahead-of-time
#: module's users read them without importing Numba)
OK, GATE, GROW, NOT_FINITE = 0, 1, 2, 3


def _inv2(S: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Closed-form inverse and determinant of 2x2 matrices ``(..., 2, 2)``."""
    a = S[..., 0, 0]
    b = S[..., 0, 1]
    c = S[..., 1, 0]
    d = S[..., 1, 1]
    det = a * d - b * c
    inv = np.empty_like(S)
    inv[..., 0, 0] = d / det
    inv[..., 0, 1] = -b / det
    inv[..., 1, 0] = -c / det
    inv[..., 1, 1] = a / det
    return inv, det


def _obs_jacobians(
    pose: FloatArray, lm: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Predicted observation, ``H_x`` and ``H_m`` for broadcast batches of poses and landmarks."""
    dx = lm[..., 0] - pose[..., 0]
    dy = lm[..., 1] - pose[..., 1]
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    shape = dx.shape
    zhat = np.empty(shape + (2,))
    zhat[..., 0] = d
    zhat[..., 1] = wrap_angle_fast(np.arctan2(dy, dx) - pose[..., 2])
    Hm = np.empty(shape + (2, 2))
    Hm[..., 0, 0] = dx / d
    Hm[..., 0, 1] = dy / d
    Hm[..., 1, 0] = -dy / d2
    Hm[..., 1, 1] = dx / d2
    Hx = np.empty(shape + (2, 3))
    Hx[..., :, :2] = -Hm
    Hx[..., 0, 2] = 0.0
    Hx[..., 1, 2] = -1.0
    return zhat, Hx, Hm


Innovation = tuple[FloatArray, FloatArray, tuple[FloatArray, ...], tuple[FloatArray, ...],
                   tuple[FloatArray, ...]]


def _innovation(pose: FloatArray, mu: FloatArray, P: FloatArray, z: FloatArray,
                R: FloatArray, gain: bool = True) -> Innovation:
    """Innovations and the landmark part of their covariance, entrywise over ``(K, M)``
    (observation-major, so that every per-particle operand broadcasts along the contiguous
    axis: NumPy's inner loops then run over all particles at once).

    Args:
        pose: ``(M, 3)`` linearisation poses; mu ``(K, M, 2)``, P ``(K, M, 2, 2)`` landmarks;
            z ``(K, 2)`` observations; R the sensor covariance.

    Returns:
        ``v0, v1`` (range and wrapped bearing innovations), ``H_m`` entries ``(a, b, c, e)`` with
        ``H_m = [[a, b], [c, e]]`` (and ``H_x = [[-a, -b, 0], [-c, -e, -1]]``), ``P H_m^T``
        entries ``(q00, q01, q10, q11)`` (an empty tuple with ``gain=False``) and
        ``Sf = H_m P H_m^T + R`` entries ``(s00, s01, s11)``.
    """
    dx = mu[..., 0] - pose[:, 0]
    dy = mu[..., 1] - pose[:, 1]
    d2 = dx * dx
    d2 += dy * dy
    d = np.sqrt(d2)
    v0 = z[:, 0, None] - d
    v1 = z[:, 1, None] + pose[:, 2]
    v1 -= np.arctan2(dy, dx)
    v1 = wrap_angle_fast(v1)
    a_ = dx / d
    b_ = dy / d
    e_ = dx / d2
    c_ = dy / d2
    np.negative(c_, out=c_)
    l00, l01, l11 = P[..., 0, 0], P[..., 0, 1], P[..., 1, 1]
    q00 = l00 * a_
    q00 += l01 * b_
    q01 = l00 * c_
    q01 += l01 * e_
    q10 = l01 * a_
    q10 += l11 * b_
    q11 = l01 * c_
    q11 += l11 * e_
    s00 = a_ * q00
    s00 += b_ * q10
    s00 += R[0, 0]
    s01 = a_ * q01
    s01 += b_ * q11
    s01 += R[0, 1]
    s11 = c_ * q01
    s11 += e_ * q11
    s11 += R[1, 1]
    return v0, v1, (a_, b_, c_, e_), (q00, q01, q10, q11) if gain else (), (s00, s01, s11)


Sym3 = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]


def _sym3(P: FloatArray) -> Sym3:
    """Unique entries (00, 01, 02, 11, 12, 22) of symmetric 3x3 matrices ``(M, 3, 3)``."""
    return (P[:, 0, 0], 0.5 * (P[:, 0, 1] + P[:, 1, 0]), 0.5 * (P[:, 0, 2] + P[:, 2, 0]),
            P[:, 1, 1], 0.5 * (P[:, 1, 2] + P[:, 2, 1]), P[:, 2, 2])


def _sym3_full(p: Sym3) -> FloatArray:
    out = np.empty(p[0].shape + (3, 3))
    out[:, 0, 0] = p[0]
    out[:, 0, 1] = out[:, 1, 0] = p[1]
    out[:, 0, 2] = out[:, 2, 0] = p[2]
    out[:, 1, 1] = p[3]
    out[:, 1, 2] = out[:, 2, 1] = p[4]
    out[:, 2, 2] = p[5]
    return out


def _sym3_inv(p: Sym3) -> Sym3:
    """Inverse of symmetric 3x3 matrices by the adjugate, entrywise (fast for any batch size)."""
    a, b, c, d, e, f = p
    A = d * f - e * e
    B = c * e - b * f
    C = b * e - c * d
    det = a * A + b * B + c * C
    return (A / det, B / det, C / det, (a * f - c * c) / det, (b * c - a * e) / det,
            (a * d - b * b) / det)


def _sym3_det(p: Sym3) -> FloatArray:
    a, b, c, d, e, f = p
    return np.asarray(a * (d * f - e * e) + b * (c * e - b * f) + c * (b * e - c * d))


def _chol3(P: FloatArray | Sym3, jitter: float = POSE_RESET_VAR) -> Sym3:
    """Lower Cholesky factors (00, 10, 20, 11, 21, 22) of ``P + jitter I``, entrywise (``P``
    ``(M, 3, 3)`` or its unique entries as :func:`_sym3` gives them).

    Safe for positive semi-definite (even singular) ``P`` when ``jitter`` is 0: pivots are
    floored at ``_PIVOT_FLOOR`` and the off-diagonal factors clipped to the bounds every exact
    Cholesky factor obeys, ``|l_ij| <= sqrt(P_ii)``, so rounding on a near-zero pivot cannot blow
    up the factor.
    """
    a, b, c, d, e, f = P if isinstance(P, tuple) else _sym3(P)
    j = jitter
    floor = max(j, _PIVOT_FLOOR)
    sd = np.sqrt(np.maximum(d + j, 0.0))
    sf = np.sqrt(np.maximum(f + j, 0.0))
    l00 = np.sqrt(np.maximum(a + j, floor))
    l10 = np.minimum(np.maximum(b / l00, -sd), sd)
    l20 = np.minimum(np.maximum(c / l00, -sf), sf)
    l11 = np.sqrt(np.maximum(d + j - l10 * l10, floor))
    l21 = np.minimum(np.maximum((e - l20 * l10) / l11, -sf), sf)
    l22 = np.sqrt(np.maximum(f + j - l20 * l20 - l21 * l21, floor))
    return (l00, l10, l20, l11, l21, l22)


def _sym3_congruence(L: Sym3, J: Sym3) -> Sym3:
    """``L^T J L`` for lower factors ``L`` (as :func:`_chol3`) and symmetric ``J``, entrywise."""
    l00, l10, l20, l11, l21, l22 = L
    j00, j01, j02, j11, j12, j22 = J
    # columns of J L
    a00 = j00 * l00 + j01 * l10 + j02 * l20
    a10 = j01 * l00 + j11 * l10 + j12 * l20
    a20 = j02 * l00 + j12 * l10 + j22 * l20
    a01 = j01 * l11 + j02 * l21
    a11 = j11 * l11 + j12 * l21
    a21 = j12 * l11 + j22 * l21
    a02 = j02 * l22
    a12 = j12 * l22
    a22 = j22 * l22
    # L^T (J L): row i of L^T is column i of L
    return (l00 * a00 + l10 * a10 + l20 * a20, l00 * a01 + l10 * a11 + l20 * a21,
            l00 * a02 + l10 * a12 + l20 * a22, l11 * a11 + l21 * a21,
            l11 * a12 + l21 * a22, l22 * a22)


def _lower3_sandwich(L: Sym3, A: Sym3) -> Sym3:
    """``L A L^T`` for lower factors ``L`` and symmetric ``A``, entrywise."""
    l00, l10, l20, l11, l21, l22 = L
    a00, a01, a02, a11, a12, a22 = A
    # rows of L A
    b00 = l00 * a00
    b01 = l00 * a01
    b02 = l00 * a02
    b10 = l10 * a00 + l11 * a01
    b11 = l10 * a01 + l11 * a11
    b12 = l10 * a02 + l11 * a12
    b20 = l20 * a00 + l21 * a01 + l22 * a02
    b21 = l20 * a01 + l21 * a11 + l22 * a12
    b22 = l20 * a02 + l21 * a12 + l22 * a22
    # (L A) L^T: column j of L^T is row j of L
    return (b00 * l00, b00 * l10 + b01 * l11, b00 * l20 + b01 * l21 + b02 * l22,
            b10 * l10 + b11 * l11, b10 * l20 + b11 * l21 + b12 * l22,
            b20 * l20 + b21 * l21 + b22 * l22)


def _lower3_mul(L: Sym3, v: FloatArray) -> FloatArray:
    """``L v`` for lower-triangular factors from :func:`_chol3` and vectors ``(M, 3)``."""
    l00, l10, l20, l11, l21, l22 = L
    out = np.empty_like(v)
    out[:, 0] = l00 * v[:, 0]
    out[:, 1] = l10 * v[:, 0] + l11 * v[:, 1]
    out[:, 2] = l20 * v[:, 0] + l21 * v[:, 1] + l22 * v[:, 2]
    return out


def _lower3_solve(L: Sym3, v: FloatArray) -> FloatArray:
    """``L^-1 v`` by forward substitution."""
    l00, l10, l20, l11, l21, l22 = L
    out = np.empty_like(v)
    out[:, 0] = v[:, 0] / l00
    out[:, 1] = (v[:, 1] - l10 * out[:, 0]) / l11
    out[:, 2] = (v[:, 2] - l20 * out[:, 0] - l21 * out[:, 1]) / l22
    return out
