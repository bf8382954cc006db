"""Multi-robot SLAM on real data (``mrslam mrclam``): an MRCLAM folder or a unicycle CSV log as
one source of the mission engine, and the scoring from whatever truth the data has.

The folder is read as the mission's event stream (:func:`mrslam.io.mrclam.mrclam_events`) and run
through the one mission engine (:func:`mrslam.team.engine.run_engine`), which also runs the
simulated missions. Every robot runs its own estimator (FastSLAM 2.0 or the smoother) in its own
frame (the frame in which its pose at its first odometry sample is the origin) in the unicycle
model (:class:`~mrslam.team.engine.UnicycleRobot`); no ground truth reaches the filters.
Landmark measurements use known association (barcode -> landmark subject); the subject id is also
the signature channel ``(id, 0)``, so the overlap counted by signature is the number of shared
ids and RANSAC's candidates are the same-id pairs. Robot-to-robot measurements make the
encounters (:func:`~mrslam.team.engine.find_encounters`: the leader and a follower measured each
other within ``encounter_window_s``, after ``encounter_gap_s`` without); there, and every
``map_period_s``, the follower's map arrives at the leader (:class:`mrslam.team.leader.Leader`),
which aligns it with the Fig. 3 selector, checks and merges it, and every method's transform
(data association, inter-robot, fused, and a geometry-only RANSAC that ignores the ids) is
recorded against the truth. Scoring uses what the data has (:class:`SourceTruth`): with the
true landmarks the maps' aligned RMSE and NEES and their duplicates, with the robots' true poses
also trajectory errors, map errors in the robots' frames and transform errors; what cannot be
scored is said, never reported as NaN. :func:`run_mrclam` runs an MRCLAM folder,
:func:`run_events` a variable-rate stream of unicycle odometry such as a unicycle CSV log
(:func:`mrslam.io.csvlog.read_log`, ``docs/log_format.md``): the same engine and scoring.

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

from mrslam import geometry
from mrslam.align import RansacConfig, overlap_true
from mrslam.arrays import FloatArray, IntArray
from mrslam.config import FilterConfig, MapCombineConfig, RealDataConfig, SmootherConfig
from mrslam.errors import DataError, InputError
from mrslam.events import EventLog, Odometry, Scan, Sighting, TruePose, event_key
from mrslam.geometry import between, compose, inverse, transform_error
from mrslam.io.mrclam import MrclamDataset, OdometrySegments, mrclam_events
from mrslam.maps import LandmarkMap
from mrslam.merge import GlobalMap, equal_weight_intersection
from mrslam.motion.unicycle import unicycle_increment
from mrslam.scoring.metrics import absolute_trajectory_error, score_map, umeyama_se2
from mrslam.scoring.truth import SourceTruth
from mrslam.sim.scenario import rng_for
from mrslam.slam import Estimator, EstimatorSpec, FilterNoise, estimator_map, make_estimator
from mrslam.slam.smoother import joint_landmark_map
from mrslam.team import engine
from mrslam.team.leader import Leader
from mrslam.team.mission import arrival_fields, make_leader

log = logging.getLogger(__name__)



#: geometry-only RANSAC (every landmark pair a candidate), recorded as an alternative
GEOMETRIC_RANSAC = RansacConfig(signature_threshold_m=1e6, candidates="within",
                                geometric_threshold=0.3, support_threshold_m=0.3)


# ---------------------------------------------------------------------- truth
def interpolate_pose(groundtruth: FloatArray, times_s: FloatArray) -> FloatArray:
    """Poses ``(T, 3)`` at ``times_s`` by linear interpolation of ``(G, 4)`` ground truth rows
    (time, x, y, heading; heading unwrapped first); NaN outside the ground truth's time span."""
    t = groundtruth[:, 0]
    q = np.asarray(times_s, dtype=float)
    out = np.full((q.shape[0], 3), np.nan)
    if t.size == 0:
        return out
    ok = (q >= t[0]) & (q <= t[-1])
    heading = np.unwrap(groundtruth[:, 3])
    out[ok, 0] = np.interp(q[ok], t, groundtruth[:, 1])
    out[ok, 1] = np.interp(q[ok], t, groundtruth[:, 2])
    out[ok, 2] = (np.interp(q[ok], t, heading) + np.pi) % (2 * np.pi) - np.pi
    return out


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
    zw, za, scale = [], [], []
    er, eb, rr_, rb_ = [], [], [], []
    for r in ds.robots.values():
        gt = r.groundtruth
        assert gt is not None
        seg = OdometrySegments.from_odometry(r.odometry, 1.1)
        t0 = max(r.start_s, float(gt[0, 0]))
        t1 = min(r.end_s, float(gt[-1, 0]))
        edges = np.arange(t0, t1, window_s)
        poses = interpolate_pose(gt, edges)
        for k in range(edges.size - 1):
            v, w, dt = seg.steps(float(edges[k]), float(edges[k + 1]))
            if dt.size < 2:
                continue
            d_odo, _ = unicycle_increment(v, w, dt, np.zeros((2, 2)))
            d_gt = between(poses[k], poses[k + 1])
            a = math.sqrt(float(np.sum(dt * dt)))
            zw.append(float((d_gt[2] - d_odo[2] + np.pi) % (2 * np.pi) - np.pi) / a)
            n = float(np.hypot(d_odo[0], d_odo[1]))
            if n > 1e-6:
                u = d_odo[:2] / n
                za.append(float(np.dot(d_gt[:2] - d_odo[:2], u)) / a)
                if n > 0.05:
                    scale.append(float(np.hypot(d_gt[0], d_gt[1])) / n - 1.0)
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
        res_b = (m[:, 2] - (np.arctan2(dy, dx) - pose[:, 2]) + np.pi) % (2 * np.pi) - np.pi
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

def log_truth(stream: EventLog) -> SourceTruth:
    """What a CSV log has for scoring (its true landmarks and true poses, if any)."""
    w = stream.world
    return SourceTruth(path=Path(stream.source), kind="log", start_s=min(stream.starts().values()),
               landmark_ids=(np.zeros(0, np.int64) if w is None
                             else np.asarray(w.ids, dtype=np.int64)),
               landmark_xy=np.zeros((0, 2)) if w is None else np.asarray(w.xy, dtype=float),
               landmark_std=None,
               robots_with_truth=tuple(sorted({e.robot_id for e in stream
                                               if isinstance(e, TruePose)})),
               robot_ids=stream.robot_ids, robot_truth_file="groundtruth.csv",
               landmark_truth_file="landmarks_truth.csv")


@dataclass(eq=False)
class RobotRun:
    """One robot's filter run, at its measurement instants.

    Attributes:
        robot_id: the robot.
        start_s: its frame's time origin (first odometry) [s, epoch].
        start_pose_world: ``(3,)`` true world pose at ``start_s`` (None without ground truth).
        times_s: ``(T,)`` measurement instants [s, epoch] (the first row is ``start_s``).
        est_pose: ``(T, 3)`` weighted-mean pose estimates (robot frame).
        est_cov: ``(T, 3, 3)`` their covariances.
        odo_pose: ``(T, 3)`` odometry dead reckoning (robot frame).
        true_pose: ``(T, 3)`` ground truth in the robot frame (NaN outside its span) or None.
        map: the final combined map (robot frame; ids are landmark subjects).
        n_scans: landmark scans processed; n_resamples: resampling steps.
        wall_s: time spent in this robot's filter [s].
    """

    robot_id: int
    start_s: float
    start_pose_world: FloatArray | None
    times_s: FloatArray
    est_pose: FloatArray
    est_cov: FloatArray
    odo_pose: FloatArray
    true_pose: FloatArray | None
    map: LandmarkMap
    n_scans: int
    n_resamples: int
    wall_s: float


@dataclass(frozen=True, eq=False)
class EncounterRecord(engine.ArrivalRecord):
    """One follower map the leader processed (the record of ``mrslam run``'s rendezvous): at an
    encounter (with the mutual measurements) or a periodic one (``encounter`` None); the
    fields of :class:`~mrslam.team.engine.ArrivalRecord` and these.

    Attributes:
        time_s: when the map arrived [s, epoch].
        T_true: the transform from the true start poses (None without robot ground truth).
        t_start_s: the dataset's start [s, epoch] (the records' times are from it).
    """

    encounter: engine.Encounter | None
    leader_id: int
    T_true: FloatArray | None
    leader_map_landmarks: int
    follower_map_landmarks: int
    t_start_s: float

    @property
    def kind(self) -> str:
        return "periodic" if self.encounter is None else "encounter"

    @property
    def leader_map_size(self) -> int:
        return self.leader_map_landmarks

    @property
    def follower_map_size(self) -> int:
        return self.follower_map_landmarks

    @property
    def error(self) -> FloatArray | None:
        """``(|dx|, |dy|, |dtheta|)`` of the transform found (None without truth)."""
        if self.T_true is None or not self.success:
            return None
        return transform_error(self.T, self.T_true)

    def to_dict(self) -> dict[str, object]:
        e = self.encounter
        out: dict[str, object] = {
            "index": self.index,
            "kind": self.kind,
            "time_s": self.time_s - self.t_start_s,
            "leader_id": self.leader_id,
            "follower_id": self.follower_id,
        }
        if e is not None:
            out.update({
                "t_leader_measurement_s": e.t_leader_s - self.t_start_s,
                "t_follower_measurement_s": e.t_follower_s - self.t_start_s,
                "z_leader_follower": list(e.z_leader_follower),
                "z_follower_leader": list(e.z_follower_leader),
                "robot_gate": self.robot_gate,
            })
        out.update(engine.outcome_dict(self))
        return out


@dataclass(eq=False)
class MrclamRun:
    """A whole run: per-robot results, the encounters and the final global map."""

    config: RealDataConfig
    dataset: SourceTruth
    robots: dict[int, RobotRun]
    encounters: list[EncounterRecord]
    global_map: GlobalMap
    transforms: dict[int, FloatArray]
    wall_s: float
    recorded_s: float

    @property
    def leader_id(self) -> int:
        return self.config.leader_id

    def true_landmarks_in_frame(self, robot_id: int) -> tuple[IntArray, FloatArray] | None:
        """Landmark subjects and true positions ``(L, 2)`` in a robot's frame (None without
        ground truth)."""
        p = self.robots[robot_id].start_pose_world
        if p is None or self.dataset.landmark_ids.size == 0:
            return None
        ds = self.dataset
        return ds.landmark_ids, geometry.transform_points(inverse(p), ds.landmark_xy)

    def T_true(self, follower_id: int) -> FloatArray | None:
        """``T_leader_follower`` from the true start poses (None without ground truth)."""
        a = self.robots[self.leader_id].start_pose_world
        b = self.robots[follower_id].start_pose_world
        return None if a is None or b is None else between(a, b)

    def map_error(self, m: LandmarkMap, robot_id: int,
                  subjects: IntArray | None = None) -> dict[str, float | int]:
        """Landmark errors [m] of a map (``subjects``: each landmark's subject, by default its
        id): after an SE(2) fit always, and in ``robot_id``'s frame when its true start pose is
        known."""
        tid_s = m.ids if subjects is None else subjects
        out: dict[str, float | int] = {"landmarks": len(m),
                                       **self.dataset.aligned_map_score(m.means, m.fit_covs, tid_s)}
        truth = self.true_landmarks_in_frame(robot_id)
        if truth is None or len(m) == 0:
            return out
        ids, xy = truth
        lut = np.full(int(max(ids.max(), tid_s.max())) + 1, -1, np.int64)
        lut[ids] = np.arange(ids.size)
        tid = lut[tid_s]
        known = tid >= 0
        if not known.any():
            return out
        s = score_map(m.subset(known), tid[known], xy, tid[known])
        return {**out, **s.metrics(), "landmark_rmse_x_m": s.rmse_x_m,
                "landmark_rmse_y_m": s.rmse_y_m}

    def T_implied(self, follower_id: int) -> FloatArray | None:
        """``T_leader_follower`` implied by fitting each robot's map to the surveyed landmarks
        (:func:`~mrslam.scoring.metrics.umeyama_se2`): what an alignment of the two maps
        should recover, unlike the true start poses, which also measure early heading drift."""
        fits = []
        ids, xy = self.dataset.landmark_ids, self.dataset.landmark_xy
        for r in (self.leader_id, follower_id):
            m = self.robots[r].map
            if ids.size == 0 or len(m) < 2:
                return None
            common, i_m, i_t = np.intersect1d(m.ids, ids, return_indices=True)
            if common.size < 2:
                return None
            fits.append(umeyama_se2(m.means[i_m], xy[i_t]))
        return compose(inverse(fits[0]), fits[1])

    def global_map_error(self) -> dict[str, object]:
        """The global map against Landmark_Groundtruth: duplicates (same-id entries), which
        robots it holds, aligned RMSE and NEES, and the RMSE in the leader's frame when the
        leader's true start pose is known."""
        gm = self.global_map
        # known association: a global landmark's local ids are its landmark subject
        tids = np.array([next(iter(sorted(s.items())))[1] for s in gm.sources], dtype=np.int64)
        kinds = gm.kinds()
        out: dict[str, object] = {
            "leader_only": kinds.count("leader_only"),
            "follower_only": kinds.count("follower_only"), "fused": kinds.count("fused"),
            "duplicates": int(tids.size - np.unique(tids).size),
            "robots_merged": list(gm.robots)}
        out.update(self.map_error(gm.map, self.leader_id, tids))
        if (note := self.dataset.map_note()) is not None:
            out["map_score"] = note
        return out

    def path_in_leader_frame(self, robot_id: int) -> FloatArray | None:
        """A robot's estimated path in the leader's frame under its latest transform."""
        rr = self.robots[robot_id]
        if robot_id == self.leader_id:
            return rr.est_pose
        T = self.transforms.get(robot_id)
        return None if T is None else compose(T, rr.est_pose)

    def true_path_in_leader_frame(self, robot_id: int) -> FloatArray | None:
        rr = self.robots[robot_id]
        T = self.T_true(robot_id) if robot_id != self.leader_id else np.zeros(3)
        if rr.true_pose is None or T is None:
            return None
        return compose(T, rr.true_pose)

    def robot_metrics(self, robot_id: int) -> dict[str, object]:
        rr = self.robots[robot_id]
        out: dict[str, object] = {"scans": rr.n_scans, "instants": int(rr.times_s.size),
                                  "resamples": rr.n_resamples, "wall_s": rr.wall_s,
                                  "duration_s": float(rr.times_s[-1] - rr.times_s[0])}
        if rr.true_pose is not None:
            ok = np.all(np.isfinite(rr.true_pose), axis=1)
            ate, T = absolute_trajectory_error(rr.est_pose, rr.true_pose)
            ate_odo, _ = absolute_trajectory_error(rr.odo_pose, rr.true_pose)
            d = rr.est_pose[ok, :2] - rr.true_pose[ok, :2]
            do = rr.odo_pose[ok, :2] - rr.true_pose[ok, :2]
            out.update({
                "ate_rmse_m": ate, "ate_alignment": T.tolist(),
                "odometry_ate_rmse_m": ate_odo,
                "rmse_own_frame_m": float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
                if ok.any() else float("nan"),
                "odometry_rmse_own_frame_m": float(np.sqrt(np.mean(np.sum(do * do, axis=1))))
                if ok.any() else float("nan"),
                "groundtruth_coverage": float(np.mean(ok)),
            })
            out["pose_rmse_m"] = out["rmse_own_frame_m"]
        out["map"] = self.map_error(rr.map, robot_id)
        return out

    def metrics(self) -> dict[str, object]:
        return {
            "dataset": str(self.dataset.path),
            "leader_id": self.leader_id,
            "robots_run": list(self.robots),
            "recorded_s": self.recorded_s,
            "wall_s": self.wall_s,
            "speedup": self.recorded_s / self.wall_s if self.wall_s > 0 else float("nan"),
            "unknown_barcodes_dropped": self.dataset.n_unknown_barcodes,
            "encounters": sum(1 for e in self.encounters if e.encounter is not None),
            "map_messages": len(self.encounters),
            "transforms_refused": sum(1 for e in self.encounters
                                      if e.success and not e.accepted),
            "global_map": self.global_map_error(),
            "trajectory_error": self.dataset.trajectory_note(),
            "robots": {str(r): self.robot_metrics(r) for r in self.robots},
            "transforms": {str(r): {"T": T.tolist(),
                                    "T_true": None if (Tt := self.T_true(r)) is None
                                    else Tt.tolist(),
                                    "error_abs": None if Tt is None
                                    else transform_error(T, Tt).tolist(),
                                    "T_implied": None if (Ti := self.T_implied(r)) is None
                                    else Ti.tolist(),
                                    "error_implied_abs": None if Ti is None
                                    else transform_error(T, Ti).tolist()}
                           for r, T in self.transforms.items()},
        }


# ---------------------------------------------------------------------- the run
def _estimator(cfg: RealDataConfig, rng: np.random.Generator) -> Estimator:
    """A robot's estimator (:func:`~mrslam.slam.make_estimator`) with the real-data noise and
    known association. The smoother's motion factors get the default variance floor of
    (1 mm)^2 / (1 mrad)^2: odometry at ~100 Hz with a scan at nearly every instant puts its
    keyframes millimetres apart."""
    noise = FilterNoise(motion_cov=cfg.motion_cov, range_bearing_cov=cfg.range_bearing_cov,
                        wheelbase_m=1.0)
    flt = FilterConfig(estimator=cfg.estimator, particles=cfg.particles, association="known",
                       weighting=cfg.weighting, known_gate_probability=cfg.known_gate_probability)
    return make_estimator(EstimatorSpec(filter=flt, smoother=SmootherConfig(robust=cfg.robust),
                                        noise=noise, rng=rng))


def _true_poses(stream: EventLog) -> dict[int, FloatArray]:
    """Each robot's ground truth rows ``(G, 4)`` (time, x, y, heading) from the stream."""
    rows: dict[int, list[tuple[float, float, float, float]]] = {}
    for ev in stream:
        if isinstance(ev, TruePose):
            rows.setdefault(ev.robot_id, []).append((ev.t_s, ev.x_m, ev.y_m, ev.theta_rad))
    return {r: np.asarray(v, dtype=float) for r, v in rows.items()}


def run_mrclam(ds: MrclamDataset, cfg: RealDataConfig,
               progress: Callable[[int], None] | None = None) -> MrclamRun:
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
    ``cfg.until_s`` seconds and the truth the dataset has.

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
    return mrclam_events(sub, cfg.max_odometry_hold_s), dataset_truth(sub)


def select_events(stream: EventLog, robots: tuple[int, ...], until_s: float | None
                  ) -> EventLog:
    """The events of ``robots`` (sightings: by them) up to ``until_s`` seconds after the
    earliest of their time origins (the true poses are kept whole); each robot keeps its
    time origin.

    Raises:
        InputError: a robot the stream does not have.
    """
    missing = [r for r in robots if r not in stream.robot_ids]
    if missing:
        raise InputError(f"robot(s) {missing} not in {stream.source} (has "
                         f"{list(stream.robot_ids)})")
    starts = stream.starts()
    keep = set(robots)
    t_end = math.inf if until_s is None else min(starts[r] for r in keep) + until_s

    events = tuple(e for e in stream if event_key(e)[2] in keep
                   and (isinstance(e, TruePose) or e.t_s <= t_end))
    return replace(stream, robot_ids=tuple(sorted(keep)), events=events,
                   start_s={r: starts[r] for r in keep})


def run_events(stream: EventLog, cfg: RealDataConfig,
               progress: Callable[[int], None] | None = None) -> MrclamRun:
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
    if stream.dt_s is not None or models != {"unicycle"}:
        raise DataError(f"{stream.source}: a real-data run needs unicycle odometry "
                        f"(motion_model unicycle), not {sorted(models)} controls"
                        + ("" if stream.dt_s is None else " at a fixed rate")
                        + "; a bicycle log is a simulated mission's: mrslam run SCENARIO --log")
    sub = select_events(stream, cfg.robots, cfg.until_s)
    unknown = next((e for e in sub if isinstance(e, Scan) and np.any(e.ids < 0)), None)
    if unknown is not None:
        raise DataError(f"{stream.source}: robot {unknown.robot_id}'s scan at t_s "
                        f"{unknown.t_s!r} has a measurement without a landmark_id; a real-data "
                        "run uses known association (landmarks.csv needs every landmark_id)")
    driven = {e.robot_id for e in sub if isinstance(e, Odometry)}
    for r in sub.robot_ids:
        if r not in driven:
            raise DataError(f"{stream.source}: robot {r} has no odometry in the selected time "
                            "span")
    return sub, log_truth(sub)


def instants(stream: EventLog) -> int:
    """The number of measurement instants (distinct robot and time of a scan or a sighting by
    it): the unit of ``progress``."""
    return len({(e.observer_id if isinstance(e, Sighting) else e.robot_id, e.t_s)
                for e in stream if isinstance(e, Scan | Sighting)})


def _spans(stream: EventLog) -> dict[int, tuple[float, float]]:
    """Each robot's time origin and last odometry or measurement time [s]."""
    starts = stream.starts()
    end: dict[int, float] = {}
    for e in stream:
        if isinstance(e, TruePose):
            continue
        r = e.observer_id if isinstance(e, Sighting) else e.robot_id
        end[r] = max(end.get(r, -math.inf), e.t_s)
    return {r: (starts[r], end.get(r, starts[r])) for r in stream.robot_ids}


def run_stream(stream: EventLog, source: SourceTruth, cfg: RealDataConfig,
               progress: Callable[[int], None] | None = None,
               t_wall: float | None = None) -> MrclamRun:
    """The run proper: :func:`mrslam.team.engine.run_engine` advances every robot
    (:class:`~mrslam.team.engine.UnicycleRobot`) at its measurement instants on one clock and
    brings each follower map to the leader right after the later of an encounter's two
    measurements, and every ``cfg.map_period_s``. ``t_wall``: when the run began (for its
    wall time; default now)."""
    if t_wall is None:
        t_wall = time.perf_counter()
    starts = stream.starts()
    robots = {r: engine.UnicycleRobot(_estimator(cfg, rng_for(cfg.seed, "mrclam", r)),
                                      starts[r], cfg.landmark_interval_s)
              for r in stream.robot_ids}
    leader = cfg.leader_id
    encounters = engine.find_encounters((e for e in stream if isinstance(e, Sighting)),
                                        leader, cfg.encounter_window_s, cfg.encounter_gap_s)
    all_spans = _spans(stream)
    spans = {r: sp for r, sp in all_spans.items() if r != leader}
    arrivals = engine.arrival_schedule(encounters, spans, cfg.map_period_s)
    truth = _true_poses(stream)
    start_pose = {r: (None if r not in truth
                      else interpolate_pose(truth[r], np.array([starts[r]]))[0])
                  for r in robots}
    start_pose = {r: (None if p is None or not np.all(np.isfinite(p)) else p)
                  for r, p in start_pose.items()}
    team = cfg.team
    lead = make_leader(team, known_ids=True,
                       extra_ransac={"data_association_geometric": GEOMETRIC_RANSAC})
    records: list[EncounterRecord] = []
    transforms: dict[int, FloatArray] = {}
    reported = [0, 0]

    def after(t: float) -> None:
        reported[1] += 1
        if progress is not None and reported[1] % 256 == 0:
            done = sum(len(rb.times) for rb in robots.values())
            progress(done - reported[0])
            reported[0] = done

    engine.run_engine(stream, robots, arrivals,
                      lambda a: _arrival(a, robots, cfg, lead, records, transforms,
                                         start_pose, source.start_s), after)
    if progress is not None:
        progress(sum(len(rb.times) for rb in robots.values()) - reported[0])
    maps = {r: estimator_map(rb.slam, MapCombineConfig(method=cfg.map_method), r)
            for r, rb in robots.items()}
    gm = lead.finish(maps[leader])
    if cfg.map_fusion == "intersection":
        gm = equal_weight_intersection(gm)
    elif cfg.map_fusion == "joint":
        gm = _joint_global_map(robots, {r: T for r, T in transforms.items() if r in gm.robots},
                               leader)
    wall = time.perf_counter() - t_wall
    runs = {}
    for r, rb in robots.items():
        times = np.asarray([starts[r], *rb.times], dtype=float)
        p0 = start_pose[r]
        true = None if r not in truth or p0 is None else between(
            p0, interpolate_pose(truth[r], times))
        runs[r] = RobotRun(robot_id=r, start_s=starts[r], start_pose_world=p0, times_s=times,
                           est_pose=np.asarray(rb.est, dtype=float),
                           est_cov=np.asarray(rb.cov, dtype=float),
                           odo_pose=np.asarray(rb.odo, dtype=float), true_pose=true,
                           map=maps[r], n_scans=rb.n_scans,
                           n_resamples=rb.slam.counters().get("resamples", 0),
                           wall_s=rb.wall_s)
    recorded = max(end for _, end in all_spans.values()) - source.start_s
    return MrclamRun(config=cfg, dataset=source, robots=runs, encounters=records,
                     global_map=gm, transforms=transforms, wall_s=wall, recorded_s=recorded)


def _joint_global_map(robots: dict[int, engine.UnicycleRobot], transforms: dict[int, FloatArray],
                      leader: int) -> GlobalMap:
    """The global map from one graph of the leader's and every merged follower's smoother
    (:func:`~mrslam.slam.smoother.joint_landmark_map`); each landmark's sources are the merged
    robots whose map holds it."""
    m = joint_landmark_map({r: rb.slam for r, rb in robots.items()}, transforms, leader)
    combine = MapCombineConfig()
    held = {r: set(robots[r].slam.handoff_map(combine, r).ids.tolist())
            for r in (leader, *transforms)}
    sources = tuple({r: int(i) for r, ids in held.items() if int(i) in ids} for i in m.ids)
    renum = LandmarkMap(ids=np.arange(len(m), dtype=np.int64), means=m.means, covs=m.covs,
                        signatures=m.signatures, counts=m.counts, robot_id=leader,
                        meta=dict(m.meta), shape_covs=m.shape_covs)
    return GlobalMap(map=renum, sources=sources, leader_id=leader)


def _arrival(a: engine.MapArrival, robots: dict[int, engine.UnicycleRobot], cfg: RealDataConfig,
             lead: Leader, records: list[EncounterRecord], transforms: dict[int, FloatArray],
             start_pose: dict[int, FloatArray | None], t0: float) -> None:
    """Follower ``a.follower_id``'s map arrives at the leader: at encounter ``a.encounter``
    (with both robots' poses at their measurements and the mutual measurements) or
    periodically; the leader aligns, checks and merges it, and the arrival is recorded."""
    t, f, e, leader = a.time_s, a.follower_id, a.encounter, cfg.leader_id
    rv = None
    if e is not None:
        rv = engine.encounter_rendezvous(e, *robots[leader].pose_at(e.t_leader_s),
                                         *robots[f].pose_at(e.t_follower_s),
                                         cfg.robot_sigma_range_m, cfg.robot_sigma_bearing_rad)
    combine = MapCombineConfig(method=cfg.map_method)
    leader_map = estimator_map(robots[leader].slam, combine, leader)
    follower_map = estimator_map(robots[f].slam, combine, f)
    p, q = start_pose[leader], start_pose[f]
    T_true = None if p is None or q is None else between(p, q)
    arr = lead.receive(leader_map, follower_map, rv)
    transforms.update({r: T for r, (T, _) in lead.accepted.items()})
    records.append(EncounterRecord(
        **arrival_fields(arr, len(records), t, T_true,
                         overlap_true(leader_map.ids, follower_map.ids)),
        encounter=e, leader_id=leader, T_true=T_true, leader_map_landmarks=len(leader_map),
        follower_map_landmarks=len(follower_map), t_start_s=t0))
