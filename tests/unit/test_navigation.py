"""Closed-loop navigation, the curvature-aware safe planner and chance-constrained margins."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrslam.config import SensorConfig
from mrslam.errors import InputError
from mrslam.events import World
from mrslam.geometry import transform_covariances, transform_points
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning import (
    ClosedLoopConfig,
    DriveConfig,
    EkfLocaliser,
    SafeConfig,
    SafePlanner,
    UnreachableGoalError,
    chance_discs,
    drive_closed_loop,
    evaluate_path,
    get_planner,
    menger_curvature,
    min_turning_radius,
    truth_map,
    z_for_probability,
)
from mrslam.planning.discs import polyline_clearance
from mrslam.sim.sensors import observe_landmarks

DEG = math.pi / 180.0


# --- a corridor whose map is rigidly rotated --------------------------------------------------
def corridor_world(length_m: float = 130.0, half_width_m: float = 5.0) -> World:
    xs = np.arange(0.0, length_m, 4.0)
    xy = np.concatenate([np.stack([xs, np.full_like(xs, y)], 1)
                         for y in (-half_width_m, half_width_m)])
    n = xy.shape[0]
    return World(ids=np.arange(n, dtype=np.int64), xy=xy, z=np.zeros(n), width=np.full(n, 0.5))


def rotated_map(world: World, angle_rad: float, std_m: float = 0.05) -> LandmarkMap:
    """The true landmarks seen in a frame rotated by ``angle_rad`` about the origin."""
    T = np.array([0.0, 0.0, angle_rad])
    n = len(world)
    return LandmarkMap(
        ids=world.ids.copy(), means=transform_points(T, world.xy),
        covs=transform_covariances(T, np.broadcast_to(np.eye(2) * std_m**2, (n, 2, 2)).copy()),
        signatures=world.signatures, counts=np.ones(n, np.int64))


@pytest.mark.parametrize("planner_name", ["safe", "tangent"])
def test_rotated_map_open_loop_collides_closed_loop_does_not(planner_name: str) -> None:
    world = corridor_world()
    angle = 3.0 * DEG
    lm = rotated_map(world, angle)
    planner = get_planner(planner_name)
    start_map = (0.0, 0.0, angle)  # the true start (0, 0, 0) in the map's frame
    goal_map = transform_points(np.array([0.0, 0.0, angle]), np.array([[120.0, 0.0]]))[0]
    # open loop: the plan is driven in the map's frame, the truth is not rotated
    open_path = planner.plan(lm, start_map, (float(goal_map[0]), float(goal_map[1])))
    assert open_path.reached
    ev_open = evaluate_path(open_path, world.xy, world.width, 0.5)
    assert ev_open.collisions > 0
    # closed loop: the robot localises on the (rotated) map while driving in the truth
    res = drive_closed_loop(planner, lm, world, (0.0, 0.0, 0.0), start_map, goal_map,
                            ClosedLoopConfig(), np.random.default_rng(3),
                            {i: i for i in range(len(world))})
    assert res.reached
    ev = evaluate_path(res.true_poses, world.xy, world.width, 0.5)
    assert ev.collisions == 0 and ev.min_clearance_m > 0.5
    # the estimate lives in the map's frame: moved back, it follows the true poses
    back = transform_points(np.array([0.0, 0.0, -angle]), res.est_poses[:, :2])
    assert np.max(np.hypot(*(back - res.true_poses[:, :2]).T)) < 1.0
    # the truth ends near the goal's true position (120, 0)
    assert math.hypot(res.true_poses[-1, 0] - 120.0, res.true_poses[-1, 1]) < 2.0


def test_closed_loop_reactive_paper_planner_runs_on_the_estimate() -> None:
    world = corridor_world(60.0)
    lm = rotated_map(world, 0.0)
    res = drive_closed_loop(get_planner("paper"), lm, world, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                            (50.0, 0.0), ClosedLoopConfig(), np.random.default_rng(0),
                            {i: i for i in range(len(world))})
    assert res.reached and res.waypoints.shape == (0, 2)
    assert res.localisation_rmse_m < 0.5


def test_closed_loop_drives_by_the_declared_guidance_not_the_class() -> None:
    """A planner is driven by what it declares (``guidance``): one that declares none, or a
    pursuit without a geometric plan, is refused with the reason."""
    world = corridor_world(20.0)
    lm = rotated_map(world, 0.0)

    class NoGuidance:
        name = "straight"

        def plan(self, map, start, goal):  # pragma: no cover - never called
            raise AssertionError

    class PursuitWithoutPlan(NoGuidance):
        guidance = "pursuit"

    for planner in (NoGuidance(), PursuitWithoutPlan()):
        with pytest.raises(InputError, match="planner 'straight' has no closed-loop guidance"):
            drive_closed_loop(planner, lm, world, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),  # type: ignore[arg-type]
                              (10.0, 0.0), ClosedLoopConfig(), np.random.default_rng(0))


def test_planners_for_builds_every_registered_planner_with_the_missions_settings() -> None:
    from mrslam.config import VehicleConfig
    from mrslam.experiments.planning import PLANNERS, planners_for
    from mrslam.planning import available_planners

    assert PLANNERS == available_planners() == ("paper", "tangent", "safe")
    veh = VehicleConfig(speed_mps=2.0, radius_m=0.7)
    got = planners_for(veh, list(PLANNERS), k_sigma=2.0, collision_probability=0.05)
    assert list(got) == list(PLANNERS)
    for name, planner in got.items():
        assert planner.name == name
        assert planner.config.drive == DriveConfig(vehicle=veh)  # type: ignore[attr-defined]
    assert got["tangent"].config.k_sigma == 2.0  # type: ignore[attr-defined]
    assert got["safe"].config.collision_probability == 0.05  # type: ignore[attr-defined]
    with pytest.raises(InputError, match="unknown planner 'rrt'; use paper, tangent, safe"):
        planners_for(veh, ["rrt"])


def test_unmapped_landmark_on_the_way_is_added_and_avoided() -> None:
    world = corridor_world(80.0)
    # a landmark in the middle of the corridor that the map does not have
    xy = np.concatenate([world.xy, [[50.0, 0.0]]])
    n = xy.shape[0]
    full = World(ids=np.arange(n, dtype=np.int64), xy=xy, z=np.zeros(n),
                 width=np.concatenate([world.width, [1.0]]))
    lm = rotated_map(world, 0.0)
    res = drive_closed_loop(SafePlanner(), lm, full, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                            (75.0, 0.0), ClosedLoopConfig(), np.random.default_rng(1),
                            {i: i for i in range(len(world))})
    assert res.new_obstacles == 1 and res.replans >= 1
    ev = evaluate_path(res.true_poses, full.xy, full.width, 0.5)
    assert ev.collisions == 0


def test_a_new_obstacles_covariance_carries_the_whole_pose_error() -> None:
    """Where a landmark the map lacks is put: the estimate's position AND heading error move it
    (at 25 m a 0.02 rad heading error is 0.5 m sideways). The obstacle's covariance matches the
    spread of the inverse sensor model over poses drawn from the estimate's covariance."""
    from mrslam.planning.closed_loop import _new_obstacles
    from mrslam.slam.models import g

    pose = np.array([3.0, -1.0, 0.4])
    P = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.002], [0.0, 0.002, 0.02**2]])
    lm = truth_map(np.array([[100.0, 100.0]]), np.ones(1))
    loc = EkfLocaliser(lm, pose, P, sigma_speed_mps=0.1, sigma_steer_rad=0.01,
                       sigma_range_m=0.1, sigma_bearing_rad=DEG, wheelbase_m=4.0)
    sensor = SensorConfig(sigma_range_m=1e-3, sigma_bearing_deg=0.005)
    z = np.array([[25.0, 0.3]])
    new_xy: list = []
    new_cov: list = []
    added = _new_obstacles(np.array([7]), z, np.ones((1, 2)), np.array([-1]), loc, None, set(),
                           new_xy, new_cov, [], sensor, {}, 1)
    assert added == 1
    draws = np.random.default_rng(0).multivariate_normal(pose, P, 20_000)
    pts = g(draws, np.broadcast_to(z, (draws.shape[0], 2)))
    emp = np.cov(pts.T)
    assert np.allclose(new_cov[0], emp, rtol=0.05, atol=2e-3)
    # sideways of the line of sight the heading error dominates: about 25 m x 0.02 rad
    a = pose[2] + z[0, 1]
    side = np.array([-math.sin(a), math.cos(a)])
    assert side @ new_cov[0] @ side > (25.0 * 0.02) ** 2


# --- the EKF localiser -------------------------------------------------------------------------
@pytest.mark.parametrize("known", [True, False])
def test_localiser_converges_from_an_offset_guess(known: bool) -> None:
    rng = np.random.default_rng(5)
    xy = rng.uniform(-30.0, 30.0, (60, 2))
    world = World(ids=np.arange(60, dtype=np.int64), xy=xy, z=np.zeros(60), width=np.ones(60))
    lm = truth_map(xy, np.ones(60))
    true_pose = (1.0, -2.0, 0.3)
    sensor = SensorConfig(fov_deg=360.0)
    loc = EkfLocaliser(lm, np.array([1.8, -1.4, 0.33]), np.diag([1.0, 1.0, 0.01]),
                       sigma_speed_mps=0.3, sigma_steer_rad=0.05, sigma_range_m=0.1,
                       sigma_bearing_rad=DEG, wheelbase_m=4.0,
                       id_to_index={i: i for i in range(60)} if known else None)
    for _ in range(5):
        obs = observe_landmarks(true_pose, world, sensor, rng)
        assoc = loc.update(obs.z, obs.ids)
        assert assoc.used > 10
        ok = assoc.map_index >= 0
        assert np.array_equal(assoc.map_index[ok], obs.ids[ok])  # nearest neighbour: no mistakes
    err = loc.pose - np.asarray(true_pose)
    assert math.hypot(err[0], err[1]) < 0.1 and abs(err[2]) < 0.01
    # the error is consistent with the covariance (NEES below the 99.9% chi-square bound, 3 dof)
    assert err @ np.linalg.solve(loc.pose_cov, err) < 16.3


# --- the curvature-aware planner --------------------------------------------------------------
def random_map(n: int, seed: int, spacing_m: float = 9.0) -> tuple[LandmarkMap, float]:
    rng = np.random.default_rng(seed)
    side = spacing_m * math.sqrt(n)
    lm = truth_map(rng.uniform(0.0, side, (n, 2)), rng.uniform(0.2, 2.0, n))
    return lm, side


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("factor", [1.0, 1.5])
def test_safe_paths_never_turn_tighter_than_the_turning_radius(seed: int, factor: float) -> None:
    lm, side = random_map(60, seed)
    planner = SafePlanner(SafeConfig(turning_radius_factor=factor))
    discs = planner.discs(lm)
    start, goal = np.array([2.0, 2.0]), np.array([side - 2.0, side - 2.0])
    keep = ((np.hypot(*(discs.centres - start).T) > discs.radii + 1.0)
            & (np.hypot(*(discs.centres - goal).T) > discs.radii + 1.0))
    lm = lm.subset(keep)
    discs = planner.discs(lm)
    arc = planner.plan_among(discs, (2.0, 2.0, 0.25 * math.pi), goal)
    r_min = min_turning_radius(DriveConfig().vehicle)
    assert r_min == pytest.approx(4.0 / math.sin(30.0 * DEG))
    assert r_min >= 4.0 / math.tan(30.0 * DEG)
    assert np.all(np.abs(arc.curvatures) <= 1.0 / (factor * r_min) + 1e-12)
    # measured on the samples: the circle through any three consecutive points
    assert menger_curvature(arc.waypoints).max() <= 1.0 / (factor * r_min) * (1 + 1e-6)
    # heading continuous and the samples outside every disc
    step = np.diff(arc.waypoints, axis=0)
    chord = np.arctan2(step[:, 1], step[:, 0])
    mid = arc.headings_rad[:-1] + 0.5 * np.angle(np.exp(1j * np.diff(arc.headings_rad)))
    assert np.max(np.abs(np.angle(np.exp(1j * (chord - mid))))) < 1e-6
    assert polyline_clearance(arc.waypoints, discs)[0] >= -0.02
    assert np.hypot(*(arc.waypoints[-1] - goal)) <= planner.config.goal_tolerance_m


def test_safe_planner_reports_unreachable_goals() -> None:
    lm = truth_map(np.array([[20.0, 0.0]]), np.array([1.0]))
    with pytest.raises(UnreachableGoalError, match="inside the safety disc") as info:
        SafePlanner().plan(lm, (0.0, 0.0, 0.0), (20.3, 0.0))
    assert info.value.kind == "goal_inside" and info.value.landmark_ids == (0,)
    a = np.linspace(0.0, 2 * math.pi, 16, endpoint=False)
    ring = truth_map(np.stack([40 + 8 * np.cos(a), 8 * np.sin(a)], 1), np.full(16, 2.0))
    with pytest.raises(UnreachableGoalError, match="enclosed") as info:
        SafePlanner().plan(ring, (0.0, 0.0, 0.0), (40.0, 0.0))
    assert info.value.kind == "enclosed"
    # a goal beside the start, inside the turning circles: reachable only by a long loop; with a
    # tiny search budget the planner says so instead of returning a path
    with pytest.raises(UnreachableGoalError, match="can drive") as info:
        SafePlanner(SafeConfig(max_expansions=5)).plan(LandmarkMap.empty(), (0.0, 0.0, 0.0),
                                                      (0.0, 3.0))
    assert info.value.kind == "not_drivable"


def test_safe_planner_drives_its_plan_closely_open_loop() -> None:
    lm, side = random_map(40, 7)
    planner = SafePlanner()
    discs = planner.discs(lm)
    keep = ((np.hypot(*(discs.centres - [2.0, 2.0]).T) > discs.radii + 1.0)
            & (np.hypot(*(discs.centres - [side - 2, side - 2]).T) > discs.radii + 1.0))
    lm = lm.subset(keep)
    path = planner.plan(lm, (2.0, 2.0, 0.25 * math.pi), (side - 2.0, side - 2.0))
    assert path.reached and path.planner == "safe"
    assert path.max_deviation_m < planner.config.tracking_margin_m
    assert path.clearance_m > 0.0


# --- chance-constrained margins ----------------------------------------------------------------
def test_chance_margin_bounds_the_collision_probability() -> None:
    rng = np.random.default_rng(0)
    cov_l = np.array([[0.5, 0.2], [0.2, 0.3]])
    cov_r = np.diag([0.1, 0.2])
    lm = LandmarkMap(ids=np.array([0]), means=np.zeros((1, 2)), covs=cov_l[None],
                     signatures=np.array([[1.0, 0.0]]), counts=np.array([1]))
    p = 0.02
    d = chance_discs(lm, 0.5, p, cov_r)
    z = z_for_probability(p)
    assert z == pytest.approx(2.0537, abs=1e-3)
    lam = np.linalg.eigvalsh(cov_l + cov_r)[-1]
    assert d.radii[0] == pytest.approx(1.0 + z * math.sqrt(lam))
    # Monte Carlo: a robot on the boundary, in every direction, collides with probability <= p
    n = 200_000
    rel = rng.multivariate_normal(np.zeros(2), cov_l + cov_r, n)
    for ang in np.linspace(0.0, math.pi, 7):
        q = d.radii[0] * np.array([math.cos(ang), math.sin(ang)])
        hit = np.mean(np.hypot(*(rel - q).T) < 1.0)
        assert hit <= p
    with pytest.raises(InputError, match="collision probability"):
        chance_discs(lm, 0.5, 0.7)


def test_localiser_predict_matches_the_vehicle_model_and_its_jacobians() -> None:
    from mrslam.motion.bicycle import F_u, F_x, f

    lm = truth_map(np.zeros((1, 2)), np.ones(1))
    pose, P = np.array([1.0, 2.0, 3.1]), np.diag([0.1, 0.2, 0.01])
    loc = EkfLocaliser(lm, pose, P, sigma_speed_mps=0.3, sigma_steer_rad=0.05, sigma_range_m=0.1,
                       sigma_bearing_rad=DEG, wheelbase_m=4.0)
    loc.predict(3.0, 0.2, 0.5)
    Fx, Fu = F_x(pose, 3.0, 0.2, 0.5), F_u(pose, 3.0, 0.2, 4.0, 0.5)
    Q = np.diag([0.3**2, 0.05**2])
    assert np.allclose(loc.pose, f(pose, 3.0, 0.2, 4.0, 0.5))
    assert np.allclose(loc.pose_cov, Fx @ P @ Fx.T + Fu @ Q @ Fu.T)


def test_initial_scan_corrects_the_start_estimate_before_the_first_plan() -> None:
    world = corridor_world()
    lm = rotated_map(world, 0.0)
    truth = (0.0, 0.0, 0.0)
    wrong = (0.6, -0.6, 0.0)  # the start estimate 0.85 m off
    assoc = {i: i for i in range(len(world))}
    runs = {}
    for scan in (True, False):
        cfg = ClosedLoopConfig(initial_scan=scan, initial_std_m=1.0)
        runs[scan] = drive_closed_loop(get_planner("safe"), lm, world, truth, wrong, (60.0, 0.0),
                                       cfg, np.random.default_rng(5), assoc)
    err = {k: float(np.hypot(*(r.est_poses[0, :2] - r.true_poses[0, :2])))
           for k, r in runs.items()}
    assert err[False] == pytest.approx(math.hypot(0.6, 0.6))
    assert err[True] < 0.3
    # the first plan starts from the corrected estimate
    assert np.allclose(runs[True].plans[0][0], runs[True].est_poses[0, :2])


def test_escape_discs_keep_the_tracking_and_robot_chance_margins() -> None:
    lm = LandmarkMap(ids=np.array([7]), means=np.array([[3.0, 4.0]]),
                     covs=np.array([np.eye(2) * 0.25]), signatures=np.array([[1.0, 0.0]]),
                     counts=np.array([1]))
    p = SafePlanner(SafeConfig(collision_probability=0.01, tracking_margin_m=0.5))
    robot = p.config.robot_radius
    assert p.body_discs(lm).radii == pytest.approx([0.5 + robot + 0.5])
    cov = np.diag([0.04, 0.01])
    assert p.body_discs(lm, cov).radii == pytest.approx(
        [0.5 + robot + 0.5 + z_for_probability(0.01) * 0.2])
    # the safety discs also carry the landmark's own uncertainty: the escape discs lie inside
    assert np.all(p.body_discs(lm, cov).radii < p.discs(lm, cov).radii)


def _one_tree_world(ahead_m: float, lateral_m: float = 0.0) -> tuple[World, LandmarkMap]:
    """The corridor's landmarks, all mapped, plus one 1.2 m tree the map lacks ``ahead_m`` in
    front of the start (0, 0, 0)."""
    corridor = corridor_world()
    n = len(corridor)
    world = World(ids=np.arange(n + 1, dtype=np.int64),
                  xy=np.vstack([corridor.xy, [ahead_m, lateral_m]]), z=np.zeros(n + 1),
                  width=np.append(corridor.width, 1.2))
    return world, rotated_map(corridor, 0.0)


def test_a_start_facing_an_unmapped_tree_refuses_instead_of_driving_into_it() -> None:
    # the tree's surface 0.7 m ahead: a forward-only car cannot turn away; the initial scan sees
    # it, so the first plan knows it and answers no path (before: the car drove the plan made
    # without it and hit it before its next scan)
    world, lm = _one_tree_world(1.3)
    assoc = {i: i for i in range(len(lm))}
    with pytest.raises(UnreachableGoalError, match="cannot turn away") as info:
        drive_closed_loop(get_planner("safe"), lm, world, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                          (60.0, 0.0), ClosedLoopConfig(), np.random.default_rng(1), assoc)
    assert info.value.kind == "not_drivable"


def test_the_first_plan_keeps_clear_of_an_unmapped_tree_the_initial_scan_saw() -> None:
    world, lm = _one_tree_world(15.0, 0.5)
    assoc = {i: i for i in range(len(lm))}
    for scan in (True, False):
        res = drive_closed_loop(get_planner("safe"), lm, world, (0.0, 0.0, 0.0),
                                (0.0, 0.0, 0.0), (60.0, 0.0),
                                ClosedLoopConfig(initial_scan=scan),
                                np.random.default_rng(1), assoc)
        gap = float(np.min(np.hypot(*(res.plans[0] - world.xy[-1]).T))) - 0.6
        # with the scan the first plan passes the tree's body (grown by the robot) with room;
        # without it the first plan runs straight through it
        assert (gap > 0.5) if scan else (gap < 0.0), (scan, gap)
        ev = evaluate_path(res.true_poses, world.xy, world.width,
                           DriveConfig().vehicle.radius_m)
        assert ev.collisions == 0
