"""Accuracy and consistency metrics against ground truth.

Every map and trajectory metric comes twice, as evo reports them: in the frame the estimate lives
in (``landmark_rmse_m``, ``pose_rmse_m``) and after the least-squares SE(2) fit of the estimate
onto the truth (``landmark_rmse_aligned_m``, ``ate_rmse_m``). The fit is Umeyama's closed form
without scale (:func:`umeyama_se2`; Kabsch/Horn in 2-D): the first number measures drift plus
shape, the second shape alone. Each NEES uses the covariance of its own frame: the NEES in the
map's frame its covariances (``covs``, with the frame's drift), the aligned NEES the shape
covariances (``shape_covs``, the gauge removed: :mod:`mrslam.maps.shape`) rotated with the fit,
since the fit removes the common rigid motion from the errors; a map without shape covariances
falls back on ``covs`` there (``MapScore.aligned_covariance`` says which was used).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import transform_covariances, transform_points, wrap_angle
from mrslam.maps import LandmarkMap


def pose_nees(est: FloatArray, cov: FloatArray, truth: FloatArray) -> FloatArray:
    """Normalised estimation error squared of poses: ``e^T P^-1 e`` per row, ``(T,)``."""
    e = np.asarray(est, dtype=float) - np.asarray(truth, dtype=float)
    e[..., 2] = wrap_angle(e[..., 2])
    P = np.asarray(cov, dtype=float) + 1e-12 * np.eye(3)
    return np.einsum("ti,ti->t", e, np.linalg.solve(P, e[..., None])[..., 0])


def nees_band(dof: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square band for the mean NEES of ``runs`` runs of ``dof`` dimensions."""
    from scipy.stats import chi2  # lazily: scipy.stats costs ~1 s to import

    lo = chi2.ppf(0.5 * (1 - confidence), dof * runs) / runs
    hi = chi2.ppf(0.5 * (1 + confidence), dof * runs) / runs
    return float(lo), float(hi)


def position_rmse(est: FloatArray, truth: FloatArray) -> float:
    """RMS of the position error ``sqrt(mean(|p_est - p_true|^2))`` [m]."""
    d = np.asarray(est, dtype=float)[..., :2] - np.asarray(truth, dtype=float)[..., :2]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=-1)))) if d.size else float("nan")


def umeyama_se2(source_xy: FloatArray, target_xy: FloatArray) -> FloatArray:
    """The SE(2) transform ``T (3,)`` minimising ``sum |target_i - (R source_i + d)|^2``.

    Closed form (Horn 1987; Umeyama 1991, eq. 40-42 without scale): with centroids ``c_s``,
    ``c_t`` and centred points ``p_i``, ``q_i``,
    ``theta = atan2(sum p_i x q_i, sum p_i . q_i)`` and ``d = c_t - R(theta) c_s``.
    Points ``(N, 2)`` [m]; needs ``N >= 2`` distinct points for a unique rotation.
    """
    src = np.asarray(source_xy, dtype=float).reshape(-1, 2)
    dst = np.asarray(target_xy, dtype=float).reshape(-1, 2)
    if src.shape != dst.shape or src.shape[0] == 0:
        raise InputError(f"umeyama_se2: need matching non-empty point sets, got {src.shape} "
                         f"and {dst.shape}")
    cs, ct = src.mean(axis=0), dst.mean(axis=0)
    p, q = src - cs, dst - ct
    cross = float(np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]))
    dot = float(np.sum(p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1]))
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    d = ct - np.array([c * cs[0] - s * cs[1], s * cs[0] + c * cs[1]])
    return np.array([d[0], d[1], theta])


def absolute_trajectory_error(est: FloatArray, truth: FloatArray) -> tuple[float, FloatArray]:
    """ATE: RMS position error [m] after the best SE(2) alignment of ``est`` onto ``truth``.

    Rows with NaN in either are ignored. Returns the RMSE and the transform ``T_truth_est``.
    """
    e = np.asarray(est, dtype=float)
    g = np.asarray(truth, dtype=float)
    ok = np.all(np.isfinite(e[:, :2]), axis=1) & np.all(np.isfinite(g[:, :2]), axis=1)
    if ok.sum() < 2:
        return float("nan"), np.full(3, np.nan)
    T = umeyama_se2(e[ok, :2], g[ok, :2])
    d = transform_points(T, e[ok, :2]) - g[ok, :2]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)))), T


def trajectory_errors(est: FloatArray, truth: FloatArray) -> dict[str, float]:
    """``pose_rmse_m`` (own frame) and ``ate_rmse_m`` (after the SE(2) fit) of a trajectory."""
    e = np.asarray(est, dtype=float)
    g = np.asarray(truth, dtype=float)
    ok = np.all(np.isfinite(e[:, :2]), axis=1) & np.all(np.isfinite(g[:, :2]), axis=1)
    ate, _ = absolute_trajectory_error(e, g)
    return {"pose_rmse_m": position_rmse(e[ok], g[ok]), "ate_rmse_m": ate}


def _nees2(d: FloatArray, covs: FloatArray) -> FloatArray:
    return np.einsum("ni,ni->n", d, np.linalg.solve(covs, d[..., None])[..., 0])


def aligned_errors(means: FloatArray, covs: FloatArray, true_xy: FloatArray
                   ) -> tuple[float, float, FloatArray]:
    """Landmarks ``(N, 2)`` with covariances ``(N, 2, 2)`` against their true positions
    ``(N, 2)`` after the SE(2) fit of the means onto the truth (:func:`umeyama_se2`; needs two
    landmarks): the RMSE [m], the mean NEES with the covariances rotated by the fit, and the
    fit ``T_truth_map``."""
    T = umeyama_se2(means, true_xy)
    d = transform_points(T, means) - true_xy
    nees = _nees2(d, transform_covariances(T, covs))
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)))), float(np.mean(nees)), T


@dataclass(frozen=True)
class MapScore:
    """How an estimated map compares with the true landmarks it should hold."""

    rmse_m: float
    rmse_x_m: float
    rmse_y_m: float
    n_estimated: int
    n_seen: int
    n_matched: int
    n_duplicates: int
    n_missing: int
    nees_mean: float
    #: the same after the SE(2) fit of the map onto the truth (``T_truth_map``)
    rmse_aligned_m: float = float("nan")
    nees_aligned_mean: float = float("nan")
    T_truth_map: tuple[float, float, float] = (float("nan"),) * 3
    #: the covariance the aligned NEES used: ``"shape"`` (gauge removed) or ``"frame"``
    aligned_covariance: str = "frame"

    def metrics(self) -> dict[str, float]:
        """The four map numbers under their ``metrics.json`` names."""
        return {"landmark_rmse_m": self.rmse_m, "landmark_rmse_aligned_m": self.rmse_aligned_m,
                "landmark_nees_mean": self.nees_mean,
                "landmark_nees_aligned_mean": self.nees_aligned_mean}


def score_map(m: LandmarkMap, true_ids_of_map: NDArray[np.int64], true_xy: FloatArray,
              seen_ids: NDArray[np.int64]) -> MapScore:
    """Compare a map with the truth.

    Args:
        m: the estimated map, in the same frame as ``true_xy``.
        true_ids_of_map: ``(len(m),)`` the true landmark each estimated landmark stands for
            (its id under known association; the landmark that created it otherwise).
        true_xy: ``(N, 2)`` true positions indexed by true id.
        seen_ids: the true ids the robot observed at least once.

    The aligned numbers fit the map's means onto their true positions (:func:`umeyama_se2`),
    move means and shape covariances (:attr:`LandmarkMap.fit_covs`) with that transform and
    score again; they need two landmarks.
    """
    seen = np.unique(seen_ids)
    if len(m) == 0:
        return MapScore(float("nan"), float("nan"), float("nan"), 0, len(seen), 0, 0,
                        len(seen), float("nan"))
    tid = np.asarray(true_ids_of_map, dtype=np.int64)
    d = m.means - true_xy[tid]
    uniq, counts = np.unique(tid, return_counts=True)
    nees = _nees2(d, m.covs)
    aligned: dict[str, float] = {}
    T_fit = np.full(3, np.nan)
    if len(m) >= 2:
        rmse_a, nees_a, T_fit = aligned_errors(m.means, m.fit_covs, true_xy[tid])
        aligned = {"rmse_aligned_m": rmse_a, "nees_aligned_mean": nees_a}
    return MapScore(
        rmse_m=float(np.sqrt(np.mean(np.sum(d * d, axis=1)))),
        rmse_x_m=float(np.sqrt(np.mean(d[:, 0] ** 2))),
        rmse_y_m=float(np.sqrt(np.mean(d[:, 1] ** 2))),
        n_estimated=len(m),
        n_seen=len(seen),
        n_matched=len(uniq),
        n_duplicates=int(np.sum(counts - 1)),
        n_missing=len(np.setdiff1d(seen, uniq)),
        nees_mean=float(np.mean(nees)),
        T_truth_map=(float(T_fit[0]), float(T_fit[1]), float(T_fit[2])),
        aligned_covariance="frame" if m.shape_covs is None else "shape",
        **aligned,
    )


#: chi-square(2) at 99.73 % (the 3-sigma ellipse of a 2-D Gaussian)
THREE_SIGMA_CHI2 = 11.829


def mapped_twice(m: LandmarkMap, signature_threshold: float,
                 chi2: float = THREE_SIGMA_CHI2) -> int:
    """How many landmarks of ``m`` look like another one of it mapped again, with no truth
    needed: two entries nearer than their 3-sigma ellipses allow (``d^T (S_i + S_j)^-1 d <
    chi2``, with the map's gauge-free covariances where it has them: both share the frame's
    error) and signatures (widths [m]) within ``signature_threshold``. Entries linked so form
    groups; each group counts its entries beyond the first."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(m)
    if n < 2:
        return 0
    covs = m.covs if m.shape_covs is None else m.shape_covs
    # no pair farther apart than the largest two ellipses together can pass
    reach = math.sqrt(chi2 * 2.0 * float(np.linalg.eigvalsh(covs)[:, 1].max()))
    pairs = cKDTree(m.means).query_pairs(reach, output_type="ndarray")
    if pairs.size == 0:
        return 0
    i, j = pairs[:, 0], pairs[:, 1]
    d = m.means[i] - m.means[j]
    d2 = np.einsum("ki,kij,kj->k", d, np.linalg.inv(covs[i] + covs[j]), d)
    keep = (d2 < chi2) & (np.abs(m.signatures[i, 0] - m.signatures[j, 0])
                          <= signature_threshold)
    if not keep.any():
        return 0
    graph = coo_matrix((np.ones(int(keep.sum())), (i[keep], j[keep])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    linked = np.unique(np.concatenate([i[keep], j[keep]]))
    return int(linked.size - np.unique(labels[linked]).size)
