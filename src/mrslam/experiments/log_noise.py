"""Noise levels of a CSV mission log against its truth (``mrslam log noise DIR``): the procedure of
:func:`mrslam.experiments.mrclam.estimate_noise` (its docstring) on a log's event stream, so a
user's own data gets its measured ``sigma_*`` for the ``[mission]`` table.

Motion needs the robots' true poses and unicycle odometry (an Ackermann log's steering noise is
not what the unicycle windows measure: those fields stay unset); landmark noise needs labelled
measurements and ``landmarks_truth.csv``; robot-to-robot noise sightings of robots that both have
true poses.
"""

from __future__ import annotations

import math

import numpy as np

from mrslam.errors import DataError
from mrslam.events import EventLog, Odometry, Scan, Sighting
from mrslam.experiments.mrclam import NoiseEstimate, _robust_std, window_residuals
from mrslam.geometry import wrap_angle
from mrslam.io.mrclam import OdometrySegments
from mrslam.scoring.truth import TRUTH_GAP_S, SourceTruth, interpolate_pose


def _motion_residuals(stream: EventLog, truth: SourceTruth, window_s: float
                      ) -> tuple[list[float], list[float], list[float]]:
    """Per window of ``window_s`` the heading and along-track residuals (each divided by
    ``sqrt(sum dt_i^2)``) and the along-track scale error, over every unicycle robot."""
    zw: list[float] = []
    za: list[float] = []
    scale: list[float] = []
    for r in stream.robot_ids:
        g = truth.poses_world.get(r)
        odo = [e for e in stream if isinstance(e, Odometry) and e.robot_id == r
               and e.model == "unicycle"]
        if g is None or not odo:
            continue
        start = np.array([e.t_s for e in odo])
        seg = OdometrySegments(start, start + np.array([e.dt_s for e in odo]),
                               np.array([e.v_mps for e in odo]), np.array([e.turn for e in odo]))
        t0, t1 = max(start[0], g[0, 0]), min(seg.end_s[-1], g[-1, 0])
        edges = np.arange(t0, t1, window_s)
        window_residuals(seg, edges, interpolate_pose(g, edges, TRUTH_GAP_S), zw, za, scale)
    return zw, za, scale


def _residuals(pose: np.ndarray, target: np.ndarray, z: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    dx, dy = target[:, 0] - pose[:, 0], target[:, 1] - pose[:, 1]
    res_r = z[:, 0] - np.hypot(dx, dy)
    res_b = wrap_angle(z[:, 1] - (np.arctan2(dy, dx) - pose[:, 2]))
    return res_r, res_b


def _sensor_residuals(stream: EventLog, truth: SourceTruth
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Range and bearing residuals of the labelled landmark measurements and of the sightings
    (where the truth covers them)."""
    er, eb, rr, rb = [np.zeros(0)], [np.zeros(0)], [np.zeros(0)], [np.zeros(0)]
    for r in stream.robot_ids:
        g = truth.poses_world.get(r)
        if g is None:
            continue
        scans = [e for e in stream if isinstance(e, Scan) and e.robot_id == r and e.ids.size]
        if scans and truth.landmark_ids.size:
            t = np.concatenate([np.full(e.ids.size, e.t_s) for e in scans])
            ids = np.concatenate([e.ids for e in scans])
            z = np.concatenate([e.z for e in scans])
            res = _residuals(interpolate_pose(g, t, TRUTH_GAP_S), truth.landmark_position(ids), z)
            er.append(res[0])
            eb.append(res[1])
        for s in (e for e in stream if isinstance(e, Sighting) and e.observer_id == r):
            other = truth.poses_world.get(s.observed_id)
            if other is None:
                continue
            q = np.array([s.t_s])
            res = _residuals(interpolate_pose(g, q, TRUTH_GAP_S),
                             interpolate_pose(other, q, TRUTH_GAP_S)[:, :2],
                             np.array([[s.range_m, s.bearing_rad]]))
            rr.append(res[0])
            rb.append(res[1])
    return np.concatenate(er), np.concatenate(eb), np.concatenate(rr), np.concatenate(rb)


def _median(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else float("nan")


def estimate_log_noise(stream: EventLog, truth: SourceTruth, window_s: float = 1.0,
                       unicycle_sensor_m: tuple[float, float] = (0.0, 0.0)) -> NoiseEstimate:
    """The noise of a log's odometry and sensors against its truth (module docstring); a figure
    the log cannot give is NaN (the CLI prints it as not estimated).

    ``unicycle_sensor_m``: a unicycle robot's sensor ``(ahead, left)`` of its reference point
    [m] (``[mission.unicycle]``). ``truth``'s poses are the reference point's (as read from
    ``groundtruth.csv``): the odometry windows are measured against them, the landmark and
    robot measurements against them moved to the sensor
    (:meth:`~mrslam.scoring.truth.SourceTruth.with_poses`).

    Raises:
        DataError: the log has no true poses (nothing can be estimated without them).
    """
    if not truth.poses_world:
        raise DataError(f"{stream.source}: noise estimation needs true poses (groundtruth.csv)")
    if not (math.isfinite(window_s) and window_s > 0):
        raise DataError(f"window_s: must be > 0, got {window_s}")
    zw, za, scale = _motion_residuals(stream, truth, window_s)
    sensed = truth if unicycle_sensor_m == (0.0, 0.0) else truth.with_poses(stream,
                                                                          unicycle_sensor_m)
    e_r, e_b, r_r, r_b = _sensor_residuals(stream, sensed)
    ok = np.isfinite(e_r) & np.isfinite(e_b)
    s_r, s_b = _robust_std(e_r), _robust_std(e_b)
    out = (np.abs(e_r[ok] - _median(e_r)) > 5 * s_r) | (np.abs(e_b[ok] - _median(e_b)) > 5 * s_b)
    okr = np.isfinite(r_r) & np.isfinite(r_b)
    return NoiseEstimate(
        sigma_v_mps=_robust_std(np.asarray(za)), sigma_w_radps=_robust_std(np.asarray(zw)),
        window_s=window_s, n_windows=len(zw),
        along_track_bias=float(np.median(scale)) if scale else float("nan"),
        sigma_range_m=s_r, sigma_bearing_rad=s_b, range_bias_m=_median(e_r),
        bearing_bias_rad=_median(e_b), n_landmark_measurements=int(ok.sum()),
        landmark_outlier_fraction=float(np.mean(out)) if out.size else float("nan"),
        robot_sigma_range_m=_robust_std(r_r), robot_sigma_bearing_rad=_robust_std(r_b),
        robot_range_bias_m=_median(r_r), robot_bearing_bias_rad=_median(r_b),
        n_robot_measurements=int(okr.sum()))


__all__ = ["estimate_log_noise"]
