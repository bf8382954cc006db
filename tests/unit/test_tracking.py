"""Tracking the plan closed loop: pure pursuit past a plan's end, the plan that guided each
pose, and the noise-free tracking deviation on free-space goals (issue 25: <= 0.3 m worst)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrslam.config import SensorConfig, VehicleConfig
from mrslam.errors import InputError
from mrslam.experiments.tracking import noise_free, run_tracking_experiment, world_map
from mrslam.io.scenario import load_scenario
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning import SafePlanner, drive_closed_loop, evaluate_path
from mrslam.planning.base import max_deviation
from mrslam.planning.routing import Route, end_direction, extended, pursuit_target
from mrslam.sim.world import World

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _route(wp: np.ndarray) -> Route:
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
    return Route(wp, float(s[-1]), s, SafePlanner(), wp[-1].copy())


def test_past_the_end_the_target_goes_on_along_the_last_piece() -> None:
    """Before: past a plan's end the target was its last point, behind the robot, and the car
    turned at full lock off the plan; now the target lies ahead on the last piece's line."""
    wp = np.stack([np.linspace(0.0, 10.0, 11), np.zeros(11)], axis=1)
    r = _route(wp)
    r.idx = 10
    tx, ty = pursuit_target(r, np.array([10.5, 0.1, 0.0]), 2.0)
    assert ty == pytest.approx(0.0, abs=1e-12)
    assert tx == pytest.approx(12.5)  # the lookahead from the robot's place along the line
    # inside the plan the target is a plan point one lookahead further on
    r.idx = 0
    assert pursuit_target(r, np.array([3.0, 0.2, 0.0]), 2.0) == (5.0, 0.0)


@settings(max_examples=50, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(0.1, 50.0))
def test_the_extension_is_straight_along_the_last_piece(heading: float, length: float) -> None:
    u = np.array([math.cos(heading), math.sin(heading)])
    wp = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0] + 3.0 * u, [1.0, 1.0] + 3.0 * u])
    assert np.allclose(end_direction(wp), u)  # a repeated last point is skipped
    ext = extended(wp, length)
    assert np.allclose(ext[-1], wp[-1] + length * u)
    assert max_deviation(ext[-1:], wp) == pytest.approx(length, rel=1e-9)


def test_plan_index_says_which_plan_guided_each_pose() -> None:
    scn = load_scenario(CONFIGS / "two_robots.toml")
    world = scn.world
    cfg = noise_free(scn.config.vehicle, scn.config.sensor)
    res = drive_closed_loop(SafePlanner(), world_map(world), world, (0.0, -30.0, 0.0),
                            (0.0, -30.0, 0.0), np.array([60.0, -30.0]), cfg,
                            np.random.default_rng(0), {i: i for i in range(len(world.ids))})
    assert res.plan_index.shape == (res.true_poses.shape[0],)
    assert res.plan_index.min() >= 0 and res.plan_index.max() == len(res.plans) - 1
    assert np.all(np.diff(res.plan_index) >= 0)  # a plan, once replaced, guides no more
    assert res.tracking_deviation_m() <= 0.3


@pytest.mark.parametrize("config", ["two_robots.toml", "four_robots.toml"])
def test_noise_free_tracking_on_free_space_goals_stays_within_0_3_m(config: str) -> None:
    """Goals not picked: pairs uniform in the true free space (crowded parts included), the
    true landmarks as the map, no noise: every drive stays within 0.3 m of the plan guiding it,
    hits nothing and arrives (the 200-pair figures of each world: BENCHMARKS.md)."""
    scn = load_scenario(CONFIGS / config)
    exp = run_tracking_experiment(scn.world, scn.config.vehicle, scn.config.sensor, 12, seed=3,
                                  observe_every=scn.config.sim.observe_every, workers=1)
    s = exp.summary()
    assert s["driven"] >= 10
    assert s["max_tracking_deviation_m"] <= 0.3
    assert s["true_collisions"] == 0
    assert s["reached_rate"] == 1.0


def test_the_tracking_experiment_refuses_bad_input() -> None:
    w = World(ids=np.arange(1), xy=np.zeros((1, 2)), z=np.zeros(1), width=np.ones(1))
    with pytest.raises(InputError, match="pairs"):
        run_tracking_experiment(w, VehicleConfig(), SensorConfig(), 0)
    with pytest.raises(InputError, match="world: 1 landmark"):
        run_tracking_experiment(w, VehicleConfig(), SensorConfig(), 5)
    assert isinstance(world_map(w), LandmarkMap)


def _ring_with_a_gap() -> tuple[LandmarkMap, World]:
    """Landmarks on a 15 m ring about (60, 0), 2 m apart, but for a gap facing the start whose
    landmarks stand 1.45 m either side of the line: open under the relaxed margin only."""
    ang = np.arange(0.0, 2 * math.pi, 2.0 / 15.0)
    ang = ang[np.abs(np.angle(np.exp(1j * (ang - math.pi)))) > 0.2]
    xy = np.concatenate([np.stack([60 + 15 * np.cos(ang), 15 * np.sin(ang)], axis=1),
                         [[45.0, 1.45], [45.0, -1.45]]])
    n = xy.shape[0]
    w = World(ids=np.arange(n), xy=xy, z=np.zeros(n), width=np.ones(n))
    return world_map(w), w


@pytest.mark.parametrize("budget", [1, 20_000])
def test_an_upgrade_that_cannot_finish_quickly_keeps_the_degraded_plan(budget: int) -> None:
    """The goal inside a ring is reachable only through a gap the full margin closes: the plan
    is degraded (relaxed margin) and the full margin is retried every 3 s with a small search
    budget; a retry that cannot finish (budget 1: none can) keeps the plan being driven and the
    drive arrives (before: each failed retry counted as a failed replan, and more of them than
    ``max_replans``, here 3, ended the drive)."""
    lm, w = _ring_with_a_gap()
    cfg = noise_free(VehicleConfig(), SensorConfig()).model_copy(
        update={"upgrade_expansions": budget, "max_replans": 3})
    res = drive_closed_loop(SafePlanner(), lm, w, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                            np.array([60.0, 0.0]), cfg, np.random.default_rng(0),
                            {i: i for i in range(len(w.ids))})
    assert res.reached, res.reason
    assert "relaxed" in res.reason
    assert evaluate_path(res.true_poses, w.xy, w.width, 0.5).collisions == 0
