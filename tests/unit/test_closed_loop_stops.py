"""The closed loop's replans and stop rule: the unwound steering a replan starts from, and the
stop at the closest approach within the goal tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrslam.config import VehicleConfig
from mrslam.events import World
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning import ClosedLoopConfig, SafePlanner, drive_closed_loop
from mrslam.planning.drive import unwind_steering


def test_unwinding_the_steering_ends_straight_after_the_rate_limited_time() -> None:
    veh = VehicleConfig()
    dt = 0.025
    poses = unwind_steering((0.0, 0.0, 0.0), -0.2, veh, dt)
    steps = math.ceil(0.2 / (veh.max_steer_rate_rad_s * dt))
    assert poses.shape == (steps + 1, 3)
    assert np.allclose(poses[0], 0.0)
    step = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert np.allclose(step, veh.speed_mps * dt)  # one control period each
    turn = np.diff(poses[:, 2])
    assert np.all(turn[:-1] < 0.0) and turn[-1] == 0.0  # turning right until straight
    assert unwind_steering((1.0, 2.0, 0.5), 0.0, veh, dt).shape == (1, 3)  # straight: none


def _posts() -> tuple[LandmarkMap, World]:
    xy = np.array([[10.0, 8.0], [25.0, -8.0], [40.0, 8.0], [55.0, -8.0]])
    n = xy.shape[0]
    lm = LandmarkMap(ids=np.arange(n), means=xy, covs=np.broadcast_to(np.eye(2) * 0.01,
                                                                      (n, 2, 2)).copy(),
                     signatures=np.array([[0.5, 0.0]] * n), counts=np.ones(n, np.int64))
    return lm, World(ids=np.arange(n, dtype=np.int64), xy=xy, z=np.zeros(n),
                     width=np.full(n, 0.5))


@pytest.mark.parametrize("closest", [True, False])
def test_the_robot_stops_at_its_closest_approach_not_on_entering_the_tolerance(
        closest: bool) -> None:
    lm, world = _posts()
    start, goal = np.array([0.0, 0.0, 0.0]), np.array([60.0, 3.0])
    cfg = ClosedLoopConfig(control_noise=False, sensor_noise=False, initial_std_m=0.0,
                           initial_std_deg=0.0, stop_at_closest=closest)
    res = drive_closed_loop(SafePlanner(), lm, world, start, start, goal, cfg,
                            np.random.default_rng(0), {i: i for i in range(len(world))})
    assert res.reached, res.reason
    d = float(np.hypot(*(res.est_poses[-1, :2] - goal)))
    tol = cfg.drive.goal_tolerance_m
    if closest:
        # where the estimate stopped closing in (or a fifth of the tolerance away): the plan
        # ends within the safe planner's 0.6 m of the goal, and the robot drives to its end
        before = float(np.hypot(*(res.est_poses[-2, :2] - goal)))
        assert d <= 0.7 * tol and (d < 0.2 * tol or d >= before)
    else:
        assert 0.9 * tol < d < tol  # on entering the tolerance, one step in
