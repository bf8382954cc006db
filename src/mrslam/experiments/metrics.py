"""Accuracy and consistency metrics against ground truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrslam.geometry import wrap_angle
from mrslam.maps import LandmarkMap

FloatArray = NDArray[np.float64]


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


def score_map(m: LandmarkMap, true_ids_of_map: NDArray[np.int64], true_xy: FloatArray,
              seen_ids: NDArray[np.int64]) -> MapScore:
    """Compare a map with the truth.

    Args:
        m: the estimated map, in the same frame as ``true_xy``.
        true_ids_of_map: ``(len(m),)`` the true landmark each estimated landmark stands for
            (its id under known association; the landmark that created it otherwise).
        true_xy: ``(N, 2)`` true positions indexed by true id.
        seen_ids: the true ids the robot observed at least once.
    """
    seen = np.unique(seen_ids)
    if len(m) == 0:
        return MapScore(float("nan"), float("nan"), float("nan"), 0, len(seen), 0, 0,
                        len(seen), float("nan"))
    tid = np.asarray(true_ids_of_map, dtype=np.int64)
    d = m.means - true_xy[tid]
    uniq, counts = np.unique(tid, return_counts=True)
    nees = np.einsum("ni,ni->n", d, np.linalg.solve(m.covs, d[..., None])[..., 0])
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
    )
