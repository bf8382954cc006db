"""A map's covariance with its frame's gauge removed (the shape covariance).

A SLAM map's landmark marginals ``Sigma_i`` hold two things: how well the map knows where its
landmarks are relative to one another (its shape) and where the whole map sits in its frame (the
drift of the robot that built it, common to every landmark: a translation and a rotation). A
comparison through a rigid fit (an SE(2) alignment onto another map or onto the truth) removes
the second from the errors, so it must be removed from the covariance too.

Linearised, the least-squares SE(2) fit of ``N`` points ``p_i`` moves them by ``G dT`` with
``G`` the ``(2N, 3)`` stack of ``G_i = [[1, 0, -(y_i - c_y)], [0, 1, x_i - c_x]]`` (``c`` the
centroid); the errors after the fit are ``P e`` with ``P = I - G (G^T G)^-1 G^T`` (the fit of
:func:`mrslam.scoring.metrics.umeyama_se2` is unweighted, so is ``P``). Their covariance is
``P Sigma P^T``, ``Sigma`` the ``(2N, 2N)`` joint covariance of the landmarks; its 2x2 diagonal
blocks are the shape covariances. Adding any common rigid motion ``G C G^T`` to ``Sigma``
leaves them unchanged (``P G = 0``), which is the property a test checks.

The smoother computes them from its joint marginal (:mod:`mrslam.slam.smoother`). FastSLAM's
maps carry none yet (issue 23: its particles' common drift is in no covariance), so users fall
back on their frame covariances there.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.errors import InputError

#: relative floor on each shape block (of the block's trace), so that a block stays positive
#: definite where the projection leaves it nearly singular (a map of two landmarks)
SHAPE_FLOOR = 1e-6


def rigid_basis(points: ArrayLike) -> FloatArray:
    """``G`` ``(2N, 3)``: the first-order motion of ``points`` ``(N, 2)`` under a small rigid
    motion ``(dx, dy, dtheta)`` about their centroid."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    c = p - p.mean(axis=0) if p.shape[0] else p
    G = np.zeros((p.shape[0], 2, 3))
    G[:, 0, 0] = 1.0
    G[:, 1, 1] = 1.0
    G[:, 0, 2] = -c[:, 1]
    G[:, 1, 2] = c[:, 0]
    return G.reshape(-1, 3)


def gauge_projection(points: ArrayLike) -> FloatArray:
    """``P = I - G (G^T G)^+ G^T`` ``(2N, 2N)``: what remains of errors after the fit."""
    G = rigid_basis(points)
    return np.eye(G.shape[0]) - G @ np.linalg.pinv(G.T @ G) @ G.T


def _floored_blocks(S: FloatArray) -> FloatArray:
    """The 2x2 diagonal blocks ``(N, 2, 2)`` of ``S`` ``(2N, 2N)``, symmetrised, with a floor of
    ``SHAPE_FLOOR`` times the mean block trace (at least 1e-12 m^2)."""
    n = S.shape[0] // 2
    idx = np.arange(n)
    blocks = S.reshape(n, 2, n, 2)[idx, :, idx, :]
    blocks = 0.5 * (blocks + np.swapaxes(blocks, 1, 2))
    tr = np.trace(blocks, axis1=1, axis2=2)
    floor = np.full(n, SHAPE_FLOOR * max(float(np.mean(tr)), 1e-12 / SHAPE_FLOOR))
    return np.asarray(blocks + floor[:, None, None] * np.eye(2), dtype=np.float64)


def gauge_free_covariances(means: ArrayLike, joint_cov: ArrayLike) -> FloatArray:
    """The shape covariances ``(N, 2, 2)`` of landmarks ``means`` ``(N, 2)`` [m] with joint
    covariance ``joint_cov`` ``(2N, 2N)`` [m^2] ordered ``(x_1, y_1, x_2, ...)``: the diagonal
    blocks of ``P Sigma P^T`` (module docstring).

    Raises:
        InputError: mismatched shapes or non-finite values.
    """
    p = np.asarray(means, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    S = np.asarray(joint_cov, dtype=float)
    if S.shape != (2 * n, 2 * n) or not np.all(np.isfinite(S)) or not np.all(np.isfinite(p)):
        raise InputError(f"joint_cov: expected a finite ({2 * n}, {2 * n}) matrix for {n} "
                         f"landmarks, got shape {S.shape}")
    if n == 0:
        return np.zeros((0, 2, 2))
    P = gauge_projection(p)
    return _floored_blocks(P @ S @ P.T)
