"""Kalman fusion of duplicate landmarks (paper eq. 12-13, NOTES.md), vectorised over landmarks."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray


def _estimates(means_self: ArrayLike, covs_self: ArrayLike, means_other: ArrayLike,
               covs_other: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The two estimates as ``(K, 2)`` means and ``(K, 2, 2)`` covariances."""
    return (np.asarray(means_self, dtype=float).reshape(-1, 2),
            np.asarray(covs_self, dtype=float).reshape(-1, 2, 2),
            np.asarray(means_other, dtype=float).reshape(-1, 2),
            np.asarray(covs_other, dtype=float).reshape(-1, 2, 2))


def kalman_fuse(
    means_self: ArrayLike, covs_self: ArrayLike, means_other: ArrayLike, covs_other: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Fuse two Gaussian estimates of the same landmarks (eq. 12-13).

    ``K = S_self (S_self + S'_other)^-1``, ``p = p_self + K (p'_other - p_self)``,
    ``S = S_self - K S_self`` (symmetrised). This equals the information-form product of the two
    Gaussians: ``S^-1 = S_self^-1 + S'^-1``, ``S^-1 p = S_self^-1 p_self + S'^-1 p'``.

    Args:
        means_self: ``(K, 2)`` [m]; ``covs_self`` ``(K, 2, 2)`` [m^2].
        means_other: ``(K, 2)`` already in the same frame; ``covs_other`` ``(K, 2, 2)``.

    Returns:
        ``(means (K, 2), covs (K, 2, 2))``.
    """
    p_s, S_s, p_o, S_o = _estimates(means_self, covs_self, means_other, covs_other)
    if p_s.shape[0] == 0:
        return p_s.copy(), S_s.copy()
    S_sum = S_s + S_o
    # K = S_s S_sum^-1  <=>  K^T = S_sum^-1 S_s (both symmetric)
    K = np.swapaxes(np.linalg.solve(S_sum, S_s), -1, -2)
    p = p_s + (K @ (p_o - p_s)[..., None])[..., 0]
    S = S_s - K @ S_s
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    return p, S


def _ci_weights(X: FloatArray, Y: FloatArray) -> FloatArray:
    """Covariance intersection's weights ``w`` ``(K,)`` of the information matrices ``X`` (self)
    and ``Y`` (other): the ``w`` in [0, 1] maximising ``det(w X + (1 - w) Y)``."""
    D = X - Y
    # det(Y + w D) = det Y + w (Y00 D11 + Y11 D00 - Y01 D10 - Y10 D01) + w^2 det D
    b = (Y[:, 0, 0] * D[:, 1, 1] + Y[:, 1, 1] * D[:, 0, 0]
         - Y[:, 0, 1] * D[:, 1, 0] - Y[:, 1, 0] * D[:, 0, 1])
    a = np.linalg.det(D)
    c = np.linalg.det(Y)

    def info_det(w: FloatArray) -> FloatArray:
        return c + b * w + a * w * w

    with np.errstate(divide="ignore", invalid="ignore"):
        w_stat = np.where(a < 0, -b / (2 * a), 0.0)
    w_stat = np.clip(np.nan_to_num(w_stat), 0.0, 1.0)
    cand = np.stack([np.zeros_like(a), np.ones_like(a), w_stat])
    return np.asarray(cand[np.argmax(info_det(cand), axis=0), np.arange(a.size)])


def fusion_gains(covs_self: ArrayLike, covs_other: ArrayLike,
                 method: str = "kalman") -> tuple[FloatArray, FloatArray]:
    """The gains ``(A, B)`` ``(K, 2, 2)`` of a fused mean ``p = A p_self + B p'_other``
    (``A + B = I``) of :func:`kalman_fuse` (``method="kalman"``) or
    :func:`covariance_intersection`: what carries another error of the two estimates (e.g.
    their shape errors, ``A S A^T + B S' B^T``) into the fused landmark."""
    S_s = np.asarray(covs_self, dtype=float).reshape(-1, 2, 2)
    S_o = np.asarray(covs_other, dtype=float).reshape(-1, 2, 2)
    if S_s.shape[0] == 0:
        return S_s.copy(), S_o.copy()
    if method == "kalman":
        B = np.swapaxes(np.linalg.solve(S_s + S_o, S_s), -1, -2)
    else:
        X = np.asarray(np.linalg.inv(S_s), dtype=np.float64)
        Y = np.asarray(np.linalg.inv(S_o), dtype=np.float64)
        w = _ci_weights(X, Y)
        info = w[:, None, None] * X + (1.0 - w)[:, None, None] * Y
        B = np.linalg.solve(info, (1.0 - w)[:, None, None] * Y)
    return np.eye(2) - B, B


def covariance_intersection(
    means_self: ArrayLike, covs_self: ArrayLike, means_other: ArrayLike, covs_other: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Fuse two estimates of the same landmarks whose cross-correlation is unknown
    (covariance intersection, Julier and Uhlmann 1997), vectorised over landmarks.

    ``S^-1 = w S_self^-1 + (1 - w) S'^-1``, ``S^-1 p = w S_self^-1 p_self + (1 - w) S'^-1 p'``
    with ``w`` in [0, 1] minimising ``det S`` per landmark. Consistent whatever the correlation
    between the two estimates, where the Kalman update (:func:`kalman_fuse`) assumes none and
    shrinks the covariance as if the evidence were new. For 2x2 information matrices
    ``det(Y + w (X - Y))`` is a quadratic in ``w``, so the optimum is in closed form (an end
    point or the stationary point).

    Args:
        means_self: ``(K, 2)`` [m]; ``covs_self`` ``(K, 2, 2)`` [m^2].
        means_other: ``(K, 2)`` already in the same frame; ``covs_other`` ``(K, 2, 2)``.

    Returns:
        ``(means (K, 2), covs (K, 2, 2))``.
    """
    p_s, S_s, p_o, S_o = _estimates(means_self, covs_self, means_other, covs_other)
    if p_s.shape[0] == 0:
        return p_s.copy(), S_s.copy()
    X = np.asarray(np.linalg.inv(S_s), dtype=np.float64)
    Y = np.asarray(np.linalg.inv(S_o), dtype=np.float64)
    w = _ci_weights(X, Y)
    info = w[:, None, None] * X + (1.0 - w)[:, None, None] * Y
    S = np.linalg.inv(info)
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    rhs = w[:, None] * (X @ p_s[..., None])[..., 0] + (1.0 - w)[:, None] * (
        Y @ p_o[..., None])[..., 0]
    p = (S @ rhs[..., None])[..., 0]
    return p, S
