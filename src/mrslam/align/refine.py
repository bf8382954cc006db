"""Covariance-weighted least-squares alignment on SE(2) (beyond the paper).

Given correspondences ``(i, j)`` between landmark ``i`` of ``m`` and landmark ``j`` of ``m'``, the
transform ``T = (dx, dy, theta)`` minimises

    sum_k r_k^T W_k r_k  (+ (T - T_prior)^T P^-1 (T - T_prior)),
    r_k = p_i - (R(theta) p'_j + d),   W_k = (Sigma_i + R Sigma'_j R^T)^-1,

by Gauss-Newton. The returned covariance is the inverse of the Gauss-Newton information
``sum_k J_k^T W_k J_k (+ P^-1)``, with ``J_k`` the Jacobian of ``R p'_j + d`` with respect to
``(dx, dy, theta)``. The optional prior turns this into the fused maximum-likelihood estimate that
combines landmark correspondences with a rendezvous transform.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mrslam.align._checks import check_covariance, check_vector
from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import rot, wrap_angle

#: added to a prior covariance before inverting it, so an exact (zero) prior stays invertible
PRIOR_JITTER = 1e-12


def point_jacobian(T: ArrayLike, points: ArrayLike) -> FloatArray:
    """Jacobian of ``f(T, p) = R(theta) p + d`` with respect to ``T = (dx, dy, theta)``.

    Args:
        T: ``(3,)`` transform.
        points: ``(N, 2)`` points ``p`` in the source frame [m].

    Returns:
        ``(N, 2, 3)``: ``[[1, 0, -s x - c y], [0, 1, c x - s y]]`` per point.
    """
    t = np.asarray(T, dtype=float)
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    c, s = np.cos(t[2]), np.sin(t[2])
    J = np.zeros((p.shape[0], 2, 3))
    J[:, 0, 0] = 1.0
    J[:, 1, 1] = 1.0
    J[:, 0, 2] = -s * p[:, 0] - c * p[:, 1]
    J[:, 1, 2] = c * p[:, 0] - s * p[:, 1]
    return J


def transformed_covariances(
    T: ArrayLike, points: ArrayLike, covs: ArrayLike, cov_T: ArrayLike | None = None
) -> FloatArray:
    """Covariances of ``R p + d`` (eq. 11 corrected), optionally with the transform's uncertainty.

    ``Sigma' = R Sigma R^T + J_T cov_T J_T^T`` to first order, with ``J_T`` from
    :func:`point_jacobian`; the second term is dropped when ``cov_T`` is None. Point and transform
    errors are taken as independent.

    Args:
        T: ``(3,)`` transform.
        points: ``(N, 2)`` points in the source frame [m].
        covs: ``(N, 2, 2)`` their covariances [m^2].
        cov_T: ``(3, 3)`` covariance of ``T`` or None.

    Returns:
        ``(N, 2, 2)`` covariances in the target frame [m^2].
    """
    t = np.asarray(T, dtype=float)
    R = rot(t[2])
    C = np.asarray(covs, dtype=float).reshape(-1, 2, 2)
    out = R @ C @ R.T
    if cov_T is not None:
        J = point_jacobian(t, points)
        out = out + J @ np.asarray(cov_T, dtype=float) @ np.swapaxes(J, -1, -2)
    return 0.5 * (out + np.swapaxes(out, -1, -2))


@dataclass(frozen=True, eq=False)
class GaussNewtonSolution:
    """Outcome of :func:`gauss_newton_align`.

    Attributes:
        T: ``(3,)`` estimate.
        cov: ``(3, 3)`` inverse Gauss-Newton information.
        chi2: sum of squared Mahalanobis residuals of the correspondences (prior term excluded).
        rms_residual_m: RMS of the correspondences' Euclidean residuals [m].
        iterations: Gauss-Newton iterations run.
    """

    T: FloatArray
    cov: FloatArray
    chi2: float
    rms_residual_m: float
    iterations: int


def _residuals(
    T: FloatArray,
    p_m: FloatArray,
    S_m: FloatArray,
    p_o: FloatArray,
    S_o: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Residuals ``(K, 2)``, information matrices ``(K, 2, 2)`` and Jacobians ``(K, 2, 3)``."""
    R = rot(T[2])
    r = p_m - (p_o @ R.T + T[:2])
    S = S_m + R @ S_o @ R.T
    W = np.asarray(np.linalg.inv(S), dtype=np.float64)
    return r, W, point_jacobian(T, p_o)


def gauss_newton_align(
    means_m: ArrayLike,
    covs_m: ArrayLike,
    means_o: ArrayLike,
    covs_o: ArrayLike,
    T0: ArrayLike,
    *,
    iterations: int = 10,
    huber_k: float | None = 3.0,
    prior_T: ArrayLike | None = None,
    prior_cov: ArrayLike | None = None,
    tol: float = 1e-10,
) -> GaussNewtonSolution:
    """Weighted least-squares SE(2) alignment of corresponding points (beyond the paper).

    Args:
        means_m: ``(K, 2)`` positions in ``m`` [m] (row ``k`` corresponds to row ``k`` of
            ``means_o``).
        covs_m: ``(K, 2, 2)`` their covariances [m^2].
        means_o: ``(K, 2)`` positions in ``m'`` [m].
        covs_o: ``(K, 2, 2)`` their covariances [m^2].
        T0: ``(3,)`` initial transform.
        iterations: maximum number of Gauss-Newton steps.
        huber_k: Huber threshold on the Mahalanobis residual (robust re-weighting); None for plain
            least squares.
        prior_T: ``(3,)`` optional Gaussian prior on ``T`` (e.g. the rendezvous transform).
        prior_cov: ``(3, 3)`` its covariance (required with ``prior_T``).
        tol: stop when the step's norm falls below this.

    Returns:
        The solution; with fewer than two correspondences and no prior the information is singular
        and ``cov`` holds ``inf`` on the diagonal.

    Raises:
        InputError: mismatched shapes, NaN/inf, or a prior covariance that is not PSD.
    """
    p_m = np.asarray(means_m, dtype=float)
    k = p_m.shape[0] if p_m.ndim else 0
    p_m = check_vector(p_m, (k, 2), "means_m")
    S_m = check_vector(covs_m, (k, 2, 2), "covs_m")
    p_o = check_vector(means_o, (k, 2), "means_o")
    S_o = check_vector(covs_o, (k, 2, 2), "covs_o")
    T = np.array(check_vector(T0, (3,), "T0"))
    info_prior: FloatArray = np.zeros((3, 3))
    Tp = np.zeros(3)
    if prior_T is not None:
        if prior_cov is None:
            raise InputError("prior_cov: required when prior_T is given")
        Tp = check_vector(prior_T, (3,), "prior_T")
        P = check_covariance(prior_cov, 3, "prior_cov") + PRIOR_JITTER * np.eye(3)
        info_prior = np.asarray(np.linalg.inv(P), dtype=np.float64)
    n_iter = 0
    H = info_prior.copy()
    for n_iter in range(1, iterations + 1):  # noqa: B007 - n_iter reported after the loop
        r, W, J = _residuals(T, p_m, S_m, p_o, S_o)
        if huber_k is not None and r.shape[0]:
            maha = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", r, W, r), 0.0))
            w = np.where(maha <= huber_k, 1.0, huber_k / np.maximum(maha, 1e-300))
            W = W * w[:, None, None]
        JtW = np.swapaxes(J, -1, -2) @ W
        H = np.einsum("kij,kjl->il", JtW, J) + info_prior
        g = np.einsum("kij,kj->i", JtW, r)
        if prior_T is not None:
            e = T - Tp
            e[2] = wrap_angle(e[2])
            g = g - info_prior @ e
        try:
            step = np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            break
        T = T + step
        T[2] = float(wrap_angle(T[2]))
        if float(np.linalg.norm(step)) < tol:
            break
    r, W, J = _residuals(T, p_m, S_m, p_o, S_o)
    if huber_k is not None and r.shape[0]:
        maha = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", r, W, r), 0.0))
        w = np.where(maha <= huber_k, 1.0, huber_k / np.maximum(maha, 1e-300))
        Ww = W * w[:, None, None]
    else:
        Ww = W
    H = np.einsum("kji,kjl,klm->im", J, Ww, J) + info_prior
    cov: FloatArray
    if np.linalg.matrix_rank(H) < 3:
        cov = np.diag(np.full(3, np.inf))
    else:
        cov = np.linalg.inv(H)
        cov = 0.5 * (cov + cov.T)
    chi2 = float(np.einsum("ki,kij,kj->", r, W, r)) if r.shape[0] else 0.0
    rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1)))) if r.shape[0] else float("nan")
    return GaussNewtonSolution(T=T, cov=cov, chi2=chi2, rms_residual_m=rms, iterations=n_iter)


def common_mode_covariance(T: ArrayLike, cov_T: ArrayLike, self_points: ArrayLike,
                           self_covs: ArrayLike, heading_var: float = 0.0) -> FloatArray:
    """``cov_T`` of a transform fitted to landmarks of map ``m``, plus ``m``'s own error there.

    :func:`gauss_newton_align` treats the landmarks' errors as independent, so its covariance
    says how well ``T`` fits the self map ``m``, and shrinks as ``1/K`` with ``K`` landmarks. In
    ``m``'s true frame the follower's landmarks also carry the error that ``m`` has in that
    region, common to every landmark of it (drift): a translation of covariance the mean of
    ``self_covs`` and a rotation about the landmarks' centroid ``c`` of variance ``heading_var``
    (e.g. the self robot's heading marginal there). That part does not shrink with ``K``::

        cov = cov_T + [[mean(S_i), 0], [0, 0]] + heading_var g g^T
        g = (-(d_y - c_y), d_x - c_x, 1)

    (a rotation by ``a`` about ``c`` moves ``d`` by ``a J (d - c)``, ``J`` the 90 degree rotation).

    Args:
        T: ``(3,)`` the transform ``(d_x, d_y, theta)``.
        cov_T: ``(3, 3)`` its covariance from the fit.
        self_points: ``(K, 2)`` the self map's landmarks the fit used; ``self_covs`` ``(K, 2, 2)``.
        heading_var: variance of the self map's heading error in that region [rad^2].
    """
    Tv = check_vector(T, (3,), "T")
    C = check_covariance(cov_T, 3, "cov_T")
    pts = np.asarray(self_points, dtype=float).reshape(-1, 2)
    covs = np.asarray(self_covs, dtype=float).reshape(-1, 2, 2)
    if pts.shape[0] == 0 or covs.shape[0] != pts.shape[0]:
        raise InputError("self_points, self_covs: need K >= 1 matching points and covariances")
    if not (np.isfinite(heading_var) and heading_var >= 0.0):
        raise InputError(f"heading_var: must be finite and >= 0, got {heading_var!r}")
    c = pts.mean(axis=0)
    out = C.copy()
    out[:2, :2] += covs.mean(axis=0)
    g = np.array([-(Tv[1] - c[1]), Tv[0] - c[0], 1.0])
    out += float(heading_var) * np.outer(g, g)
    return 0.5 * (out + out.T)
