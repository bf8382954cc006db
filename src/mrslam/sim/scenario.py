"""Scenarios: a world, robots with routes, and the simulated sensor logs of a whole run.

The truth is simulated in the world frame. Each robot's filter runs in the robot's own frame (its
true start pose is that frame's origin); the log keeps the true start poses so that every pair of
frames has a known true transform ``T_i_j`` for evaluation.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.arrays import FloatArray
from mrslam.config import RobotConfig, ScenarioConfig
from mrslam.errors import InputError
from mrslam.geometry import between, compose, inverse, transform_points
from mrslam.motion.bicycle import predict_true
from mrslam.sim.sensors import LandmarkObservations, observe_landmarks, observe_robot
from mrslam.sim.vehicle import WaypointFollower
from mrslam.sim.world import World, generate_landmarks, world_from_arrays


def rng_for(seed: int, purpose: str, index: int = 0) -> np.random.Generator:
    """An independent generator for one purpose (``"world"``, ``"sim"``, ``"filter"``, ...).

    Streams are derived from the scenario seed with a stable hash of the purpose, so adding a
    robot or a purpose never changes the draws of another.
    """
    key = zlib.crc32(purpose.encode())
    return np.random.default_rng(np.random.SeedSequence([int(seed), key, int(index)]))


@dataclass(frozen=True, eq=False)
class Scenario:
    """A resolved scenario: config, true world and each robot's route ``(W, 2)`` [m]."""

    config: ScenarioConfig
    world: World
    routes: dict[int, FloatArray]

    @property
    def robot_ids(self) -> list[int]:
        return [r.id for r in self.config.robots]

    def robot(self, robot_id: int) -> RobotConfig:
        for r in self.config.robots:
            if r.id == robot_id:
                return r
        raise InputError(f"no robot with id {robot_id} in scenario '{self.config.name}'")


def build_scenario(config: ScenarioConfig, landmark_table: ArrayLike | None = None,
                   routes: dict[int, ArrayLike] | None = None) -> Scenario:
    """Resolve a scenario: generate or adopt the landmarks and collect the routes.

    Args:
        config: the validated scenario.
        landmark_table: ``(N, 2..4)`` columns x, y[, z[, width]] when the world comes from a
            file; missing signature columns are drawn from ``config.world.signature``.
        routes: ``robot_id -> (W, 2)`` routes read from files (robots with ``route_csv``).
    """
    routes = dict(routes or {})
    resolved: dict[int, FloatArray] = {}
    for r in config.robots:
        if r.waypoints_m is not None:
            wp = np.asarray(r.waypoints_m, dtype=float).reshape(-1, 2)
        elif r.id in routes:
            wp = np.asarray(routes[r.id], dtype=float).reshape(-1, 2)
        else:
            raise InputError(f"robot {r.id}: route '{r.route_csv}' was not loaded")
        if wp.shape[0] == 0:
            raise InputError(f"robot {r.id}: the route is empty")
        resolved[r.id] = wp
    rng = rng_for(config.seed, "world")
    sig = config.world.signature
    if config.world.generator is not None:
        first = resolved[config.robots[0].id]
        pts = generate_landmarks(config.world.generator, rng, default_path=first)
        world = world_from_arrays(pts, rng, sig)
    else:
        if landmark_table is None:
            raise InputError("the scenario names a landmark file but no landmarks were given")
        t = np.asarray(landmark_table, dtype=float)
        if t.ndim != 2 or t.shape[1] < 2:
            raise InputError(f"landmark table must have columns x, y[, z, width]; got {t.shape}")
        world = world_from_arrays(t[:, :2], rng, sig,
                                  z=t[:, 2] if t.shape[1] > 2 else None,
                                  width=t[:, 3] if t.shape[1] > 3 else None)
    return Scenario(config=config, world=world, routes=resolved)


@dataclass(frozen=True, eq=False)
class RobotLog:
    """Everything one robot experienced, in a form any filter can replay.

    Attributes:
        robot_id: the robot.
        start_pose_world: ``(3,)`` true start pose, i.e. ``T_world_robot``.
        dt_s: control period.
        true_pose_world: ``(T + 1, 3)`` true poses after each control step (row 0: the start).
        controls: ``(T, 2)`` controls sent to the filter (speed [m/s], steering [rad]), with
            control noise.
        controls_true: ``(T, 2)`` the controls the vehicle executed.
        obs_steps: ``(S,)`` control steps (1-based, so pose row ``obs_steps[i]``) after which a
            scan was taken.
        scans: the ``S`` scans.
    """

    robot_id: int
    start_pose_world: FloatArray
    dt_s: float
    true_pose_world: FloatArray
    controls: FloatArray
    controls_true: FloatArray
    obs_steps: NDArray[np.int64]
    scans: tuple[LandmarkObservations, ...]

    @property
    def n_steps(self) -> int:
        return int(self.controls.shape[0])

    @property
    def true_pose_local(self) -> FloatArray:
        """``(T + 1, 3)`` true poses in the robot's own frame (start at the origin)."""
        return compose(inverse(self.start_pose_world), self.true_pose_world)


@dataclass(frozen=True)
class InterRobotObservation:
    """Both robots' measurements of each other at one scan time.

    ``z_ij`` is robot ``i``'s (range [m], bearing [rad]) of robot ``j``; ``z_ji`` the reverse.
    """

    step: int
    robot_i: int
    robot_j: int
    z_ij: FloatArray
    z_ji: FloatArray


@dataclass(frozen=True, eq=False)
class SimulationLog:
    """The logs of every robot of a scenario and their mutual observations."""

    scenario: Scenario
    robots: dict[int, RobotLog]
    inter_robot: tuple[InterRobotObservation, ...] = field(default=())

    def T_true(self, robot_a: int, robot_b: int) -> FloatArray:
        """True ``T_a_b`` mapping robot ``b``'s frame into robot ``a``'s."""
        return between(self.robots[robot_a].start_pose_world,
                       self.robots[robot_b].start_pose_world)

    def landmarks_in_frame(self, robot_id: int) -> FloatArray:
        """True landmark positions ``(N, 2)`` in robot ``robot_id``'s frame."""
        T_r_w = inverse(self.robots[robot_id].start_pose_world)
        return transform_points(T_r_w, self.scenario.world.xy)


def simulate_robot(scenario: Scenario, robot_id: int) -> RobotLog:
    """Drive one robot along its route (Bailey's ``fastslam2_sim`` main loop) and log it."""
    cfg = scenario.config
    rc = scenario.robot(robot_id)
    veh = cfg.vehicle_for(rc)
    sen = cfg.sensor_for(rc)
    dt = cfg.sim.dt_control_s
    rng = rng_for(cfg.seed, "sim", robot_id)
    follower = WaypointFollower(
        waypoints_m=scenario.routes[robot_id],
        at_waypoint_m=cfg.sim.at_waypoint_m,
        max_steer_rad=veh.max_steer_rad,
        max_steer_rate_rad_s=veh.max_steer_rate_rad_s,
        loops=cfg.loops_for(rc),
    )
    pose = rc.start_pose
    poses = [pose]
    ctrl_true: list[tuple[float, float]] = []
    obs_steps: list[int] = []
    scans: list[LandmarkObservations] = []
    V = veh.speed_mps
    # Bailey's follower circles forever around a waypoint inside its turning circle: give up
    # with a clear error once the robot has driven far more than the waypoint needs
    turn_radius_m = veh.wheelbase_m / math.sin(veh.max_steer_rad)
    leg_start, leg_index = 0, follower.index
    leg_budget_m = _leg_budget(pose, follower, turn_radius_m)
    t = 0
    while t < cfg.sim.max_steps:
        G = follower.step(pose, dt)
        if follower.done:
            break
        if follower.index != leg_index:
            leg_start, leg_index = t, follower.index
            leg_budget_m = _leg_budget(pose, follower, turn_radius_m)
        elif (t - leg_start) * V * dt > leg_budget_m:
            wx, wy = follower.waypoints_m[follower.index]
            raise InputError(
                f"robot {robot_id}: cannot reach waypoint {follower.index} at ({wx:.1f}, {wy:.1f})"
                f" m; it keeps circling (minimum turning radius {turn_radius_m:.1f} m, waypoint "
                f"radius {cfg.sim.at_waypoint_m} m). Move the waypoint, the start pose or raise "
                "sim.at_waypoint_m")
        pose = predict_true(pose, V, G, veh.wheelbase_m, dt)
        poses.append(pose)
        ctrl_true.append((V, G))
        t += 1
        if t % cfg.sim.observe_every == 0:
            obs_steps.append(t)
            scans.append(observe_landmarks(pose, scenario.world, sen, rng))
    if not follower.done and t >= cfg.sim.max_steps and not cfg.sim.end_at_max_steps:
        raise InputError(
            f"robot {robot_id}: its route is not done after sim.max_steps = "
            f"{cfg.sim.max_steps} control steps ({cfg.sim.max_steps * dt:g} s at "
            f"{V:g} m/s); shorten the route, raise the speed or sim.max_steps (or set "
            "sim.end_at_max_steps = true to end the run there)")
    ct = np.asarray(ctrl_true, dtype=float).reshape(-1, 2)
    noise = rng.standard_normal(ct.shape) * [veh.sigma_speed_mps, veh.sigma_steer_rad]
    return RobotLog(
        robot_id=robot_id,
        start_pose_world=np.asarray(rc.start_pose, dtype=float),
        dt_s=dt,
        true_pose_world=np.asarray(poses, dtype=float),
        controls=ct + noise,
        controls_true=ct,
        obs_steps=np.asarray(obs_steps, dtype=np.int64),
        scans=tuple(scans),
    )


def _leg_budget(pose: tuple[float, float, float], follower: WaypointFollower,
                turn_radius_m: float) -> float:
    """Distance [m] within which a reachable waypoint is reached: the straight line plus two
    full turning circles, twice over."""
    wx, wy = follower.waypoints_m[max(follower.index, 0)]
    return 2.0 * (math.hypot(wx - pose[0], wy - pose[1]) + 4.0 * math.pi * turn_radius_m) + 10.0


def simulate(scenario: Scenario) -> SimulationLog:
    """Simulate every robot and the inter-robot observations at common scan times.

    A robot that has finished its route stays where it stopped and can still be observed.
    """
    logs = {rid: simulate_robot(scenario, rid) for rid in scenario.robot_ids}
    cfg = scenario.config
    rng = rng_for(cfg.seed, "inter_robot")
    ids = sorted(logs)
    T_max = max(log.n_steps for log in logs.values())
    every = cfg.sim.observe_every
    events: list[InterRobotObservation] = []
    for step in range(every, T_max + 1, every):
        poses = {r: logs[r].true_pose_world[min(step, logs[r].n_steps)] for r in ids}
        for a_i, i in enumerate(ids):
            for j in ids[a_i + 1:]:
                z_ij = observe_robot(poses[i], poses[j], cfg.inter_robot, rng)
                z_ji = observe_robot(poses[j], poses[i], cfg.inter_robot, rng)
                if z_ij is not None and z_ji is not None:
                    events.append(InterRobotObservation(step, i, j, z_ij, z_ji))
    return SimulationLog(scenario=scenario, robots=logs, inter_robot=tuple(events))
