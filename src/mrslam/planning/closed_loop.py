"""Closed-loop execution: the robot drives in the true world, localising on the map.

Before moving, the robot scans once where it stands and updates its localiser (``initial_scan``),
so that the first plan starts from an estimate corrected by the landmarks around the start and
keeps clear of the landmarks in view that the map lacks (new obstacles, as in 3.).

Each control period (``DriveConfig.dt_s``):

1. guidance computes the steering command from the *estimated* pose (map frame), as the
   planner's ``guidance`` says (:class:`~mrslam.planning.base.Planner`):
   - ``"pursuit"`` (``safe``, ``tangent``): pure pursuit on the plan. Bailey's model
     moves its reference point along ``heading + G`` with path curvature ``sin(G) / WB``; the
     target is the plan point ``lookahead_m`` of arc length past the plan point nearest the
     estimate, ``alpha`` its bearing from the direction of motion, the commanded curvature
     ``2 sin(alpha) / l`` (``l`` the distance to the target), so
     ``G_cmd = asin(clip(WB * kappa))``; the wheel follows with the steering rate limit;
   - ``"reactive"`` (the paper's planner): its rule (:mod:`mrslam.planning.paper`) applied to
     the estimated pose each period;
2. the true vehicle moves with the commanded controls plus control noise
   (``sigma_speed_mps``, ``sigma_steer_deg`` of the vehicle),
   :func:`~mrslam.motion.bicycle.predict_true`;
3. the localiser (:class:`~mrslam.planning.localise.EkfLocaliser`) predicts with the commanded
   controls; every ``observe_every`` periods the range-bearing sensor
   (:func:`~mrslam.sim.sensors.observe_landmarks`) observes the true world and the localiser
   updates, and so do the landmarks tracked relative to the robot (for a planner with
   ``relative_margins``, the safe one); an observation of a landmark the map lacks becomes a
   new obstacle in
   the map (position from the estimate; covariance from the measurement and the whole pose
   estimate, its heading error moving a far landmark sideways);
4. the robot replans from its estimate when the estimate strays more than
   ``replan_deviation_m`` from the plan, when a new obstacle's disc meets the rest of the plan,
   or when the plan ends short of the goal, or (with ``relative_margins``) when the
   rest of the plan enters the safety disc of a landmark whose relative estimate moved or
   tightened (at most ``max_replans`` times). A replan that finds
   no path leaves the old plan in force and is retried a second later, unless the goal itself
   turned out to be blocked or the old plan is used up. A replan starts where the car's
   steering, unwound at its rate limit, brings it (``unwind_steering``).

Crowded space (``relax_margins``): every plan, the first one included, that finds no path is
tried again with the planner's looser margins (its ``relaxations()``); a goal inside the
loosest margin but outside the bodies is replaced by its nearest safe point
(:mod:`mrslam.planning.crowded`). While a plan is so degraded the full margin and the goal
itself are retried every 3 s (the margins shrink as the robot observes the landmarks; the
retry is taken when worth it, ``worthwhile_upgrades``); at the
nearest safe point with the goal still inside a margin, the drive ends, not reached, and says
so. A start inside a margin is the planner's to get out of (the safe planner relaxes the margin
near the start, :meth:`~mrslam.planning.curvature.SafePlanner.plan_among`). What was relaxed is
in the outcome's reason.

The drive stops when the *estimate* is within the goal tolerance (the goal is a point of the map)
and, with ``stop_at_closest``, no longer closing in on it (or within a fifth of the tolerance),
or when the step budget is spent. Collisions and clearance are judged afterwards on the true poses
(:func:`~mrslam.planning.base.evaluate_path`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from mrslam.arrays import FloatArray
from mrslam.config import SensorConfig
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.motion.bicycle import predict_true
from mrslam.planning.base import (
    HeadingRule,
    Planner,
    UnreachableGoalError,
    as_goal,
    as_start,
    max_deviation,
)
from mrslam.planning.drive import DriveConfig, steer_towards_heading, unwind_steering
from mrslam.planning.localise import EkfLocaliser
from mrslam.planning.relative import RelativeLandmarks
from mrslam.planning.routing import (
    Route,
    blocked_ahead,
    extended,
    plan_from,
    pure_pursuit_steer,
    pursuit_or_reactive,
    pursuit_target,
    tracked_blocked,
)
from mrslam.sim.sensors import LandmarkObservations, observe_landmarks
from mrslam.sim.world import World
from mrslam.slam.models import G_x, G_z, g

#: the straight piece past a plan's end that :meth:`ClosedLoopResult.tracking_deviation_m`
#: measures against (pure pursuit drives on along the last piece, a ray in effect) [m]
PAST_END_M = 100.0

class ClosedLoopConfig(BaseModel):
    """How a plan is executed closed loop (see the module docstring).

    Attributes:
        drive: vehicle, control period, goal tolerance and step budget.
        sensor: the range-bearing sensor.
        observe_every: control periods between scans.
        lookahead_m: pure-pursuit lookahead [m].
        replan_deviation_m: replan when the estimate is this far from the plan [m].
        max_replans: bound on replans.
        control_noise: drive the true vehicle with the vehicle's control noise.
        sensor_noise: add the sensor's noise to observations.
        initial_std_m, initial_std_deg: the localiser's initial position and heading std.
        new_obstacles: add observed landmarks the map lacks as obstacles.
        initial_scan: scan once standing at the start and update the localiser before the first
            plan (the start estimate is then corrected by the landmarks around the start, and
            the landmarks in view that the map lacks are obstacles of the first plan).
        relative_margins: the safe planner's margins from the landmarks' positions relative to
            the robot, estimated from its own observations and odometry
            (:class:`~mrslam.planning.relative.RelativeLandmarks`, forgotten beyond twice the
            sensor range), wherever they are tighter than the map's covariance plus the
            localisation covariance.
        relax_margins: a plan that finds no path is tried again with the planner's looser
            margins (its ``relaxations()``), and a goal inside the loosest margin replaced by its
            nearest safe point, before giving up (said in the outcome's reason); off, the first
            no-path answer stands.
        unwind_steering: a replan starts where the car's steering, unwound to straight at the
            steering rate limit, brings it (:func:`~mrslam.planning.drive.unwind_steering`), the
            route being those poses and then the plan: the plan's first piece starts at the
            car's curvature and direction of motion (off, a replan started at the estimate with
            the steering wherever it was, and the car strayed up to 1.4 m off the new plan, into
            landmarks, while its steering swung over).
        worthwhile_upgrades: while a plan is degraded, the full margin retried every 3 s
            replaces it only when less degraded and not much longer than its rest
            (``UPGRADE_FACTOR``, ``UPGRADE_EXTRA_M``); off, any plan found replaces it.
        upgrade_expansions: the search budget of each such retry (a planner with
            ``budgeted``; 0: the planner's own): a retry is a chance taken while the degraded
            plan is driven, and one that cannot finish quickly keeps that plan (the full budget
            of 300,000 expansions per margin spent every 3 s planned for minutes).
        stop_at_closest: within the goal tolerance, drive on while the estimate still closes in
            on the goal (off, stop on entering the tolerance: 0.9-0.96 m short by the estimate,
            which with the map's local misfit of 1-1.7 m left the true goal 1.5-2.2 m away).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    drive: DriveConfig = DriveConfig()
    sensor: SensorConfig = SensorConfig()
    observe_every: Annotated[int, Field(ge=1)] = 8
    lookahead_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 2.0
    replan_deviation_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1.5
    max_replans: Annotated[int, Field(ge=0)] = 60
    control_noise: bool = True
    sensor_noise: bool = True
    initial_std_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.3
    initial_std_deg: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 1.0
    new_obstacles: bool = True
    initial_scan: bool = True
    relative_margins: bool = True
    relax_margins: bool = True
    unwind_steering: bool = True
    worthwhile_upgrades: bool = True
    upgrade_expansions: Annotated[int, Field(ge=0, le=10_000_000)] = 20_000
    stop_at_closest: bool = True


#: an upgrade of a degraded plan is taken when no longer than this times the rest of the old
#: plan plus ``UPGRADE_EXTRA_M`` [m]
UPGRADE_FACTOR = 1.5
UPGRADE_EXTRA_M = 10.0


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """One closed-loop drive.

    Attributes:
        true_poses: ``(T, 3)`` the vehicle's true poses (the world frame of the truth given).
        est_poses: ``(T, 3)`` the localiser's estimates (the map's frame).
        waypoints: ``(K, 2)`` the last plan (empty for the reactive planner).
        plans: every plan made, ``(K_i, 2)`` each.
        reached: the estimate came within the goal tolerance.
        reason: one line on the outcome.
        replans: plans made after the first.
        planning_time_s: wall time spent planning [s].
        planned_length_m: length of the first plan [m] (``nan`` for the reactive planner).
        localisation_rmse_m: RMS distance between estimated and true positions [m] (meaningful
            when the map's frame and the truth's frame agree).
        new_obstacles: landmarks added to the map during the drive.
        plan_index: ``(T,)`` the plan (index into ``plans``) that guided the drive to each pose
            (-1: none, the reactive planner).
    """

    true_poses: FloatArray
    est_poses: FloatArray
    waypoints: FloatArray
    plans: list[FloatArray] = field(default_factory=list)
    reached: bool = False
    reason: str = ""
    replans: int = 0
    planning_time_s: float = 0.0
    planned_length_m: float = float("nan")
    localisation_rmse_m: float = float("nan")
    new_obstacles: int = 0
    plan_index: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))

    def tracking_deviation_m(self) -> float:
        """The largest distance [m] from an estimated position to the plan that was guiding
        the robot there, as pure pursuit follows it (straight on past its end,
        :func:`~mrslam.planning.routing.pursuit_target`); each replan judged from its own
        start; ``nan`` without a plan. How well the controller follows its plans, in the map's
        frame (without noise the estimate is the true pose)."""
        worst = float("nan")
        for j, plan in enumerate(self.plans):
            at = self.est_poses[self.plan_index == j, :2]
            if at.shape[0] and plan.shape[0]:
                d = max_deviation(at, extended(plan, PAST_END_M))
                worst = d if not worst >= d else worst  # nan-safe max
        return worst


def _with_obstacles(landmarks: LandmarkMap, xy: list[FloatArray], covs: list[FloatArray],
                    widths: list[float]) -> LandmarkMap:
    n = len(xy)
    if n == 0:
        return landmarks
    new_ids = (int(landmarks.ids.max()) + 1 if len(landmarks) else 0) + np.arange(n)
    return LandmarkMap(
        ids=np.concatenate([landmarks.ids, new_ids]),
        means=np.concatenate([landmarks.means, np.asarray(xy)]),
        covs=np.concatenate([landmarks.covs, np.asarray(covs)]),
        signatures=np.concatenate([landmarks.signatures,
                                   np.stack([np.asarray(widths), np.zeros(n)], axis=1)]),
        counts=np.concatenate([landmarks.counts, np.ones(n, np.int64)]),
        robot_id=landmarks.robot_id,
    )


def drive_closed_loop(
    planner: Planner,
    landmarks: LandmarkMap,
    world: World,
    true_start: ArrayLike,
    est_start: ArrayLike,
    goal: ArrayLike,
    config: ClosedLoopConfig,
    rng: np.random.Generator,
    id_to_index: Mapping[int, int] | None = None,
) -> ClosedLoopResult:
    """Drive from ``true_start`` (truth) / ``est_start`` (map frame) to ``goal`` (map frame).

    Args:
        planner: a planner with ``guidance = "pursuit"`` (``SafePlanner``, ``TangentPlanner``:
            plan and pure pursuit) or ``"reactive"`` (``PaperPlanner``: its rule on the
            estimate); see :class:`~mrslam.planning.base.Planner`.
        landmarks: the map the robot localises and plans on.
        world: the true landmarks, in the frame of ``true_start``.
        true_start, est_start: ``(3,)`` poses.
        goal: ``(2,)`` in the map's frame.
        config: see :class:`ClosedLoopConfig`.
        rng: noise source.
        id_to_index: known association (sensor id -> map row), ``None`` for nearest neighbour.

    Raises:
        UnreachableGoalError: the first plan proves or finds no path (later replans that find
            none end the drive with ``reached=False``).
        InputError: the planner declares no closed-loop guidance.
    """
    d = _Drive(planner, landmarks, world, true_start, est_start, goal, config, rng, id_to_index)
    reached = False
    k = 0
    for k in range(d.budget):
        est = d.loc.pose
        if d.at_goal(est):
            reached = True
            break
        if d.at_substitute(k, est):
            break
        if not d.guide(k, est):  # 1. (and 4.: a replan off the plan or at its end)
            break
        d.move()  # 2.
        if (k + 1) % d.cfg.observe_every == 0:
            added = d.observe()  # 3.
            if added and not d.replan_around_new_obstacles(added):  # 4.
                d.record(k + 1)
                k += 1
                break
        d.record(k + 1)
    else:
        k = d.budget
        reached = d.at_goal(d.loc.pose, final=True)
    return d.result(k + 1, reached)


class _Drive:
    """The state of one closed-loop drive: the start (the initial scan and the first plan) and
    the steps of each control period, 1. to 4. of the module docstring, as methods."""

    def __init__(self, planner: Planner, landmarks: LandmarkMap, world: World,
                 true_start: ArrayLike, est_start: ArrayLike, goal: ArrayLike,
                 config: ClosedLoopConfig, rng: np.random.Generator,
                 id_to_index: Mapping[int, int] | None) -> None:
        self.pursuit, self.reactive = pursuit_or_reactive(planner)
        self.cfg = cfg = config
        self.drive, self.veh = drive, veh = cfg.drive, cfg.drive.vehicle
        self.landmarks, self.world, self.rng = landmarks, world, rng
        ts, es = np.asarray(as_start(true_start)), np.asarray(as_start(est_start))
        self.gl = gl = as_goal(goal)
        self.goal_xy = np.asarray(gl)
        self.V, self.WB, self.dt = veh.speed_mps, veh.wheelbase_m, drive.dt_s
        self.g_max, self.max_delta = veh.max_steer_rad, veh.max_steer_rate_rad_s * self.dt
        self.sig_v = veh.sigma_speed_mps if cfg.control_noise else 0.0
        self.sig_g = veh.sigma_steer_rad if cfg.control_noise else 0.0
        self.sen = sen = cfg.sensor
        P0 = np.diag([cfg.initial_std_m**2, cfg.initial_std_m**2,
                      math.radians(cfg.initial_std_deg) ** 2])
        self.loc = EkfLocaliser(
            landmarks, es, P0, sigma_speed_mps=max(veh.sigma_speed_mps, 1e-3),
            sigma_steer_rad=max(veh.sigma_steer_rad, 1e-3), sigma_range_m=sen.sigma_range_m,
            sigma_bearing_rad=sen.sigma_bearing_rad, wheelbase_m=self.WB,
            id_to_index=id_to_index, max_range_m=sen.max_range_m)
        self.tracker: RelativeLandmarks | None = None
        if cfg.relative_margins and self.pursuit is not None and self.pursuit.relative_margins:
            self.tracker = RelativeLandmarks(
                sigma_speed_mps=max(veh.sigma_speed_mps, 1e-3),
                sigma_steer_rad=max(veh.sigma_steer_rad, 1e-3), sigma_range_m=sen.sigma_range_m,
                sigma_bearing_rad=sen.sigma_bearing_rad, wheelbase_m=self.WB,
                max_distance_m=2.0 * sen.max_range_m)
        self.known_ids = set(id_to_index) if id_to_index is not None else None
        self.added_ids: set[int] = set()
        self.new_xy: list[FloatArray] = []
        self.new_cov: list[FloatArray] = []
        self.new_w: list[float] = []
        self.new_rows: dict[int, int] = {}
        self.current_map = landmarks
        if cfg.initial_scan:
            es = self._initial_scan(ts)
        self.cache: dict[str, object] = {}
        self.plans: list[FloatArray] = []
        self.t_plan = 0.0
        self.route: Route | None = None
        self.react: HeadingRule | None = None
        self.notes: list[str] = []
        self.degraded_plans = 0
        self.tol2 = drive.goal_tolerance_m**2
        self.prev_d2 = math.inf
        length0 = self._first_plan(es)
        self.budget = budget = drive.step_budget(
            max(length0, math.hypot(gl[0] - es[0], gl[1] - es[1])))
        self.true_p = np.empty((budget + 1, 3))
        self.est_p = np.empty((budget + 1, 3))
        self.true_p[0], self.est_p[0] = ts, es
        self.plan_i = np.full(budget + 1, -1, dtype=np.int64)
        self.plan_i[0] = len(self.plans) - 1
        self.pose_t = (float(ts[0]), float(ts[1]), float(ts[2]))
        self.steer = 0.0
        self.replans = self.failed_replans = self.retry_at = 0
        #: while the plan is degraded (relaxed margin, substitute goal), retry the full margin
        #: and the goal itself every this many control periods
        self.upgrade_every = max(1, round(3.0 / self.dt))
        self.upgrade_at = self.upgrade_every
        self.force_replan = self.upgrading = False
        self.reason = ""

    def _initial_scan(self, ts: FloatArray) -> FloatArray:
        """One scan standing at the start: the localiser's corrected start estimate; the
        landmarks it sees that the map lacks are obstacles of the first plan (else a start
        facing one would drive into it before the next scan)."""
        obs0 = observe_landmarks((float(ts[0]), float(ts[1]), float(ts[2])), self.world,
                                 self.sen, self.rng, noise=self.cfg.sensor_noise)
        self._take_in(obs0)
        return np.asarray(self.loc.pose, dtype=float).copy()

    def _first_plan(self, es: FloatArray) -> float:
        """The reactive rule, or the first plan from the start estimate; the length the step
        budget is based on."""
        gl = self.gl
        if self.reactive is not None:
            self.react = self.reactive.heading_rule(gl, tuple(es))
            self.planned0 = float("nan")
            return math.hypot(gl[0] - es[0], gl[1] - es[1])
        assert self.pursuit is not None
        t0 = time.perf_counter()
        self.route = plan_from(self.pursuit, self.current_map, es, self.goal_xy, self.loc.pose_cov,
                            self.cache, self.tracker, self.cfg.relax_margins)
        self.t_plan += time.perf_counter() - t0
        self.plans.append(self.route.waypoints)
        self._noted(self.route)
        self.planned0 = self.route.length_m
        return self.route.length_m

    def _noted(self, route: Route) -> None:
        """Keep the route's note (what was relaxed) for the outcome's reason."""
        if route.note and route.note not in self.notes:
            self.notes.append(route.note)
        self.degraded_plans += int(route.degraded)

    def at_substitute(self, k: int, est: FloatArray) -> bool:
        """At the nearest safe point of a goal inside a margin: one more try at the goal itself
        (the margins may have shrunk); True (the drive ends, not reached) when it is still
        inside one, or no replan is left."""
        r = self.route
        if r is None or not r.substitute or (
                (est[0] - r.goal[0]) ** 2 + (est[1] - r.goal[1]) ** 2 >= self.tol2):
            return False
        if self.replans < self.cfg.max_replans and self._replan_off_plan(k, est, True):
            r = self.route
            assert r is not None
            if not r.substitute or (
                    (est[0] - r.goal[0]) ** 2 + (est[1] - r.goal[1]) ** 2 >= self.tol2):
                return False
        if not self.reason:
            gap = math.hypot(r.goal[0] - self.gl[0], r.goal[1] - self.gl[1])
            self.reason = (f"stopped at the nearest safe point ({r.goal[0]:.1f}, "
                           f"{r.goal[1]:.1f}), {gap:.2f} m from the goal, which lies inside a "
                           "landmark's safety margin")
        return True

    def at_goal(self, est: FloatArray, final: bool = False) -> bool:
        """The estimate is within the goal tolerance (with ``stop_at_closest``, unless
        ``final``: and no longer closing in on the goal, or within a fifth of the tolerance, or
        on a plan to a substitute goal, or due for a replan; no replan is made off the plan or
        at its end within the tolerance)."""
        gl, r = self.gl, self.route
        d2 = (est[0] - gl[0]) ** 2 + (est[1] - gl[1]) ** 2
        closing, self.prev_d2 = d2 < self.prev_d2, d2
        if d2 >= self.tol2:
            return False
        drive_on = (closing and d2 >= 0.04 * self.tol2 and r is not None and not r.substitute
                    and not self.force_replan)
        return final or not self.cfg.stop_at_closest or not drive_on

    def guide(self, k: int, est: FloatArray) -> bool:
        """Step 1: the steering command from the estimate (the reactive rule, or pure pursuit
        after a replan when the estimate strayed, the plan ended or a landmark blocks it);
        False when a replan that finds no path ends the drive."""
        if self.react is not None:
            est_t = (float(est[0]), float(est[1]), float(est[2]))
            heading = self.react.heading(est_t, self.current_map.means)
            self.steer = steer_towards_heading(est_t, heading, self.steer, self.dt, self.g_max,
                                               self.veh.max_steer_rate_rad_s)
            return True
        cfg, route = self.cfg, self.route
        assert route is not None and self.pursuit is not None
        target = pursuit_target(route, est, cfg.lookahead_m)
        dev = float(np.hypot(*(route.waypoints[route.idx] - est[:2])))
        at_end = route.idx >= route.waypoints.shape[0] - 1
        if route.degraded and k >= self.upgrade_at and not self.force_replan:
            self.upgrade_at = k + self.upgrade_every
            self.force_replan = self.upgrading = True
        near = cfg.stop_at_closest and (est[0] - self.gl[0]) ** 2 + (
            est[1] - self.gl[1]) ** 2 < self.tol2
        if ((dev > cfg.replan_deviation_m or at_end or self.force_replan) and not near
                and self.replans < cfg.max_replans and k >= self.retry_at):
            upgrade = self.upgrading and not (dev > cfg.replan_deviation_m or at_end)
            if not self._replan_off_plan(k, est, at_end, upgrade):
                return False
            assert self.route is not None
            target = pursuit_target(self.route, est, cfg.lookahead_m)
        self.steer = pure_pursuit_steer(est, target, self.steer, self.WB, self.g_max,
                                        self.max_delta)
        return True

    def _lead(self, est: FloatArray) -> FloatArray | None:
        """The poses driven while the steering unwinds (``unwind_steering``), a replan's
        start; None when off."""
        if not self.cfg.unwind_steering:
            return None
        return unwind_steering((float(est[0]), float(est[1]), float(est[2])), self.steer,
                               self.veh, self.dt)

    def _keeps(self, old: Route, new: Route) -> bool:
        """An upgrade (the full margin or the goal itself retried while the plan is degraded)
        is taken only when it is less degraded and not much longer than the rest of the old
        plan (``UPGRADE_FACTOR``, ``UPGRADE_EXTRA_M``): a full-margin detour must not replace
        a relaxed plan almost driven (the robot circled the goal until its budget ran out)."""
        better = new.level < old.level or (old.substitute and not new.substitute)
        rest = float(old.s[-1] - old.s[old.idx])
        return not (better and new.length_m <= UPGRADE_FACTOR * rest + UPGRADE_EXTRA_M)

    def _replan_off_plan(self, k: int, est: FloatArray, at_end: bool,
                         upgrade: bool = False) -> bool:
        """Step 4 from step 1: replan from the estimate. A replan that finds no path keeps the
        old plan and is retried a second later, unless the goal is blocked, the old plan is
        used up or too many failed (then False: the drive ends). An ``upgrade`` that is not
        worth it (:meth:`_keeps`) keeps the old plan."""
        assert self.pursuit is not None
        cfg = self.cfg
        self.force_replan = self.upgrading = False
        old = self.route
        planner = self.pursuit
        budgeted = getattr(planner, "budgeted", None)
        if upgrade and cfg.upgrade_expansions and callable(budgeted):
            planner = budgeted(cfg.upgrade_expansions)
        t0 = time.perf_counter()
        try:
            self.route = plan_from(planner, self.current_map, est, self.goal_xy,
                                self.loc.pose_cov, self.cache, self.tracker,
                                self.cfg.relax_margins, body_goal=True, lead=self._lead(est))
            if upgrade and old is not None and cfg.worthwhile_upgrades and self._keeps(
                    old, self.route):
                self.t_plan += time.perf_counter() - t0
                self.route = old
                return True
        except UnreachableGoalError as exc:
            self.t_plan += time.perf_counter() - t0
            if upgrade and old is not None and planner is not self.pursuit:
                self.route = old  # a quick retry that did not finish: keep driving the plan
                return True
            self.failed_replans += 1
            if exc.kind == "goal_inside" or at_end or self.failed_replans > cfg.max_replans:
                self.reason = f"replan {self.replans + 1} found no path: {exc}"
                return False
            # keep following the old plan and try again a second later
            self.retry_at = k + max(1, round(1.0 / self.dt))
        else:
            self.t_plan += time.perf_counter() - t0
            self.plans.append(self.route.waypoints)
            self._noted(self.route)
            self.replans += 1
        return True

    def move(self) -> None:
        """Step 2: the true vehicle moves with the commanded controls plus control noise; the
        localiser (and the relative landmarks) predict with the commanded controls."""
        v_true = self.V + (float(self.rng.standard_normal()) * self.sig_v if self.sig_v else 0.0)
        g_true = self.steer + (float(self.rng.standard_normal()) * self.sig_g
                               if self.sig_g else 0.0)
        self.pose_t = predict_true(self.pose_t, v_true, g_true, self.WB, self.dt)
        self.loc.predict(self.V, self.steer, self.dt)
        if self.tracker is not None:
            self.tracker.predict(self.V, self.steer, self.dt)

    def _take_in(self, obs: LandmarkObservations) -> int:
        """A scan into the localiser, the map's new obstacles (landmarks it lacks) and the
        relative landmarks; returns how many obstacles were added."""
        loc = self.loc
        assoc = loc.update(obs.z, obs.ids)
        added = 0
        if self.cfg.new_obstacles:
            added = _new_obstacles(obs.ids, obs.z, obs.signatures, assoc.map_index, loc,
                                   self.known_ids, self.added_ids, self.new_xy, self.new_cov,
                                   self.new_w, self.sen, self.new_rows, len(self.landmarks))
            if added:
                self.current_map = _with_obstacles(self.landmarks, self.new_xy, self.new_cov,
                                                   self.new_w)
                loc.landmarks = self.current_map
                loc.refresh()
        if self.tracker is not None:
            rows = assoc.map_index.copy()
            for i in np.flatnonzero(rows < 0):
                rows[i] = self.new_rows.get(int(obs.ids[i]), -1)
            self.tracker.update(rows, obs.z)
        return added

    def observe(self) -> int:
        """Step 3: a scan of the true world updates the localiser and the relative landmarks;
        landmarks the map lacks become obstacles. Returns how many were added."""
        obs = observe_landmarks(self.pose_t, self.world, self.sen, self.rng,
                                noise=self.cfg.sensor_noise)
        added = self._take_in(obs)
        if self.tracker is not None and self.route is not None and self.pursuit is not None and (
                not self.force_replan or self.upgrading) and tracked_blocked(
                self.route.planner, self.route, self.current_map, self.loc, self.tracker):
            self.force_replan, self.upgrading = True, False
        return added

    def replan_around_new_obstacles(self, added: int) -> bool:
        """Step 4 after a scan: replan from the estimate when one of the ``added`` obstacles
        meets the rest of the plan; False when that replan finds no path (the drive ends)."""
        pursuit, route = self.pursuit, self.route
        if (route is None or pursuit is None or self.replans >= self.cfg.max_replans
                or not blocked_ahead(route.planner, route, self.current_map,
                                      len(self.current_map) - added, self.loc)):
            return True
        t0 = time.perf_counter()
        try:
            self.route = plan_from(pursuit, self.current_map, self.loc.pose, self.goal_xy,
                                self.loc.pose_cov, self.cache, self.tracker,
                                self.cfg.relax_margins, body_goal=True,
                                lead=self._lead(self.loc.pose))
        except UnreachableGoalError as exc:
            self.reason = f"replan {self.replans + 1} found no path: {exc}"
            self.t_plan += time.perf_counter() - t0
            return False
        self.t_plan += time.perf_counter() - t0
        self.plans.append(self.route.waypoints)
        self._noted(self.route)
        self.replans += 1
        return True

    def record(self, i: int) -> None:
        """The true pose and the estimate after control period ``i``."""
        self.true_p[i] = self.pose_t
        self.est_p[i] = self.loc.pose
        self.plan_i[i] = len(self.plans) - 1

    def result(self, n: int, reached: bool) -> ClosedLoopResult:
        """The drive's first ``n`` poses and its outcome."""
        tp, ep = self.true_p[:n].copy(), self.est_p[:n].copy()
        reason = self.reason
        if reached:
            reason = f"reached the goal (estimate within {self.drive.goal_tolerance_m:g} m)"
        elif not reason:
            reason = (f"did not reach the goal within {self.budget} control steps "
                      f"({self.budget * self.V * self.dt:.1f} m driven)")
        reason += f"; {self.replans} replan(s), {len(self.new_xy)} new obstacle(s)"
        if self.degraded_plans:
            reason += (f"; {self.degraded_plans} plan(s) with a relaxed margin or to a "
                       f"substitute goal ({' | '.join(self.notes[:3])})")
        elif self.notes:
            reason += f"; {' | '.join(self.notes[:3])}"
        return ClosedLoopResult(
            true_poses=tp, est_poses=ep,
            waypoints=self.route.waypoints if self.route is not None else np.zeros((0, 2)),
            plans=self.plans, reached=reached, reason=reason, replans=self.replans,
            planning_time_s=self.t_plan, planned_length_m=self.planned0,
            localisation_rmse_m=float(np.sqrt(np.mean(np.sum((tp[:, :2] - ep[:, :2]) ** 2,
                                                             axis=1)))),
            new_obstacles=len(self.new_xy), plan_index=self.plan_i[:n].copy())


def _new_obstacles(ids: NDArray[np.int64], z: FloatArray, sigs: FloatArray,
                   map_index: NDArray[np.int64], loc: EkfLocaliser, known_ids: set[int] | None,
                   added_ids: set[int], new_xy: list[FloatArray], new_cov: list[FloatArray],
                   new_w: list[float], sensor: SensorConfig, new_rows: dict[int, int],
                   first_row: int) -> int:
    """Append observed landmarks the map lacks; returns how many were added. Under known
    association ``new_rows`` gets each new sensor id's map row (``first_row`` + its index)."""
    before = len(new_xy)
    R = np.diag([max(sensor.sigma_range_m, 1e-3) ** 2, max(sensor.sigma_bearing_rad, 1e-4) ** 2])
    for i in np.flatnonzero(map_index < 0):
        lid = int(ids[i])
        if known_ids is not None:
            if lid in known_ids or lid in added_ids:
                continue
        xy = g(loc.pose, z[i])
        if known_ids is None and new_xy and np.min(np.hypot(*(np.asarray(new_xy) - xy).T)) < 2.0:
            continue
        # the inverse sensor model's covariance: the measurement's and the whole pose's (its
        # heading error moves a landmark at range r by r times it, sideways)
        Gz, Gx = G_z(loc.pose, z[i]), G_x(loc.pose, z[i])
        cov = Gz @ R @ Gz.T + Gx @ loc.pose_cov @ Gx.T
        added_ids.add(lid)
        if known_ids is not None:
            new_rows[lid] = first_row + len(new_xy)
        new_xy.append(xy)
        new_cov.append(0.5 * (cov + cov.T))
        new_w.append(max(float(sigs[i, 0]), 0.0))
    return len(new_xy) - before
