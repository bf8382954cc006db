"""The truth a real-data source has for scoring: true landmarks, the robots with true poses,
and what cannot be scored without the rest."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from mrslam.arrays import FloatArray, IntArray
from mrslam.events import EventLog, Odometry, TruePose
from mrslam.geometry import between, inverse, transform_points, wrap_angle
from mrslam.scoring.gps import GpsTruth
from mrslam.scoring.metrics import aligned_errors

#: true poses further apart than this [s] are a gap in the truth: the instants between them are
#: not scored (nothing is interpolated across it)
TRUTH_GAP_S = 1.0


def interpolate_pose(groundtruth: FloatArray, times_s: FloatArray,
                     max_gap_s: float | None = None) -> FloatArray:
    """Poses ``(T, 3)`` at ``times_s`` by linear interpolation of ``(G, 4)`` ground truth rows
    (time, x, y, heading; heading unwrapped first); NaN outside the ground truth's time span
    and, with ``max_gap_s``, between two true poses more than ``max_gap_s`` apart."""
    t = groundtruth[:, 0]
    q = np.asarray(times_s, dtype=float)
    out = np.full((q.shape[0], 3), np.nan)
    if t.size == 0:
        return out
    ok = (q >= t[0]) & (q <= t[-1])
    if max_gap_s is not None and t.size > 1:
        k = np.clip(np.searchsorted(t, q, side="right"), 1, t.size - 1)
        ok &= (t[k] - t[k - 1] <= max_gap_s) | (q == t[k - 1]) | (q == t[k])
    heading = np.unwrap(groundtruth[:, 3])
    out[ok, 0] = np.interp(q[ok], t, groundtruth[:, 1])
    out[ok, 1] = np.interp(q[ok], t, groundtruth[:, 2])
    out[ok, 2] = wrap_angle(np.interp(q[ok], t, heading))
    return out


def sensor_poses(groundtruth: FloatArray, ahead_m: float, left_m: float) -> FloatArray:
    """``(G, 4)`` true poses (time, x, y, heading) of a reference point moved to a sensor
    ``ahead_m`` ahead of and ``left_m`` to the left of it: ``pose (+) (a, b, 0)`` (time and
    heading unchanged)."""
    g = np.array(groundtruth, dtype=float)
    c, s = np.cos(g[:, 3]), np.sin(g[:, 3])
    g[:, 1] += c * ahead_m - s * left_m
    g[:, 2] += s * ahead_m + c * left_m
    return g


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
        poses_world: each robot's true poses ``(G, 4)`` (time [s], x [m], y [m], heading
            [rad]; world frame), for the robots that have them: the point its estimated poses
            are (a unicycle robot's sensor, :meth:`with_poses`).
        start_poses_world: each robot's true pose ``(3,)`` at its time origin, where known.
        landmark_width: ``(L,)`` the true landmarks' widths [m], None if not given.
        measurement_ids: under unknown association, each robot's true landmark of every
            landmark measurement in the order the robot made them (an estimated landmark's
            id is the index of the measurement that created it); robots absent from it use
            known association (a landmark's id is its true id).
        gps: each robot's GPS fixes on its clock (positions only, in the GPS's frame), where
            the source has them: trajectories are scored against them after an SE(2) fit.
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
    poses_world: dict[int, FloatArray] = field(default_factory=dict)
    landmark_width: FloatArray | None = None
    measurement_ids: dict[int, IntArray] = field(default_factory=dict)
    gps: dict[int, GpsTruth] = field(default_factory=dict)
    start_poses_world: dict[int, FloatArray] = field(default_factory=dict)

    @classmethod
    def empty(cls, source: str, robot_ids: tuple[int, ...], start_s: float) -> SourceTruth:
        """No truth at all (a source without any): every section says what it would need."""
        return cls(path=Path(source), kind="source", start_s=start_s,
                   landmark_ids=np.zeros(0, np.int64), landmark_xy=np.zeros((0, 2)),
                   landmark_std=None, robots_with_truth=(), robot_ids=robot_ids)

    def with_poses(self, stream: EventLog, unicycle_sensor_m: tuple[float, float] = (0.0, 0.0)
                   ) -> SourceTruth:
        """This truth with the true poses of ``stream`` (its :class:`~mrslam.events.TruePose`
        events) and each robot's true pose at its time origin (interpolated; only where
        finite).

        ``unicycle_sensor_m``: a unicycle robot's sensor ``(a, b)`` ahead of and to the left of
        its reference point [m] (:class:`mrslam.config.UnicycleConfig`). The true poses are the
        reference point's and the estimated ones the sensor's, so with an offset the true poses
        of every robot with unicycle odometry are moved to the sensor, ``pose (+) (a, b, 0)``,
        before anything is scored against them (:func:`sensor_poses`)."""
        rows: dict[int, list[tuple[float, float, float, float]]] = {}
        for ev in stream:
            if isinstance(ev, TruePose):
                rows.setdefault(ev.robot_id, []).append((ev.t_s, ev.x_m, ev.y_m, ev.theta_rad))
        poses = {r: np.asarray(v, dtype=float) for r, v in rows.items()}
        if unicycle_sensor_m != (0.0, 0.0):
            wheeled = {e.robot_id for e in stream
                       if isinstance(e, Odometry) and e.model == "unicycle"}
            poses = {r: sensor_poses(g, *unicycle_sensor_m) if r in wheeled else g
                     for r, g in poses.items()}
        starts = stream.starts()
        start: dict[int, FloatArray] = {}
        for r, g in poses.items():
            if r in starts:
                p = interpolate_pose(g, np.array([starts[r]]))[0]
                if np.all(np.isfinite(p)):
                    start[r] = p
        return replace(self, poses_world=poses, start_poses_world=start)

    def true_ids(self, robot_id: int, local_ids: IntArray) -> IntArray:
        """The true landmark behind each of a robot's landmark ids (:attr:`measurement_ids`)."""
        ids = np.asarray(local_ids, dtype=np.int64)
        lut = self.measurement_ids.get(robot_id)
        return ids if lut is None else lut[ids].astype(np.int64)

    def T_true(self, robot_a: int, robot_b: int) -> FloatArray | None:
        """``T_a_b`` from the true start poses (None unless both are known)."""
        a, b = self.start_poses_world.get(robot_a), self.start_poses_world.get(robot_b)
        return None if a is None or b is None else between(a, b)

    def landmarks_in_frame(self, robot_id: int) -> tuple[IntArray, FloatArray] | None:
        """Landmark ids and true positions ``(L, 2)`` in a robot's frame (None without its true
        start pose or without true landmarks)."""
        p = self.start_poses_world.get(robot_id)
        if p is None or self.landmark_ids.size == 0:
            return None
        return self.landmark_ids, transform_points(inverse(p), self.landmark_xy)

    def poses_world_at(self, robot_id: int, times_s: FloatArray) -> FloatArray | None:
        """True poses ``(T, 3)`` of a robot at ``times_s`` in the world frame (NaN where the
        truth does not cover them: outside its span or in a gap of more than
        :data:`TRUTH_GAP_S`; None without its truth)."""
        g = self.poses_world.get(robot_id)
        return None if g is None else interpolate_pose(g, times_s, TRUTH_GAP_S)

    def coverage(self, robot_id: int, times_s: FloatArray) -> dict[str, object]:
        """How far a robot's true poses cover its instants ``times_s``: ``groundtruth_coverage``
        (the fraction of instants scored) and, where the truth does not cover the run, how
        (``groundtruth_starts_late_s``, ``groundtruth_ends_early_s``,
        ``groundtruth_gaps_s``: gaps longer than :data:`TRUTH_GAP_S` within the run); empty
        without its truth."""
        g = self.poses_world.get(robot_id)
        if g is None:
            return {}
        q = np.asarray(times_s, dtype=float)
        world = interpolate_pose(g, q, TRUTH_GAP_S)
        out: dict[str, object] = {"groundtruth_coverage": float(np.mean(
            np.all(np.isfinite(world), axis=1))) if q.size else 0.0}
        t = g[:, 0]
        if q.size and t[0] > q[0]:
            out["groundtruth_starts_late_s"] = float(t[0] - q[0])
        if q.size and t[-1] < q[-1]:
            out["groundtruth_ends_early_s"] = float(q[-1] - t[-1])
        d = np.diff(t)
        gap = (d > TRUTH_GAP_S) & (t[1:] > q[0]) & (t[:-1] < q[-1]) if q.size else d < 0
        if np.any(gap):
            out["groundtruth_gaps_s"] = [[float(a), float(b)] for a, b in
                                         zip(t[:-1][gap] - self.start_s, t[1:][gap] - self.start_s,
                                             strict=True)]
        return out

    def poses_in_frame(self, robot_id: int, times_s: FloatArray) -> FloatArray | None:
        """True poses ``(T, 3)`` of a robot at ``times_s`` in its own frame (NaN outside the
        truth's span; None without its truth)."""
        p0 = self.start_poses_world.get(robot_id)
        g = self.poses_world.get(robot_id)
        if p0 is None or g is None:
            return None
        return between(p0, interpolate_pose(g, times_s, TRUTH_GAP_S))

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
        idx = np.where(subjects >= 0, lut[np.maximum(subjects, 0)], -1)  # -1: unlabelled
        ok = idx >= 0
        out[ok] = self.landmark_xy[idx[ok]]
        return out

    def trajectory_note(self) -> str:
        """What the trajectory error is computed from, or which truth it needs."""
        have = [r for r in self.robot_ids if r in self.robots_with_truth]
        lack = [r for r in self.robot_ids if r not in self.robots_with_truth]
        if not lack:
            return "computed per robot (ate_rmse_m)"
        if all(r in self.gps for r in lack):
            return ("against GPS positions after an SE(2) fit per robot (gps_rmse_m; GPS jumps "
                    "flagged and left out)" + (f"; ate_rmse_m for robot(s) {have}" if have
                                                 else ""))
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


__all__ = ["TRUTH_GAP_S", "SourceTruth", "interpolate_pose", "sensor_poses"]
