"""Kalman fusion of duplicate landmarks (paper eq. 12-13, NOTES.md), vectorised over landmarks."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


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
    p_s = np.asarray(means_self, dtype=float).reshape(-1, 2)
    S_s = np.asarray(covs_self, dtype=float).reshape(-1, 2, 2)
    p_o = np.asarray(means_other, dtype=float).reshape(-1, 2)
    S_o = np.asarray(covs_other, dtype=float).reshape(-1, 2, 2)
    if p_s.shape[0] == 0:
        return p_s.copy(), S_s.copy()
    S_sum = S_s + S_o
    # K = S_s S_sum^-1  <=>  K^T = S_sum^-1 S_s (both symmetric)
    K = np.swapaxes(np.linalg.solve(S_sum, S_s), -1, -2)
    p = p_s + (K @ (p_o - p_s)[..., None])[..., 0]
    S = S_s - K @ S_s
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    return p, S
