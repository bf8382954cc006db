"""The truth a real-data source has for scoring: true landmarks, the robots with true poses,
and what cannot be scored without the rest."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mrslam.arrays import FloatArray, IntArray
from mrslam.scoring.metrics import aligned_errors


@dataclass(frozen=True, eq=False)
class SourceTruth:
    """Where a run's data came from and the truth it has for scoring (no estimator sees it).

    Attributes:
        path: the MRCLAM folder or the log folder.
        kind: ``"dataset"`` (MRCLAM) or ``"log"`` (CSV log), for messages.
        start_s: the earliest robot's time origin [s]: time 0 of ``until_s`` and of the
            results' times.
        landmark_ids: ``(L,)`` ids of the true landmarks (empty without landmark truth).
        landmark_xy: ``(L, 2)`` their positions [m] (world frame).
        landmark_std: ``(L, 2)`` their survey standard deviations [m], None if not given.
        robots_with_truth: the robots whose true poses the data has.
        robot_ids: every robot run.
        n_unknown_barcodes: measurements dropped by the reader (MRCLAM's unknown barcodes).
        robot_truth_file, landmark_truth_file: the files that would hold the truth (messages).
    """

    path: Path
    kind: str
    start_s: float
    landmark_ids: IntArray
    landmark_xy: FloatArray
    landmark_std: FloatArray | None
    robots_with_truth: tuple[int, ...]
    robot_ids: tuple[int, ...]
    n_unknown_barcodes: int = 0
    robot_truth_file: str = "RobotN_Groundtruth.dat"
    landmark_truth_file: str = "Landmark_Groundtruth.dat"

    @property
    def has_groundtruth(self) -> bool:
        """Every robot's true poses are there."""
        return set(self.robot_ids) <= set(self.robots_with_truth)

    def landmark_position(self, subjects: IntArray) -> FloatArray:
        """True positions ``(K, 2)`` of landmark ids (NaN where unknown)."""
        out = np.full((subjects.shape[0], 2), np.nan)
        if self.landmark_ids.size == 0:
            return out
        lut = np.full(int(max(self.landmark_ids.max(initial=0), subjects.max(initial=0))) + 1,
                      -1, np.int64)
        lut[self.landmark_ids] = np.arange(self.landmark_ids.shape[0])
        idx = lut[subjects]
        ok = idx >= 0
        out[ok] = self.landmark_xy[idx[ok]]
        return out

    def trajectory_note(self) -> str:
        """What the trajectory error is computed from, or which truth it needs."""
        have = [r for r in self.robot_ids if r in self.robots_with_truth]
        lack = [r for r in self.robot_ids if r not in self.robots_with_truth]
        if not lack:
            return "computed per robot (ate_rmse_m)"
        need = (f"needs robot ground truth ({self.robot_truth_file}), which this {self.kind} "
                "does not have")
        if not have:
            return need
        return (f"computed for robot(s) {have} (ate_rmse_m); for robot(s) {lack} it " + need)

    def map_note(self) -> str | None:
        """None if the maps can be scored, else which truth that needs."""
        if self.landmark_ids.size:
            return None
        return (f"map errors (aligned RMSE, NEES) need landmark ground truth "
                f"({self.landmark_truth_file}), which this {self.kind} does not have")

    def aligned_map_score(self, means: FloatArray, covs: FloatArray, subjects: IntArray
                          ) -> dict[str, float | int]:
        """Landmarks ``(N, 2)`` with covariances ``(N, 2, 2)`` and subjects ``(N,)`` scored
        against the true landmarks after the best SE(2) fit onto them
        (:func:`~mrslam.scoring.metrics.aligned_errors`): needs no robot ground truth."""
        out: dict[str, float | int] = {}
        if self.landmark_ids.size == 0 or subjects.size == 0:
            return out
        xy_all = self.landmark_position(subjects)
        known = np.all(np.isfinite(xy_all), axis=1)
        out["without_truth"] = int(np.sum(~known))
        if known.sum() < 2:
            return out
        rmse, nees, _ = aligned_errors(means[known], covs[known], xy_all[known])
        out.update({"landmark_rmse_aligned_m": rmse, "landmark_nees_aligned_mean": nees,
                    "true_landmarks_mapped": int(np.unique(subjects[known]).size)})
        return out


__all__ = ["SourceTruth"]
