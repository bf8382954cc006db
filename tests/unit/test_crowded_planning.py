"""Planning in crowded space: the nearest safe point of a goal inside a margin, the escape from
a start inside a margin, relaxed replanning, and the experiment's exit codes and samplers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning import (
    ClosedLoopConfig,
    Discs,
    Path,
    SafePlanner,
    UnreachableGoalError,
    drive_closed_loop,
    evaluate_path,
)
from mrslam.planning.crowded import nearest_safe_point
from mrslam.sim.world import World


def _discs(centres: list[list[float]], radii: list[float]) -> Discs:
    return Discs(centres=np.asarray(centres, float), radii=np.asarray(radii, float),
                 ids=np.arange(len(radii), dtype=np.int64))


def test_nearest_safe_point_is_on_the_boundary_of_the_disc_it_leaves() -> None:
    d = _discs([[0.0, 0.0]], [3.0])
    q = nearest_safe_point(d, [1.0, 0.0])
    assert q is not None
    assert 3.0 < math.hypot(*q) <= 3.0 + 0.1 + 1e-9  # outside, to the 0.1 m step
    # the nearest way out of a disc is radial: the distance is r - |p|, to the step
    assert math.hypot(q[0] - 1.0, q[1]) == pytest.approx(2.0, abs=0.11)
    assert np.allclose(nearest_safe_point(d, [5.0, 0.0]), [5.0, 0.0])


def test_nearest_safe_point_leaves_every_overlapping_disc_or_says_none() -> None:
    d = _discs([[0.0, 0.0], [2.0, 0.0], [1.0, 2.0]], [2.0, 2.0, 1.5])
    p = np.array([1.0, 0.5])
    q = nearest_safe_point(d, p)
    assert q is not None
    gaps = np.hypot(*(d.centres - q).T) - d.radii
    assert gaps.min() > 0.0
    # no point at distance below |q - p| - step is free: a ring sample finer than the answer
    rho = float(np.hypot(*(q - p))) - 0.15
    a = np.linspace(0.0, 2.0 * math.pi, 2000)
    ring = p + rho * np.stack([np.cos(a), np.sin(a)], 1)
    g = np.hypot(ring[:, None, 0] - d.centres[:, 0], ring[:, None, 1] - d.centres[:, 1])
    assert np.all((g - d.radii).min(axis=1) <= 0.0)
    assert nearest_safe_point(_discs([[0.0, 0.0]], [50.0]), [0.0, 0.0], max_distance_m=5.0) is None


def _one_landmark(sd_m: float, width_m: float = 1.0) -> LandmarkMap:
    return LandmarkMap(ids=np.array([0]), means=np.array([[20.0, 0.0]]),
                       covs=np.array([np.eye(2) * sd_m**2]),
                       signatures=np.array([[width_m, 0.0]]), counts=np.array([1]))


def test_a_start_inside_the_margin_escapes_among_the_bodies_and_says_so() -> None:
    p = SafePlanner()
    lm = _one_landmark(1.0)
    ob = p.obstacles(lm)
    start = (20.0, -3.0, 0.0)  # 3 m from the centre: outside the body (1.5), inside the disc
    assert ob.body is not None and ob.bare is not None
    assert ob.body.radii[0] < 3.0 < ob.discs.radii[0]
    with pytest.raises(UnreachableGoalError):
        p.plan_among(ob.discs, start, (60.0, 0.0))  # no bodies: refused as before
    wp, length = p.plan_route(ob, start, (60.0, 0.0))
    assert "relaxed near the start" in p.note and "landmark id 0" in p.note
    d = np.hypot(*(wp - lm.means[0]).T)
    assert d.min() > ob.body.radii[0]  # never into the body
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
    late = s > float(p.note.split("first ")[1].split(" m")[0]) + 1e-9
    assert np.all(d[late] > ob.discs.radii[0] - 0.05)  # past the escape: the whole margin
    assert np.hypot(*(wp[-1] - [60.0, 0.0])) < 1.0 and length > 40.0
    # inside the grown body but outside the bare one: out among the bare bodies
    start2 = (20.0, -1.2, 0.0)
    assert ob.bare.radii[0] < 1.2 < ob.body.radii[0]
    wp2, _ = p.plan_route(ob, start2, (60.0, 0.0))
    assert "bare body" in p.note
    assert np.hypot(*(wp2 - lm.means[0]).T).min() > ob.bare.radii[0]
    # inside the bare body: nothing to escape among
    with pytest.raises(UnreachableGoalError) as exc:
        p.plan_route(ob, (20.0, -0.8, 0.0), (60.0, 0.0))
    assert exc.value.kind == "start_inside"


@pytest.mark.parametrize("x0", [20.0, 20.3, 20.6])
def test_a_start_within_the_tracking_margin_leaves_keeping_a_clearance(x0: float) -> None:
    """A start inside the grown body (robot + tracking margin) but outside the bare one: the
    way out keeps ``escape_clearance_m`` from the bare body (or the start's own distance, if
    less); heading into the landmark there is no such way, and the planner refuses, naming the
    landmark, rather than approach it to zero clearance."""
    p = SafePlanner()
    keep = p.config.escape_clearance_m
    lm = _one_landmark(1.0)
    ob = p.obstacles(lm)
    assert ob.bare is not None and ob.body is not None
    centre, bare_r = lm.means[0], float(ob.bare.radii[0])
    start = (x0, -1.2, 0.0)  # heading +x: passing below the landmark (tangent at x0 = 20)
    d0 = float(np.hypot(*(np.asarray(start[:2]) - centre)))
    assert bare_r + keep < d0 < ob.body.radii[0]
    wp, _ = p.plan_route(ob, start, (60.0, 0.0))
    assert "bare body" in p.note
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
    zone = s <= float(p.note.split("first ")[1].split(" m")[0])
    assert np.hypot(*(wp[zone] - centre).T).min() >= bare_r + keep - 1e-6
    # facing the landmark from within its tracking margin: refused, not driven closer
    facing = (20.0, -1.2, 0.5 * math.pi - 0.3)
    with pytest.raises(UnreachableGoalError, match=f"cannot turn away without coming within "
                       f"{keep:g} m of a landmark") as exc:
        p.plan_route(ob, facing, (60.0, 0.0))
    assert exc.value.kind == "not_drivable" and "landmark id 0" in str(exc.value)
    # nearer than the clearance already: it may leave, never coming closer than it is
    near = (20.0, -(bare_r + 0.5 * keep), 0.0)
    wp3, _ = p.plan_route(ob, near, (60.0, 0.0))
    s3 = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp3, axis=0).T))])
    z3 = s3 <= float(p.note.split("first ")[1].split(" m")[0])
    assert np.hypot(*(wp3[z3] - centre).T).min() >= bare_r + 0.5 * keep - 2e-2


def _world(lm: LandmarkMap) -> World:
    return World(ids=lm.ids.copy(), xy=lm.means.copy(), z=np.zeros(len(lm)),
                 width=lm.signatures[:, 0].copy())


def test_a_goal_inside_an_uncertain_margin_is_reached_with_relaxed_then_shrunk_margins() -> None:
    """The map puts a 3 m standard deviation on a landmark 5 m from a truly free goal: the
    collision-probability disc (8.7 m) swallows the goal. Without relaxing there is no path;
    relaxing, the robot plans, sees the landmark, and arrives without touching it."""
    lm = _one_landmark(3.0)
    world = _world(lm)
    goal = np.array([20.0, 5.0])
    start = np.array([-10.0, 5.0, 0.0])
    with pytest.raises(UnreachableGoalError) as exc:
        drive_closed_loop(SafePlanner(), lm, world, start, start, goal,
                          ClosedLoopConfig(relax_margins=False), np.random.default_rng(0),
                          {0: 0})
    assert exc.value.kind == "goal_inside"
    for seed in range(3):
        res = drive_closed_loop(SafePlanner(), lm, world, start, start, goal, ClosedLoopConfig(),
                                np.random.default_rng(seed), {0: 0})
        assert res.reached, res.reason
        assert "relaxed" in res.reason
        ev = evaluate_path(res.true_poses, world.xy, world.width, 0.5)
        assert ev.collisions == 0
        assert float(np.hypot(*(res.true_poses[-1, :2] - goal))) < 1.5


def test_a_goal_inside_even_the_loosest_margin_is_driven_to_its_nearest_safe_point() -> None:
    """A goal 0.15 m outside a landmark's true body + robot: inside every margin the planner
    has. The robot plans to the nearest safe point and says so; it hits nothing."""
    lm = _one_landmark(0.05)
    world = _world(lm)
    goal = np.array([20.0, 1.15])
    start = np.array([-10.0, 1.15, 0.0])
    res = drive_closed_loop(SafePlanner(), lm, world, start, start, goal, ClosedLoopConfig(),
                            np.random.default_rng(1), {0: 0})
    assert "nearest safe point" in res.reason
    ev = evaluate_path(res.true_poses, world.xy, world.width, 0.5)
    assert ev.collisions == 0
    final = res.est_poses[-1, :2]
    # it ends at the safe point (not the goal itself, which it may not enter)
    assert np.hypot(*(final - lm.means[0])) > 1.0


def test_a_goal_a_newly_seen_landmark_covers_is_driven_to_its_nearest_safe_point() -> None:
    """The goal was free on the map the drive began with; on the way the robot sees a landmark
    the map lacks whose body (grown by the robot) covers the goal. The replan goes to the
    nearest safe point and says the goal is no longer reachable as given, instead of ending
    the drive where it stands."""
    mapped = LandmarkMap(ids=np.array([0, 1, 2]), means=np.array([[0.0, 12.0], [25.0, 12.0],
                                                                 [45.0, -12.0]]),
                         covs=np.array([np.eye(2) * 0.05**2] * 3),
                         signatures=np.array([[0.5, 0.0]] * 3), counts=np.array([1, 1, 1]))
    world = World(ids=np.array([0, 1, 2, 3]), xy=np.array([[0.0, 12.0], [25.0, 12.0],
                                                            [45.0, -12.0], [30.0, 0.0]]),
                  z=np.zeros(4), width=np.array([0.5, 0.5, 0.5, 1.0]))
    goal = np.array([30.0, 0.9])  # 0.9 m from the unmapped trunk: inside its body + robot (1.0)
    start = np.array([-10.0, 0.9, 0.0])
    cfg = ClosedLoopConfig(control_noise=False, sensor_noise=False)
    res = drive_closed_loop(SafePlanner(), mapped, world, start, start, goal, cfg,
                            np.random.default_rng(0), {0: 0, 1: 1, 2: 2})
    assert res.new_obstacles >= 1
    assert "no longer reachable" in res.reason or "inside a mapped landmark's body" in res.reason
    assert evaluate_path(res.true_poses, world.xy, world.width, 0.5).collisions == 0
    final = res.true_poses[-1, :2]
    assert np.hypot(*(final - world.xy[3])) >= 1.0 - 1e-6  # outside the trunk + robot
    assert np.hypot(*(final - goal)) < 1.5  # at the goal's nearest safe point


def _path(reached: bool) -> Path:
    wp = np.array([[0.0, 0.0], [1.0, 0.0]])
    return Path(waypoints=wp, driven=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), length_m=1.0,
                planned_length_m=1.0, clearance_m=1.0, reached=reached, planning_time_s=0.0,
                max_deviation_m=0.0, planner="safe", reason="")


def test_plan_exit_codes_mean_reached_no_path_and_not_arrived() -> None:
    from mrslam.experiments.planning import (
        EXIT_NO_PATH,
        EXIT_NOT_REACHED,
        PlanOutcome,
        PlanReport,
    )

    def report(*outs: PlanOutcome) -> PlanReport:
        return PlanReport(folder=None, robot_id=0, start=np.zeros(3),  # type: ignore[arg-type]
                          goal=(1.0, 0.0), outcomes={f"p{i}": o for i, o in enumerate(outs)},
                          k_sigma=3.0, robot_radius_m=0.5)

    ok, late = PlanOutcome("safe", _path(True), None), PlanOutcome("safe", _path(False), None)
    none = PlanOutcome("safe", None, "no path", error_kind="enclosed")
    assert report(ok, ok).exit_code == 0
    assert report(ok, late).exit_code == EXIT_NOT_REACHED == 3
    assert report(late, none).exit_code == EXIT_NO_PATH == 2


def test_clothoid_pieces_change_curvature_continuously_by_at_most_one_step() -> None:
    from mrslam.planning import SafeConfig, menger_curvature

    lm = LandmarkMap(ids=np.arange(3), means=np.array([[15.0, 1.5], [30.0, -1.5], [45.0, 1.5]]),
                     covs=np.broadcast_to(np.eye(2) * 0.01, (3, 2, 2)).copy(),
                     signatures=np.array([[1.0, 0.0]] * 3), counts=np.ones(3, np.int64))
    cfg = SafeConfig(continuous_curvature=True)
    p = SafePlanner(cfg)
    arc = p.plan_among(p.discs(lm), (0.0, 0.0, 0.0), (60.0, 0.0), p.body_discs(lm))
    r = cfg.planning_radius_m
    k_step = 2.0 / r / (cfg.curvatures - 1)
    assert np.all(np.abs(np.diff(np.concatenate([[0.0], arc.curvatures]))) <= k_step + 1e-9)
    # the sampled path never turns tighter than the planning radius (to sampling error)
    assert menger_curvature(arc.waypoints).max() <= 1.0 / r * 1.05
    # headings continuous along the samples
    assert np.abs(np.diff(arc.headings_rad)).max() < cfg.step_m / cfg.samples / r * 1.05
    assert np.hypot(*(arc.waypoints[-1] - [60.0, 0.0])) < cfg.goal_tolerance_m + 1e-9


def test_noise_free_tracking_of_the_safe_plan_stays_within_0_3_m() -> None:
    """A slalom among five landmarks 12 m apart, 0.5 m either side of the line: the vehicle
    (steering-rate limited), tracking the plan with pure pursuit and no noise, stays within
    0.3 m of it (with the former 4 m lookahead it strayed 0.46 m)."""
    from mrslam.planning.base import max_deviation

    xs = 20.0 + 12.0 * np.arange(5)
    xy = np.stack([xs, 0.5 * np.array([1.0, -1.0, 1.0, -1.0, 1.0])], axis=1)
    n = xy.shape[0]
    lm = LandmarkMap(ids=np.arange(n), means=xy, covs=np.broadcast_to(np.eye(2) * 0.01,
                                                                      (n, 2, 2)).copy(),
                     signatures=np.array([[1.0, 0.0]] * n), counts=np.ones(n, np.int64))
    world = _world(lm)
    start = np.array([0.0, 0.0, 0.0])
    cfg = ClosedLoopConfig(control_noise=False, sensor_noise=False, initial_std_m=0.0,
                           initial_std_deg=0.0)
    res = drive_closed_loop(SafePlanner(), lm, world, start, start, np.array([88.0, 0.0]), cfg,
                            np.random.default_rng(0), {i: i for i in range(n)})
    assert res.reached, res.reason
    dev = max(max_deviation(res.true_poses[i:i + 1], min(
        res.plans, key=lambda p: float(np.hypot(*(p - res.true_poses[i, :2]).T).min())))
        for i in range(res.true_poses.shape[0]))
    assert dev <= 0.3
    assert evaluate_path(res.true_poses, world.xy, world.width, 0.5).collisions == 0
