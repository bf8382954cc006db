"""Real data as sources of the variable-rate mission (:mod:`mrslam.team.event_mission`): an MRCLAM
folder (:func:`dataset_stream`, :func:`run_mrclam`) and a unicycle CSV log (:func:`log_stream`,
:func:`run_events`; ``docs/log_format.md``), each an event stream plus the truth it has
(:class:`~mrslam.scoring.truth.SourceTruth`) for :func:`mrslam.scoring.score`.

MRCLAM's landmark measurements use known association (barcode -> landmark subject); the subject
id is also the signature channel ``(id, 0)``, so the overlap counted by signature is the number
of shared ids and RANSAC's candidates are the same-id pairs. With ``association = "unknown"``
both go (:func:`unlabelled`): the estimators, the thinning and the leader see unlabelled
measurements without signatures (the maps are matched by geometry alone), and the barcodes only
score the maps afterwards (:attr:`~mrslam.scoring.truth.SourceTruth.measurement_ids`), as for
an unlabelled CSV log. A unicycle robot's sensor offset (``cfg.unicycle``) makes its estimated
poses the sensor's; its true poses are moved there before scoring
(:meth:`~mrslam.scoring.truth.SourceTruth.with_poses`). Scoring uses what the data has:
with the true landmarks the maps' aligned RMSE and NEES and their duplicates, with the robots'
true poses also trajectory errors, map errors in the robots' frames and transform errors; what
cannot be scored is said, never reported as NaN.

Noise levels come from :func:`estimate_noise` (the procedure is in its docstring); the defaults
of :class:`RealDataConfig` are its values on dataset 6.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mrslam.arrays import FloatArray
from mrslam.config import RealDataConfig
from mrslam.errors import DataError, InputError
from mrslam.events import Event, EventLog, Odometry, Scan, TruePose
from mrslam.geometry import between, wrap_angle
from mrslam.io.mrclam import MrclamDataset, OdometrySegments, mrclam_events
from mrslam.motion.unicycle import unicycle_increment
from mrslam.scoring.truth import SourceTruth, interpolate_pose
from mrslam.team.event_mission import run_stream, select_events
from mrslam.team.result import MissionRun

log = logging.getLogger(__name__)



# ---------------------------------------------------------------------- noise
def _robust_std(x: FloatArray) -> float:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


# ---------------------------------------------------------------------- noise estimation
@dataclass(frozen=True)
class NoiseEstimate:
    """Noise levels of a dataset against its ground truth (see :func:`estimate_noise`)."""

    sigma_v_mps: float
    sigma_w_radps: float
    window_s: float
    n_windows: int
    along_track_bias: float
    sigma_range_m: float
    sigma_bearing_rad: float
    range_bias_m: float
    bearing_bias_rad: float
    n_landmark_measurements: int
    landmark_outlier_fraction: float
    robot_sigma_range_m: float
    robot_sigma_bearing_rad: float
    robot_range_bias_m: float
    robot_bearing_bias_rad: float
    n_robot_measurements: int

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


def window_residuals(seg: OdometrySegments, edges: FloatArray, poses: FloatArray,
                     zw: list[float], za: list[float], scale: list[float]) -> None:
    """Append each window's odometry residuals against the true poses at its ``edges``: the
    heading residual and the along-track one, each divided by ``sqrt(sum dt_i^2)``, and (windows
    that moved more than 5 cm) the along-track scale error. Windows with under two odometry
    samples or a true pose missing (NaN: a gap in the truth) are skipped."""
    for k in range(edges.size - 1):
        v, w, dt = seg.steps(float(edges[k]), float(edges[k + 1]))
        if dt.size < 2 or not np.all(np.isfinite(poses[k:k + 2])):
            continue
        d_odo, _ = unicycle_increment(v, w, dt, np.zeros((2, 2)))
        d_gt = between(poses[k], poses[k + 1])
        a = math.sqrt(float(np.sum(dt * dt)))
        zw.append(float(wrap_angle(d_gt[2] - d_odo[2])) / a)
        n = float(np.hypot(d_odo[0], d_odo[1]))
        if n > 1e-6:
            za.append(float(np.dot(d_gt[:2] - d_odo[:2], d_odo[:2] / n)) / a)
            if n > 0.05:
                scale.append(float(np.hypot(d_gt[0], d_gt[1])) / n - 1.0)


def estimate_noise(ds: MrclamDataset, window_s: float = 1.0) -> NoiseEstimate:
    """Estimate the odometry and sensor noise of a dataset against its Vicon ground truth.

    Motion (per robot, over consecutive windows of ``window_s`` within the ground truth's span):
    integrate the odometry over the window exactly (:func:`unicycle_increment`) giving the
    body-frame increment ``delta_odo``; the true increment is ``delta_gt = gt(t_a)^-1 gt(t_b)``.
    Under the filter's model (independent (v, w) noise per sample of duration ``dt_i``) the
    heading residual has variance ``sigma_w^2 sum dt_i^2`` and the along-track residual (the
    position residual projected on the direction of travel) ``sigma_v^2 sum dt_i^2``. So each
    window's residual is divided by ``sqrt(sum dt_i^2)`` and the sigma is the robust standard
    deviation (1.4826 MAD) of those, pooled over robots; the along-track bias is the median of
    ``|delta_gt| / |delta_odo| - 1`` over windows that moved more than 5 cm.

    Sensors: for every landmark measurement inside the ground truth's span, the residual of
    range and (wrapped) bearing against the geometry of the interpolated true pose and the true
    landmark; bias = median, sigma = 1.4826 MAD, outliers = residuals beyond 5 sigma in either.
    The same for robot-to-robot measurements against both robots' true poses.

    Raises:
        DataError: a robot without ground truth, or no landmark ground truth.
    """
    if not ds.has_groundtruth or ds.landmark_ids.size == 0:
        raise DataError(f"{ds.path}: noise estimation needs every robot's and the landmarks' "
                        "ground truth")
    zw: list[float] = []
    za: list[float] = []
    scale: list[float] = []
    er, eb, rr_, rb_ = [], [], [], []
    for r in ds.robots.values():
        gt = r.groundtruth
        assert gt is not None
        seg = OdometrySegments.from_odometry(r.odometry, 1.1)
        t0 = max(r.start_s, float(gt[0, 0]))
        t1 = min(r.end_s, float(gt[-1, 0]))
        edges = np.arange(t0, t1, window_s)
        window_residuals(seg, edges, interpolate_pose(gt, edges), zw, za, scale)
        m = r.measurements
        pose = interpolate_pose(gt, m[:, 0])
        subj = m[:, 3].astype(np.int64)
        lm = ~r.is_robot
        target = ds.landmark_position(np.where(lm, subj, 0))
        for oid in np.unique(subj[~lm]):
            sel = subj == oid
            other = ds.robots.get(int(oid))
            if other is not None and other.groundtruth is not None:
                target[sel] = interpolate_pose(other.groundtruth, m[sel, 0])[:, :2]
        dx = target[:, 0] - pose[:, 0]
        dy = target[:, 1] - pose[:, 1]
        res_r = m[:, 1] - np.hypot(dx, dy)
        res_b = wrap_angle(m[:, 2] - (np.arctan2(dy, dx) - pose[:, 2]))
        er.append(res_r[lm])
        eb.append(res_b[lm])
        rr_.append(res_r[~lm])
        rb_.append(res_b[~lm])
    e_r, e_b = np.concatenate(er), np.concatenate(eb)
    r_r, r_b = np.concatenate(rr_), np.concatenate(rb_)
    ok = np.isfinite(e_r) & np.isfinite(e_b)
    s_r, s_b = _robust_std(e_r), _robust_std(e_b)
    out = (np.abs(e_r[ok] - np.median(e_r[ok])) > 5 * s_r) | (
        np.abs(e_b[ok] - np.median(e_b[ok])) > 5 * s_b)
    okr = np.isfinite(r_r) & np.isfinite(r_b)
    return NoiseEstimate(
        sigma_v_mps=_robust_std(np.asarray(za)),
        sigma_w_radps=_robust_std(np.asarray(zw)),
        window_s=window_s,
        n_windows=len(zw),
        along_track_bias=float(np.median(scale)) if scale else float("nan"),
        sigma_range_m=s_r,
        sigma_bearing_rad=s_b,
        range_bias_m=float(np.median(e_r[ok])),
        bearing_bias_rad=float(np.median(e_b[ok])),
        n_landmark_measurements=int(ok.sum()),
        landmark_outlier_fraction=float(np.mean(out)) if out.size else float("nan"),
        robot_sigma_range_m=_robust_std(r_r),
        robot_sigma_bearing_rad=_robust_std(r_b),
        robot_range_bias_m=float(np.median(r_r[okr])) if okr.any() else float("nan"),
        robot_bearing_bias_rad=float(np.median(r_b[okr])) if okr.any() else float("nan"),
        n_robot_measurements=int(okr.sum()),
    )


# ---------------------------------------------------------------------- results
def dataset_truth(ds: MrclamDataset) -> SourceTruth:
    """What an MRCLAM dataset has for scoring (Vicon poses, surveyed landmarks)."""
    return SourceTruth(path=Path(ds.path), kind="dataset", start_s=ds.start_s,
               landmark_ids=ds.landmark_ids, landmark_xy=ds.landmark_xy,
               landmark_std=ds.landmark_std,
               robots_with_truth=tuple(r for r, rd in ds.robots.items()
                                       if rd.groundtruth is not None),
               robot_ids=tuple(ds.robots), n_unknown_barcodes=ds.n_unknown_barcodes)

def log_truth(stream: EventLog, unicycle_sensor_m: tuple[float, float] = (0.0, 0.0)
              ) -> SourceTruth:
    """What a CSV log has for scoring (its true landmarks and true poses, if any, and the GPS
    fixes of its ``gps.csv`` when ``stream.source`` is the log's folder); a unicycle robot's
    true poses moved to its sensor ``unicycle_sensor_m`` (:meth:`SourceTruth.with_poses`)."""
    from mrslam.io.csvlog import read_gps

    folder = Path(stream.source)
    gps = read_gps(folder, stream.robot_ids) if (folder / "gps.csv").is_file() else {}
    w = stream.world
    return SourceTruth(path=Path(stream.source), kind="log", start_s=min(stream.starts().values()),
               landmark_ids=(np.zeros(0, np.int64) if w is None
                             else np.asarray(w.ids, dtype=np.int64)),
               landmark_xy=np.zeros((0, 2)) if w is None else np.asarray(w.xy, dtype=float),
               landmark_std=None,
               robots_with_truth=tuple(sorted({e.robot_id for e in stream
                                               if isinstance(e, TruePose)})),
               robot_ids=stream.robot_ids, robot_truth_file="groundtruth.csv",
               landmark_truth_file="landmarks_truth.csv", gps=gps).with_poses(
                   stream, unicycle_sensor_m)


# ---------------------------------------------------------------------- the run
def run_mrclam(ds: MrclamDataset, cfg: RealDataConfig,
               progress: Callable[[int], None] | None = None) -> MissionRun:
    """Run every robot's estimator on an MRCLAM dataset through the mission engine and merge
    the maps at the encounters and periodically.

    The dataset is one source of the mission's event stream (:func:`mrclam_events`); the run
    is :func:`run_events`'s on that stream, scored against the dataset's truth.

    Args:
        ds: the loaded dataset (every robot of ``cfg.robots`` in it).
        cfg: the settings.
        progress: called with the number of measurement instants processed since the last call.
    """
    t_wall = time.perf_counter()
    stream, truth = dataset_stream(ds, cfg)
    return run_stream(stream, truth, cfg, progress, t_wall)


def dataset_stream(ds: MrclamDataset, cfg: RealDataConfig) -> tuple[EventLog, SourceTruth]:
    """An MRCLAM dataset as a source: the event stream of ``cfg.robots`` over the first
    ``cfg.until_s`` seconds and the truth the dataset has. Unknown association: the stream's
    measurements carry no barcode (id ``-1``, signature ``(0, 0)``) and the truth has each
    robot's barcodes in the order it measured them (:func:`unlabelled`).

    Raises:
        InputError: a robot the dataset does not have.
        DataError: a robot without odometry in the selected span.
    """
    missing = [r for r in cfg.robots if r not in ds.robots]
    if missing:
        raise InputError(f"robot(s) {missing} not in the dataset (has {sorted(ds.robots)})")
    sub = MrclamDataset(ds.path, {r: ds.robots[r] for r in cfg.robots}, ds.barcodes,
                        ds.landmark_ids, ds.landmark_xy, ds.landmark_std, dict(ds.meta))
    if cfg.until_s is not None:
        sub = sub.until(cfg.until_s)
    for r, rd in sub.robots.items():
        if rd.odometry.shape[0] == 0:
            raise DataError(f"{ds.path}: robot {r} has no odometry in the selected time span")
    stream = mrclam_events(sub, cfg.max_odometry_hold_s)
    if cfg.association == "known":
        return stream, dataset_truth(sub).with_poses(stream, unicycle_sensor(cfg))
    # unknown association: the barcodes are MRCLAM's ids and its signatures (subject, 0); both
    # go, and score the maps afterwards only
    stream, measured = unlabelled(stream, signatures=False)
    truth = dataset_truth(sub).with_poses(stream, unicycle_sensor(cfg))
    return stream, replace(truth, measurement_ids=measured)


def unicycle_sensor(cfg: RealDataConfig) -> tuple[float, float]:
    """A unicycle robot's sensor ``(ahead, left)`` of its reference point [m]
    (``cfg.unicycle``): where its estimated poses are, so where its true poses are moved to."""
    return (cfg.unicycle.sensor_ahead_m, cfg.unicycle.sensor_left_m)


def id_signatures(stream: EventLog) -> EventLog:
    """Known association: every measurement's signature is its landmark id ``(id, 0)`` (as for
    MRCLAM), so the signature overlap is the number of shared ids, RANSAC's candidates are the
    same-id pairs and same-id landmarks are fused, whatever the log's signature columns hold
    (empty ones read as ``(0, 0)``, which would make every landmark look alike)."""
    def relabel(e: Event) -> Event:
        if not isinstance(e, Scan):
            return e
        sig = np.zeros((e.ids.size, 2))
        sig[:, 0] = e.ids
        return Scan(e.t_s, e.robot_id, e.ids, e.z, sig)

    return replace(stream, events=tuple(relabel(e) for e in stream))


def unlabelled(stream: EventLog, signatures: bool = True
               ) -> tuple[EventLog, dict[int, NDArray[np.int64]]]:
    """Unknown association: the stream with every measurement's label removed (no estimator,
    nor the per-landmark thinning, nor the leader may see it) and, for scoring, each robot's
    labels of its measurements from its time origin on, in the order the robot makes them
    (``-1``: unlabelled; :attr:`~mrslam.scoring.truth.SourceTruth.measurement_ids`).

    ``signatures`` False: the signatures go too (all ``(0, 0)``: absent), for a source whose
    signatures are its labels (MRCLAM's ``(subject, 0)``); the leader then matches the maps by
    geometry alone (:meth:`~mrslam.config.RealDataConfig.team_for`)."""
    starts = stream.starts()
    labels: dict[int, list[NDArray[np.int64]]] = {r: [] for r in stream.robot_ids}

    def strip(e: Event) -> Event:
        if not isinstance(e, Scan):
            return e
        if e.t_s >= starts[e.robot_id]:
            labels[e.robot_id].append(e.ids)
        return Scan(e.t_s, e.robot_id, np.full(e.ids.size, -1, np.int64), e.z,
                    e.signatures if signatures else np.zeros_like(e.signatures))

    out = replace(stream, events=tuple(strip(e) for e in stream))
    return out, {r: (np.concatenate(v) if v else np.zeros(0, np.int64)).astype(np.int64)
                 for r, v in labels.items()}


def run_events(stream: EventLog, cfg: RealDataConfig,
               progress: Callable[[int], None] | None = None) -> MissionRun:
    """Run every robot's estimator on a stream of unicycle odometry, landmark scans and
    sightings (a unicycle CSV log, :func:`mrslam.io.csvlog.read_log`) through the mission
    engine, as :func:`run_mrclam` does, scored against the truth the stream has (the true
    landmarks: its ``world``; the robots' true poses); ``cfg.until_s`` and ``cfg.robots``
    select from it (:func:`select_events`).

    Raises:
        DataError: a fixed-rate or bicycle stream (a simulated mission's: ``mrslam run
            --log``), a measurement without a landmark id (the run uses known association), a
            robot without odometry in the selected span.
        InputError: a robot of ``cfg.robots`` the stream does not have.
    """
    t_wall = time.perf_counter()
    sub, truth = log_stream(stream, cfg)
    return run_stream(sub, truth, cfg, progress, t_wall)


def log_stream(stream: EventLog, cfg: RealDataConfig) -> tuple[EventLog, SourceTruth]:
    """A unicycle CSV log's stream as a source: the events of ``cfg.robots`` over the first
    ``cfg.until_s`` seconds (:func:`select_events`) and the truth the log has.

    Raises:
        DataError: a fixed-rate or bicycle stream, a measurement without a landmark id, a robot
            without odometry in the selected span.
        InputError: a robot of ``cfg.robots`` the stream does not have.
    """
    models = {e.model for e in stream if isinstance(e, Odometry)}
    if stream.dt_s is not None or not models <= {"unicycle", "ackermann"}:
        raise DataError(f"{stream.source}: a real-data run needs unicycle or Ackermann "
                        f"odometry (motion_model unicycle or ackermann), not {sorted(models)} "
                        "controls"
                        + ("" if stream.dt_s is None else " at a fixed rate")
                        + "; a bicycle log is a simulated mission's: mrslam run SCENARIO --log")
    sub = select_events(stream, cfg.robots, cfg.until_s)
    if cfg.association == "known":
        unknown = next((e for e in sub if isinstance(e, Scan) and np.any(e.ids < 0)), None)
        if unknown is not None:
            raise DataError(f"{stream.source}: robot {unknown.robot_id}'s scan at t_s "
                            f"{unknown.t_s!r} has a measurement without a landmark_id; "
                            "association 'known' needs every landmark_id in landmarks.csv "
                            "(an unlabelled log runs with association = 'unknown', with "
                            "either estimator)")
        sub = id_signatures(sub)
    else:
        sub, measured = unlabelled(sub)
    driven = {e.robot_id for e in sub if isinstance(e, Odometry)}
    for r in sub.robot_ids:
        if r not in driven:
            raise DataError(f"{stream.source}: robot {r} has no odometry in the selected time "
                            "span")
    truth = log_truth(sub, unicycle_sensor(cfg))
    if cfg.association == "unknown":  # an estimated landmark's id is a measurement's index
        truth = replace(truth, measurement_ids=measured)
    return sub, truth


