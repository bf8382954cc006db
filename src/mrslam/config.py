"""Frozen, validated configuration models.

A scenario file (TOML) maps one-to-one onto :class:`ScenarioConfig`. Every model forbids unknown
fields, so a typo is an error rather than a silently ignored setting. Angles are given in degrees
in files (the ``_deg`` fields) and exposed in radians through ``_rad`` properties; all lengths are
metres. Loading and path resolution live in :mod:`mrslam.io.scenario`.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictBool,
    ValidationError,
    model_validator,
)

from mrslam import limits
from mrslam.errors import InputError


def _not_bool(v: object) -> object:
    """``seed = true`` is a typo, not 1; ``dt_control_s = "0.1"`` is a string, not a number
    (it is not coerced)."""
    if isinstance(v, bool):
        raise ValueError("expected a number, got a boolean")
    if isinstance(v, str):
        try:
            float(v)
        except ValueError:
            return v  # not numeric: pydantic's own message says what is expected
        raise ValueError(f"expected a number, got the string {v!r} (write it without quotes)")
    return v


_NOT_BOOL = BeforeValidator(_not_bool)
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False), _NOT_BOOL]
Pos = Annotated[float, Field(gt=0.0, allow_inf_nan=False), _NOT_BOOL]
Finite = Annotated[float, Field(allow_inf_nan=False), _NOT_BOOL]
#: a sensor's noise: positive (the filter's measurement covariance must be invertible) and
#: bounded (the square of 1e300 overflows)
Sigma = Annotated[float, Field(gt=0.0, le=1e3, allow_inf_nan=False), _NOT_BOOL]
#: control noise: zero allowed, bounded like a sensor's
ControlSigma = Annotated[float, Field(ge=0.0, le=1e3, allow_inf_nan=False), _NOT_BOOL]
#: a coordinate [m] within the physical limit of :mod:`mrslam.limits`
Coordinate = Annotated[float, Field(ge=-limits.COORDINATE_M, le=limits.COORDINATE_M,
                                    allow_inf_nan=False), _NOT_BOOL]
Point2 = tuple[Coordinate, Coordinate]
#: an estimator's registered name (:mod:`mrslam.slam.estimator`)
EstimatorName = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")]
#: an ``int`` (not a boolean) at least 0, or at least 1
NonNegInt = Annotated[int, Field(ge=0), _NOT_BOOL]
PosInt = Annotated[int, Field(ge=1), _NOT_BOOL]
#: strictly between 0 and 1
Probability = Annotated[float, Field(gt=0.0, lt=1.0), _NOT_BOOL]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


def validation_message(exc: ValidationError, prefix: str = "") -> str:
    """Every problem of a pydantic :class:`ValidationError` on one line, each naming its field
    as ``prefix.field`` (``prefix`` alone for a problem of the whole model)."""
    problems = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        name = ".".join(p for p in (prefix, loc) if p)
        if err["type"] == "extra_forbidden":
            msg = "unknown field"
        else:
            msg = str(err["msg"]).removeprefix("Value error, ")
            if "input" in err and "got" not in msg:
                got = repr(err["input"])
                msg += f", got {got if len(got) <= 60 else got[:57] + '...'}"
        problems.append(f"{name}: {msg}" if name else msg)
    return "; ".join(problems)


class InputModel(_Model):
    """Settings of a library function (alignment, merging): frozen, unknown fields forbidden,
    validated like the scenario's models, but a bad value raises
    :class:`~mrslam.errors.InputError` naming ``Model.field`` and the problem on one line
    (the scenario's models raise pydantic's ``ValidationError``, which the loader turns into a
    :class:`~mrslam.errors.ConfigError` naming the file)."""

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise InputError(validation_message(exc, type(self).__name__)) from None


class VehicleConfig(_Model):
    """Bailey's bicycle model and its control noise (fastslam/configfile.m defaults)."""

    speed_mps: Annotated[float, Field(ge=limits.MIN_SPEED_MPS, le=limits.SPEED_MPS,
                                      allow_inf_nan=False), _NOT_BOOL] = 3.0
    wheelbase_m: Pos = 4.0
    max_steer_deg: Annotated[float, Field(gt=0.0, le=90.0), _NOT_BOOL] = 30.0
    max_steer_rate_deg_s: Pos = 20.0
    sigma_speed_mps: ControlSigma = 0.3
    sigma_steer_deg: ControlSigma = 3.0
    radius_m: NonNeg = 0.5

    @property
    def max_steer_rad(self) -> float:
        return math.radians(self.max_steer_deg)

    @property
    def max_steer_rate_rad_s(self) -> float:
        return math.radians(self.max_steer_rate_deg_s)

    @property
    def sigma_steer_rad(self) -> float:
        return math.radians(self.sigma_steer_deg)


FieldOfView = Annotated[float, Field(gt=0.0, le=360.0), _NOT_BOOL]


class _RangeBearingSensor(_Model):
    """What every range-bearing sensor has: its reach, field of view and noise."""

    max_range_m: Annotated[float, Field(gt=0.0, le=limits.RANGE_M, allow_inf_nan=False),
                           _NOT_BOOL] = 30.0
    fov_deg: FieldOfView = 180.0
    sigma_range_m: Sigma = 0.1
    sigma_bearing_deg: Sigma = 1.0

    @property
    def sigma_bearing_rad(self) -> float:
        return math.radians(self.sigma_bearing_deg)

    @property
    def fov_rad(self) -> float:
        return math.radians(self.fov_deg)


class SensorConfig(_RangeBearingSensor):
    """Range-bearing landmark sensor with signature (width, z) measurements."""

    sigma_width_m: Sigma = 0.05
    sigma_z_m: Sigma = 0.05


class InterRobotSensorConfig(_RangeBearingSensor):
    """Robot-to-robot range-bearing sensor (each robot measures the other when in range)."""

    fov_deg: FieldOfView = 360.0


class SimConfig(_Model):
    """Timing of the simulation (Bailey's defaults)."""

    dt_control_s: Annotated[float, Field(ge=limits.MIN_DT_S, le=limits.MAX_DT_S,
                                         allow_inf_nan=False), _NOT_BOOL] = 0.025
    observe_every: Annotated[int, Field(ge=1), _NOT_BOOL] = 8
    loops: Annotated[int, Field(ge=1), _NOT_BOOL] = 2
    at_waypoint_m: Pos = 1.0
    max_steps: Annotated[int, Field(ge=1), _NOT_BOOL] = 1_000_000
    #: false: a route not done after ``max_steps`` is an error (a safety cap); true: the run
    #: ends there on purpose (its first ``max_steps * dt_control_s`` seconds)
    end_at_max_steps: StrictBool = False


class SmootherConfig(_Model):
    """The GTSAM smoothing back-end (``filter.estimator = "smoother"``, mrslam.slam.smoother)."""

    #: a keyframe at every scan and at least every this many control steps
    keyframe_every: Annotated[int, Field(ge=1, le=100_000), _NOT_BOOL] = 8
    #: robust loss on the landmark factors (``none``: Gaussian)
    robust: Literal["none", "huber", "cauchy"] = "none"
    #: the robust loss's threshold, in standard deviations of the whitened error
    robust_k: Pos = 1.345
    #: iSAM2's defaults (relinearize above 0.1, checked every 10th update)
    relinearize_threshold: Pos = 0.1
    relinearize_skip: Annotated[int, Field(ge=1), _NOT_BOOL] = 10
    #: unknown association: a landmark's marginal covariance (in its association gate) is
    #: computed again only once it is this many scans old (1: at every scan, exact; each costs
    #: a back-substitution through the whole Bayes tree, the smoother's main cost on a long drive)
    marginal_refresh_scans: Annotated[int, Field(ge=1, le=1000), _NOT_BOOL] = 1


class FilterConfig(_Model):
    """Per-robot estimator settings: FastSLAM 2.0 (the paper's) or the smoother."""

    #: ``fastslam``: FastSLAM 2.0 with ``particles``; ``smoother``: the GTSAM factor graph
    #: of ``[smoother]``; or any estimator registered with
    #: ``mrslam.slam.register_estimator`` (checked when the scenario is loaded)
    estimator: EstimatorName = "fastslam"
    particles: Annotated[int, Field(ge=1, le=100_000), _NOT_BOOL] = 100
    association: Literal["known", "unknown"] = "known"
    resample_threshold: Annotated[float, Field(ge=0.0, le=1.0)] = 0.75
    gate_reject: Pos = 4.0
    gate_augment: Pos = 25.0
    #: inflate the filter's noise models relative to the simulator's true noise (1 = matched)
    noise_inflation: Annotated[float, Field(ge=1.0, le=1e3, allow_inf_nan=False),
                               _NOT_BOOL] = 1.0
    #: unknown association: re-identify a landmark by its signature within this radius when
    #: the pose gates would map it again (0 disables; see FastSlam2._signature_loop_closure)
    loop_closure_radius_m: NonNeg = 15.0
    signature_gate: Pos = 13.82
    #: known association: chi-square(2) probability of the gate on re-observations of a known
    #: id (an outlier beyond it is dropped; 1 disables the gate)
    known_gate_probability: Annotated[float, Field(gt=0.0, le=1.0)] = 0.999
    #: FastSLAM 2.0's importance weights: ``sampled`` (Bailey's, at the sampled pose) or
    #: ``marginal`` (Montemerlo's)
    weighting: Literal["sampled", "marginal"] = "sampled"
    #: FastSLAM's hot path in compiled (Numba) kernels; false runs the NumPy reference code
    #: (the same results to rounding, slower)
    compiled: StrictBool = True
    #: unknown association: drop a spurious landmark once the scans it was in view unmatched
    #: reach this many times its observations (0: off; see mrslam.slam.fastslam2)
    drop_misses: Annotated[int, Field(ge=0, le=1000), _NOT_BOOL] = 0
    #: the range of the view those misses are counted in
    view_range_m: Pos = 1e6
    #: half the field of view those misses are counted in, about the heading
    view_half_angle_deg: Annotated[float, Field(gt=0.0, le=180.0)] = 180.0

    @model_validator(mode="after")
    def _gates_ordered(self) -> FilterConfig:
        if self.gate_augment < self.gate_reject:
            raise ValueError("gate_augment must be >= gate_reject")
        if self.drop_misses and self.association != "unknown":
            raise ValueError("drop_misses needs association 'unknown'")
        return self


class SignatureConfig(_Model):
    """How landmark signatures are drawn when a landmark file does not give them."""

    width_min_m: NonNeg = 0.2
    width_max_m: NonNeg = 2.0
    z_min_m: Finite = 0.0
    z_max_m: Finite = 3.0

    @model_validator(mode="after")
    def _ordered(self) -> SignatureConfig:
        if self.width_max_m < self.width_min_m:
            raise ValueError("width_max_m must be >= width_min_m")
        if self.z_max_m < self.z_min_m:
            raise ValueError("z_max_m must be >= z_min_m")
        return self


class GeneratorConfig(_Model):
    """A generated landmark set.

    - ``uniform``: ``count`` landmarks uniform in ``bounds_m``.
    - ``clustered``: ``clusters`` centres uniform in ``bounds_m``, landmarks Gaussian around them.
    - ``gradual_crowding``: landmarks within ``corridor_m`` of a polyline (``path_m``, default the
      first robot's route), their density rising along it as ``(s / L) ** power``.
    """

    kind: Literal["uniform", "clustered", "gradual_crowding"]
    #: at most 20,000 landmarks (a million took 4.5 GB and was still growing)
    count: Annotated[int, Field(ge=1, le=20_000), _NOT_BOOL]
    bounds_m: tuple[Finite, Finite, Finite, Finite] | None = None
    clusters: Annotated[int, Field(ge=1), _NOT_BOOL] = 5
    cluster_std_m: Pos = 5.0
    path_m: tuple[Point2, ...] | None = None
    corridor_m: Pos = 15.0
    power: NonNeg = 1.0
    min_separation_m: NonNeg = 0.0

    @model_validator(mode="after")
    def _check(self) -> GeneratorConfig:
        if self.kind in ("uniform", "clustered"):
            if self.bounds_m is None:
                raise ValueError(f"bounds_m [xmin, xmax, ymin, ymax] is required for '{self.kind}'")
        if self.bounds_m is not None:
            x0, x1, y0, y1 = self.bounds_m
            if not (x1 > x0 and y1 > y0):
                raise ValueError(
                    "bounds_m must be [xmin, xmax, ymin, ymax] with xmax > xmin, ymax > ymin")
        if self.path_m is not None and len(self.path_m) < 2:
            raise ValueError("path_m needs at least two points")
        return self


class WorldConfig(_Model):
    """Landmarks: from a CSV file (columns x, y and optionally z, width) or generated."""

    landmarks_csv: str | None = None
    generator: GeneratorConfig | None = None
    signature: SignatureConfig = SignatureConfig()

    @model_validator(mode="after")
    def _one_source(self) -> WorldConfig:
        if (self.landmarks_csv is None) == (self.generator is None):
            raise ValueError("give exactly one of landmarks_csv or [world.generator]")
        return self


class RobotConfig(_Model):
    """One robot: its id, true start pose in the world, route and optional overrides."""

    id: Annotated[int, Field(ge=1), _NOT_BOOL]
    start_xy_m: Point2 = (0.0, 0.0)
    start_heading_deg: Finite = 0.0
    route_csv: str | None = None
    waypoints_m: tuple[Point2, ...] | None = None
    loops: Annotated[int, Field(ge=1), _NOT_BOOL] | None = None
    vehicle: VehicleConfig | None = None
    sensor: SensorConfig | None = None

    @model_validator(mode="after")
    def _route(self) -> RobotConfig:
        if (self.route_csv is None) == (self.waypoints_m is None):
            raise ValueError("give exactly one of route_csv or waypoints_m")
        if self.waypoints_m is not None and len(self.waypoints_m) == 0:
            raise ValueError("the route is empty: waypoints_m needs at least one waypoint")
        return self

    @property
    def start_pose(self) -> tuple[float, float, float]:
        return (self.start_xy_m[0], self.start_xy_m[1], math.radians(self.start_heading_deg))


class MapCombineConfig(_Model):
    """Which single map each robot reports (section V.A)."""

    method: Literal["max_weight", "weighted", "moment_matched"] = "max_weight"
    #: the covariance of the handed-over map: the particle mixture's about the method's means
    #: (``moment_matched``), or the method's own (``combination``: eq. 15, for Table I only)
    handoff_covariance: Literal["moment_matched", "combination"] = "moment_matched"


class TeamConfig(_Model):
    """The leader/follower mission: rendezvous, alignment (section III, VI) and merging (IV).

    The thresholds keep the paper's names in their descriptions: ``th0`` signature distance of
    a candidate correspondence, ``th1`` the geometric constraint, ``th2`` the support distance,
    ``thr`` the overlap that selects data association. ``low_overlap`` (beyond the paper) says
    what happens below ``thr`` when RANSAC still finds a hypothesis the shared landmarks verify:
    the paper's ``inter_robot`` keeps the single inter-robot observation; the mission files set
    ``data_association``, which measured best over 20 seeds (``benchmarks/bench_estimators.py``).
    ``transform_covariance`` (beyond the paper) is the covariance a landmark-fitted transform is
    merged with: the fit's own (``relative``, the paper's) or with the leader map's common error
    at the shared landmarks added (``leader_frame``: honest in the leader's true frame, but the
    planners' covariance margins then close the merged map's free space, so the mission files keep
    ``relative``).
    """

    leader_id: Annotated[int, Field(ge=1), _NOT_BOOL] = 1
    #: ``paper``: Fig. 3's selector; ``fused``: both methods, consistency-checked; or one method
    #: alone, ``data_association`` or ``inter_robot`` (for comparisons)
    strategy: Literal["paper", "fused", "data_association", "inter_robot"] = "paper"
    overlap_threshold: Annotated[int, Field(ge=0), _NOT_BOOL] = 10
    #: beyond the paper, with ``strategy = "paper"``: when the overlap is below ``thr`` (Fig. 3
    #: picks the inter-robot observation) but RANSAC finds a hypothesis the shared landmarks
    #: verify, ``inter_robot`` uses the observation anyway (the paper's behaviour, what
    #: ``mrslam reproduce`` runs); ``check`` refuses the inter-robot transform when it disagrees
    #: with that hypothesis (chi-square) and uses RANSAC's; ``fuse`` also fuses both when they
    #: agree; ``data_association`` uses the verified hypothesis either way. One observation fixes
    #: the follower's heading only to the bearing noise, metres of error 200 m from its origin
    low_overlap: Literal["inter_robot", "check", "fuse", "data_association"] = "inter_robot"
    #: beyond the paper: the covariance a transform fitted to shared landmarks is merged with:
    #: ``relative`` the fit's own (shrinks with the number of landmarks; the paper's), or
    #: ``leader_frame``, plus the leader map's error at those landmarks, common to all of them
    #: (its mean covariance there and the leader's heading variance), so merged landmarks keep
    #: honest covariances in the leader's frame
    transform_covariance: Literal["relative", "leader_frame"] = "relative"
    overlap_signature_threshold_m: Pos = 0.15
    signature_threshold_m: Pos = 1.0
    geometric_threshold: Pos = 0.8
    geometric_constraint: Literal["distance", "squared"] = "distance"
    support_threshold_m: Pos = 1.0
    candidates: Literal["min", "within"] = "min"
    merge_gate: Literal["euclidean", "mahalanobis"] = "euclidean"
    merge_distance_m: Pos = 1.0
    merge_signature_threshold_m: Pos = 0.3
    inflate_transform_uncertainty: bool = True
    #: two robots must have been out of each other's sight this long before they meet again
    rendezvous_gap_s: NonNeg = 10.0
    #: the final global map: ``kalman``, the merger's fusion of the robots' maps (eq. 12-13,
    #: what a networked leader can build from the maps it receives); ``intersection``, its
    #: equal-weight covariance intersection; ``joint`` (in-process missions whose robots run the
    #: smoother with known association), one factor graph of every merged robot's smoother
    #: under the accepted transforms, each robot's evidence counted once and the correlations
    #: between the robots' maps kept. Unset: ``joint`` where it can be built (the smoother with
    #: known association, in process), else ``kalman`` (:attr:`ScenarioConfig.map_fusion`)
    global_map: Literal["kalman", "intersection", "joint"] | None = None
    #: beyond the paper (0: off): the leader refuses a data association transform with fewer
    #: supports (:func:`mrslam.align.verify.evidence_check`; trees in rows give chance
    #: alignments)
    min_supports: Annotated[int, Field(ge=0), _NOT_BOOL] = 0
    #: beyond the paper (0: off): ... or with fewer supports than this fraction of the
    #: signature overlap
    min_support_fraction: NonNeg = 0.0


class AlignmentConfig(_Model):
    """Map alignment beyond the paper's section III.A."""

    #: refine RANSAC's winner by covariance-weighted Gauss-Newton over its supports (beyond the
    #: paper, which stops at the best hypothesis; see mrslam.align.ransac)
    refine: StrictBool = True


class ScenarioConfig(_Model):
    """A whole scenario: world, robots, vehicle, sensors, filter and the seed."""

    name: str = "scenario"
    seed: Annotated[int, Field(ge=0), _NOT_BOOL] = 0
    #: the landmark signature the leader counts overlap with (section VI): ``"width"`` alone
    #: (the paper's) or ``"width_z"`` (width and height; makes the count track the true overlap)
    signature: Literal["width", "width_z"] = "width_z"
    world: WorldConfig
    robots: Annotated[tuple[RobotConfig, ...], Field(min_length=1)]
    sim: SimConfig = SimConfig()
    vehicle: VehicleConfig = VehicleConfig()
    sensor: SensorConfig = SensorConfig()
    inter_robot: InterRobotSensorConfig = InterRobotSensorConfig()
    filter: FilterConfig = FilterConfig()
    smoother: SmootherConfig = SmootherConfig()
    map: MapCombineConfig = MapCombineConfig()
    team: TeamConfig = TeamConfig()
    alignment: AlignmentConfig = AlignmentConfig()

    @model_validator(mode="after")
    def _unique_ids(self) -> ScenarioConfig:
        ids = [r.id for r in self.robots]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be unique, got {ids}")
        if len(ids) > 1 and self.team.leader_id not in ids:
            raise ValueError(f"team.leader_id {self.team.leader_id} is not a robot id ({ids})")
        if self.team.global_map == "joint" and (self.filter.estimator != "smoother"
                                                 or self.filter.association != "known"):
            raise ValueError("team.global_map = 'joint' needs filter.estimator = 'smoother' "
                             "with filter.association = 'known' (one graph of the robots' "
                             f"smoothers), got {self.filter.estimator!r} with "
                             f"{self.filter.association!r} association")
        return self

    def vehicle_for(self, robot: RobotConfig) -> VehicleConfig:
        return robot.vehicle or self.vehicle

    @property
    def map_fusion(self) -> Literal["kalman", "intersection", "joint"]:
        """How an in-process mission builds its final global map: ``team.global_map``, or
        unset, ``joint`` for the smoother with known association (one graph of the robots'
        smoothers: on two_robots and four_robots, seeds 1-20, its aligned RMSE and NEES better
        than Kalman fusion's, BENCHMARKS.md, ``benchmarks/bench_fusion.py``), else ``kalman``."""
        if self.team.global_map is not None:
            return self.team.global_map
        if self.filter.estimator == "smoother" and self.filter.association == "known":
            return "joint"
        return "kalman"

    def sensor_for(self, robot: RobotConfig) -> SensorConfig:
        return robot.sensor or self.sensor

    def loops_for(self, robot: RobotConfig) -> int:
        return robot.loops if robot.loops is not None else self.sim.loops


# ---------------------------------------------------------------------- real-data missions
#: landmark (range [m], bearing [rad]) noise per (estimator, association) when the file leaves
#: it unset (RealDataConfig's docstring says why)
LANDMARK_SIGMAS: dict[tuple[str, str], tuple[float, float]] = {
    ("smoother", "known"): (0.8, 0.08), ("smoother", "unknown"): (0.131, 0.0083),
    ("fastslam", "known"): (0.30, 0.08), ("fastslam", "unknown"): (0.30, 0.08)}


class AckermannConfig(_Model):
    """An Ackermann car's geometry (:class:`mrslam.motion.ackermann.AckermannModel`; defaults:
    Victoria Park's car): wheelbase ``L``, the speed encoder ``H`` to the left of the rear axle's
    centre, the laser ``a`` ahead of the rear axle and ``b`` to its left [m]."""

    wheelbase_m: Annotated[float, Field(gt=0.0, le=20.0, allow_inf_nan=False), _NOT_BOOL] = 2.83
    encoder_offset_m: Annotated[float, Field(ge=0.0, le=5.0, allow_inf_nan=False),
                                _NOT_BOOL] = 0.76
    laser_ahead_m: Annotated[float, Field(ge=-20.0, le=20.0, allow_inf_nan=False),
                             _NOT_BOOL] = 3.78
    laser_left_m: Annotated[float, Field(ge=-5.0, le=5.0, allow_inf_nan=False), _NOT_BOOL] = 0.50


class UnicycleConfig(_Model):
    """A unicycle robot's range-bearing sensor, ``sensor_ahead_m`` ahead of and
    ``sensor_left_m`` to the left of the point its odometry's speed is of (its reference point)
    [m] (:class:`mrslam.motion.unicycle.UnicycleModel`; default 0: the sensor at that point).
    With an offset the estimated poses are the sensor's and the true poses (given for the
    reference point) are moved to the sensor before scoring (``docs/log_format.md``)."""

    sensor_ahead_m: Annotated[float, Field(ge=-20.0, le=20.0, allow_inf_nan=False),
                              _NOT_BOOL] = 0.0
    sensor_left_m: Annotated[float, Field(ge=-5.0, le=5.0, allow_inf_nan=False), _NOT_BOOL] = 0.0


class RealDataConfig(_Model):
    """A mission on recorded real data (an MRCLAM folder or a unicycle CSV log): the settings
    of ``[mission]`` in a real-data mission file (``configs/mrclam6.toml``) and of
    :func:`mrslam.experiments.mrclam.run_mrclam`.

    The default estimator is the smoother with the joint global map (``global_map="joint"``:
    one factor graph of every merged robot, :func:`mrslam.slam.smoother.joint_landmark_map`)
    and the sensor noise as measured; ``estimator="fastslam"`` is the paper's FastSLAM 2.0 with
    its own noise defaults. BENCHMARKS.md has the accuracy and NEES each gives on datasets 6
    and 1.

    Noise levels: :func:`mrslam.experiments.mrclam.estimate_noise` on dataset 6 (1 s windows)
    gives odometry sigma_v 0.056 m/s and sigma_w 0.103 rad/s per 100 Hz sample, landmark range
    0.131 m and bearing 0.0083 rad (1.5 % of the measurements are 5-sigma outliers),
    robot-to-robot range 0.095 m and bearing 0.0066 rad. These are the spreads of single
    residuals; the residuals are correlated in time (the odometry sigmas grow with the window; a
    landmark seen from one place keeps its error), which an estimator taking every sample as
    independent does not know. So every estimator uses one measurement of a landmark per
    ``landmark_interval_s`` = 1 s and the odometry inflated to 0.12 m/s and 0.20 rad/s.

    Landmark noise, per estimator (``sigma_range_m`` / ``sigma_bearing_rad`` unset): the
    smoother uses 0.8 m and 0.08 rad, its Cauchy loss bounds the outliers; FastSLAM uses 0.30 m
    and 0.08 rad. Both are inflated from the measured spread because a landmark's errors are
    correlated over the minutes a robot sees it, so its factors are far fewer independent
    measurements than they count as: with the measured 0.131 m and 0.0083 rad the smoother's
    global map on dataset 6 was as accurate (aligned RMSE 0.044 m) but its mean NEES 30 after
    the SE(2) fit and 4.1 in the leader's frame. The smoother's levels were chosen on dataset 6
    (the least noise whose NEES lies inside [1, 4] in both frames with a margin: 2.6 after the
    fit, 1.6 in the leader's frame, RMSE 0.045 m) and checked on dataset 1 (0.044 m, NEES 2.2
    after the fit; 0.032 m and 16.5 with the measured levels). A fixed level is right for one
    length of run only: on the first 240 s of dataset 6 the same levels give NEES 0.44 after the
    fit and 1.2 in the leader's frame (conservative; the measured levels gave 7.1 and 4.0).
    Under unknown association the smoother keeps the measured levels: its nearest-neighbour
    association gates on them, and with the inflated ones it no longer tells MRCLAM's
    landmarks apart (robot 2 of the first 200 s unmerged).
    Both estimators' figures on both datasets: BENCHMARKS.md.

    Global map: ``"kalman"`` fuses the robots' maps one by one (eq. 12-13) as if they were
    independent (they are not: the transforms are fitted to the same maps, the robots share the
    landmarks' measurement biases); ``"intersection"`` (FastSLAM's default) keeps the Kalman
    means and takes covariance intersection's equal weights
    (:func:`~mrslam.merge.equal_weight_intersection`), consistent whatever the correlation;
    ``"joint"`` (the smoother's default) solves one graph of every merged robot, each robot's
    evidence counted once.

    Attributes:
        robots: robot ids to run.
        leader_id: the robot that merges the others' maps.
        until_s: process only the first ``until_s`` seconds (None: all).
        particles: particles per robot (FastSLAM).
        seed: seed of every filter's generator.
        sigma_v_mps, sigma_w_radps: per-odometry-sample (v, w) standard deviations (the
            unicycle ``motion_cov`` is their diagonal).
        sigma_range_m, sigma_bearing_rad: landmark measurement noise (None: the estimator's
            default, :attr:`landmark_sigmas`).
        robot_sigma_range_m, robot_sigma_bearing_rad: robot-to-robot measurement noise.
        max_odometry_hold_s: an odometry sample drives the robot until the next one, at most
            this long (longer gaps: the robot is taken as stopped).
        encounter_window_s: both robots' measurements of each other within this window pair up.
        encounter_gap_s: a pairing is a new encounter if the pair had none for this long.
        overlap_threshold: Fig. 3 ``thr`` (shared landmarks).
        strategy: ``"paper"`` (Fig. 3 selector) or ``"fused"``.
        map_method: how each robot's particle maps are combined.
        weighting: FastSLAM 2.0 importance weights (``"sampled"`` or ``"marginal"``).
        estimator: the per-robot estimator (``"smoother"`` or ``"fastslam"``).
        robust: the smoother's loss on landmark factors (``"cauchy"``: the camera's gross
            misreadings get bounded influence).
        known_gate_probability: chi-square gate of known-id re-observations (1 disables it).
        marginal_refresh_scans: the smoother under unknown association: a landmark's marginal
            in its gate is computed again once it is this many scans old
            (:attr:`SmootherConfig.marginal_refresh_scans`; 1: every scan).
        map_period_s: besides at encounters, every follower sends its map this often [s]
            (0: only at encounters).
        landmark_interval_s: a robot uses a landmark's measurement only if it used none of the
            same landmark in the last ``landmark_interval_s`` seconds (0: every measurement).
        global_map: ``"kalman"``, ``"intersection"`` or ``"joint"`` (needs the smoother); None:
            joint for the smoother with known association, else intersection
            (:attr:`map_fusion`).
        association: ``"known"`` (every measurement carries its landmark's id, MRCLAM's
            barcodes) or ``"unknown"`` (unlabelled landmarks matched by position and signature,
            Victoria Park's trees: FastSLAM 2.0's per-particle association, or the smoother's
            nearest neighbour on its marginals).
        sigma_steer_rad: per-sample steering noise of an Ackermann car's odometry (its
            ``motion_cov`` is diag(``sigma_v_mps``, ``sigma_steer_rad``)^2).
        sigma_diameter_m: noise of a measured landmark signature (a tree's diameter) under
            unknown association.
        loop_closure_radius_m: unknown association: re-identify a landmark by its signature
            within this radius when the pose gates would map it again (0: off).
        vehicle: an Ackermann car's geometry (:class:`AckermannConfig`), for odometry in the
            ``ackermann`` motion model.
        unicycle: a unicycle robot's sensor offset (:class:`UnicycleConfig`), for odometry in
            the ``unicycle`` motion model.
        drop_misses: unknown association with FastSLAM: drop a landmark once the scans in
            which it was in view with no observation near it reach ``drop_misses`` times its
            observations (spurious detections seen once; 0: off).
        view_range_m: the range of the view a miss is counted in [m].
        view_half_angle_deg: half the field of view a miss is counted in, about the heading.
        merge_min_supports, merge_min_support_fraction: the leader refuses a data association
            transform with fewer supports, or fewer than this fraction of the signature overlap
            (:func:`mrslam.align.verify.evidence_check`; 0: off).
    """

    robots: Annotated[tuple[Annotated[int, Field(ge=1), _NOT_BOOL], ...],
                      Field(min_length=1)] = (1, 2, 3, 4, 5)
    leader_id: Annotated[int, Field(ge=1), _NOT_BOOL] = 1
    until_s: NonNeg | None = None
    particles: Annotated[int, Field(ge=1, le=100_000), _NOT_BOOL] = 100
    seed: Annotated[int, Field(ge=0), _NOT_BOOL] = 0
    sigma_v_mps: Sigma = 0.12
    sigma_w_radps: Sigma = 0.20
    sigma_range_m: Sigma | None = None
    sigma_bearing_rad: Sigma | None = None
    robot_sigma_range_m: Sigma = 0.10
    robot_sigma_bearing_rad: Sigma = 0.01
    max_odometry_hold_s: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False),
                                   _NOT_BOOL] = 1.1
    encounter_window_s: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False),
                                  _NOT_BOOL] = 1.0
    encounter_gap_s: NonNeg = 30.0
    overlap_threshold: Annotated[int, Field(ge=0), _NOT_BOOL] = 10
    strategy: Literal["paper", "fused"] = "paper"
    map_method: Literal["max_weight", "weighted", "moment_matched"] = "moment_matched"
    weighting: Literal["sampled", "marginal"] = "sampled"
    estimator: EstimatorName = "smoother"
    robust: Literal["none", "huber", "cauchy"] = "cauchy"
    known_gate_probability: Annotated[float, Field(gt=0.0, le=1.0)] = 0.999
    marginal_refresh_scans: Annotated[int, Field(ge=1, le=1000), _NOT_BOOL] = 1
    map_period_s: NonNeg = 30.0
    landmark_interval_s: NonNeg = 1.0
    global_map: Literal["kalman", "intersection", "joint"] | None = None
    association: Literal["known", "unknown"] = "known"
    sigma_steer_rad: Sigma = 0.079
    sigma_diameter_m: Sigma = 0.05
    loop_closure_radius_m: NonNeg = 0.0
    vehicle: AckermannConfig = Field(default_factory=lambda: AckermannConfig())
    unicycle: UnicycleConfig = UnicycleConfig()
    drop_misses: Annotated[int, Field(ge=0, le=1000), _NOT_BOOL] = 0
    view_range_m: Pos = 1e6
    view_half_angle_deg: Annotated[float, Field(gt=0.0, le=180.0)] = 180.0
    # -- the leader's evidence check of a data association transform (TeamConfig.min_supports)
    merge_min_supports: Annotated[int, Field(ge=0), _NOT_BOOL] = 0
    merge_min_support_fraction: NonNeg = 0.0

    def __init__(self, **data: Any) -> None:
        """Keyword construction from code: bad values raise :class:`~mrslam.errors.InputError`
        naming the bare field (``until_s: ...``; a file's values are checked by the loader of
        :mod:`mrslam.io.scenario`, which names the file and the table too)."""
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise InputError(validation_message(exc)) from None

    @model_validator(mode="after")
    def _consistent(self) -> RealDataConfig:
        if self.drop_misses and (self.association != "unknown" or self.estimator != "fastslam"):
            raise ValueError(f"drop_misses needs association 'unknown' and estimator 'fastslam' "
                             f"(FastSLAM's spurious-landmark drop), got {self.association!r} and "
                             f"{self.estimator!r}")
        if len(set(self.robots)) != len(self.robots):
            raise ValueError(f"robots: repeated ids in {list(self.robots)}")
        if self.leader_id not in self.robots:
            raise ValueError(f"leader {self.leader_id} is not among the robots "
                             f"{list(self.robots)}")
        if self.global_map == "joint" and (self.estimator, self.association) != ("smoother",
                                                                                "known"):
            raise ValueError("global_map: 'joint' needs estimator 'smoother' and association "
                             "'known' (the robots' factor graphs, one variable per landmark id), "
                             f"got {self.estimator!r} and {self.association!r}")
        return self

    def with_(self, **changes: object) -> RealDataConfig:
        """A copy with ``changes``, validated."""
        return RealDataConfig(**{**self.model_dump(), **changes})

    @property
    def motion_cov(self) -> np.ndarray:
        return np.diag([self.sigma_v_mps**2, self.sigma_w_radps**2])

    @property
    def landmark_sigmas(self) -> tuple[float, float]:
        """Landmark range [m] and bearing [rad] noise: the fields, or the estimator's default
        (smoother: 0.8 m, 0.08 rad under known association, the measured 0.131 m, 0.0083 rad
        under unknown; FastSLAM: 0.30 m, 0.08 rad)."""
        r, b = LANDMARK_SIGMAS.get((self.estimator, self.association),
                                   LANDMARK_SIGMAS[("fastslam", self.association)])
        return (r if self.sigma_range_m is None else self.sigma_range_m,
                b if self.sigma_bearing_rad is None else self.sigma_bearing_rad)

    @property
    def map_fusion(self) -> Literal["kalman", "intersection", "joint"]:
        """How the global map is built: the field, or joint for the smoother, intersection
        for FastSLAM."""
        if self.global_map is not None:
            return self.global_map
        if self.estimator == "smoother" and self.association == "known":
            return "joint"
        return "intersection"

    @property
    def ackermann_cov(self) -> np.ndarray:
        """Per-sample covariance of an Ackermann car's (encoder speed, steering) controls."""
        return np.diag([self.sigma_v_mps**2, self.sigma_steer_rad**2])

    @property
    def signature_cov(self) -> np.ndarray:
        """Covariance of a measured signature (width [m], height [m]; the height unused)."""
        return np.diag([self.sigma_diameter_m**2, 1e-6])

    @property
    def range_bearing_cov(self) -> np.ndarray:
        r, b = self.landmark_sigmas
        return np.diag([r**2, b**2])

    def to_dict(self) -> dict[str, object]:
        """The resolved settings (what a result folder's ``config.json`` records)."""
        d = self.model_dump()
        d["robots"] = list(self.robots)
        d["sigma_range_m"], d["sigma_bearing_rad"] = self.landmark_sigmas
        d["global_map"] = self.map_fusion
        return d

    @property
    def team(self) -> TeamConfig:
        """The mission's alignment and merging settings. Known association: the landmark ids are
        the signatures ``(id, 0)``: the signature overlap is the number of shared ids, RANSAC's
        candidates are the same-id pairs, and same-id landmarks are fused (the signature
        thresholds, th0 among them, are 0.5: half the spacing of two integer ids, in id units).
        Unknown association: the signatures are the measured widths (diameters): the simulated
        missions' settings with the signature thresholds at three times
        ``sigma_diameter_m``."""
        return self.team_for(signatures=True)

    @property
    def _evidence(self) -> dict[str, Any]:
        """The leader's evidence check settings, as ``TeamConfig`` fields."""
        return {"min_supports": self.merge_min_supports,
                "min_support_fraction": self.merge_min_support_fraction}

    def team_for(self, signatures: bool) -> TeamConfig:
        """:attr:`team`; ``signatures`` False: unknown association in a log without signatures
        (every landmark looks alike), matched by geometry alone: RANSAC's candidates are every
        pair (eq. 2 and the supports decide) and a hypothesis the shared landmarks verify is
        used whatever the (meaningless) signature overlap (``low_overlap =
        "data_association"``)."""
        if self.association == "unknown" and not signatures:
            return TeamConfig(leader_id=self.leader_id, strategy=self.strategy,
                              overlap_threshold=self.overlap_threshold,
                              low_overlap="data_association", signature_threshold_m=1e6,
                              candidates="within", geometric_threshold=0.3,
                              support_threshold_m=0.3, merge_signature_threshold_m=1e6,
                              **self._evidence)
        if self.association == "unknown":
            sig = 3.0 * self.sigma_diameter_m
            return TeamConfig(leader_id=self.leader_id, strategy=self.strategy,
                              overlap_threshold=self.overlap_threshold,
                              overlap_signature_threshold_m=sig, signature_threshold_m=sig,
                              merge_signature_threshold_m=sig, **self._evidence)
        return TeamConfig(leader_id=self.leader_id, strategy=self.strategy,
                          overlap_threshold=self.overlap_threshold,
                          overlap_signature_threshold_m=0.5, signature_threshold_m=0.5,
                          geometric_threshold=0.5, support_threshold_m=0.5, candidates="min",
                          merge_gate="euclidean", merge_distance_m=1.0,
                          merge_signature_threshold_m=0.5, **self._evidence)


class SourceConfig(_Model):
    """Where a mission's events come from (``[source]``).

    ``kind``: ``"sim"`` (the simulator; the scenario file's ``[world]`` and ``[[robots]]``),
    ``"mrclam"`` (an MRCLAM dataset folder) or ``"csv"`` (a CSV mission log folder,
    ``docs/log_format.md``). ``path``: the folder, relative to the data folder (``MRSLAM_DATA``)
    when it is not found relative to the mission file.
    """

    #: ``sim``, or a registered real-data source (``mrclam``, ``csv``;
    #: ``mrslam.experiments.sources.register_source``)
    kind: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] = "sim"
    path: str | None = None

    @model_validator(mode="after")
    def _path_given(self) -> SourceConfig:
        if self.kind != "sim" and not self.path:
            raise ValueError(f"source.path: a '{self.kind}' source needs the folder's path")
        return self


class MissionFileConfig(_Model):
    """A real-data mission file: a name, its ``[source]`` and its ``[mission]`` settings
    (:class:`RealDataConfig`). ``mrslam run FILE`` runs it; a file without ``[source]`` (or with
    ``kind = "sim"``) is a simulated scenario (:class:`ScenarioConfig`)."""

    name: str = "mission"
    source: SourceConfig
    mission: RealDataConfig = RealDataConfig()
