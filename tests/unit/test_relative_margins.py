"""Margins relative to the robot: landmarks tracked from the robot's own sensor and odometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrslam.config import SensorConfig
from mrslam.errors import InputError
from mrslam.events import World
from mrslam.geometry import transform_points
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.motion.bicycle import predict_true
from mrslam.planning import (
    ClosedLoopConfig,
    RelativeEstimates,
    RelativeLandmarks,
    SafePlanner,
    UnreachableGoalError,
    chance_discs,
    drive_closed_loop,
    evaluate_path,
    select_relative,
    z_for_probability,
)
from mrslam.sim.sensors import observe_landmarks

DEG = math.pi / 180.0
SENSOR = SensorConfig(fov_deg=360.0)


def _tracker(sigma_speed: float = 0.3, sigma_steer: float = 3.0 * DEG, sigma_range: float = 0.1,
             sigma_bearing: float = DEG) -> RelativeLandmarks:
    return RelativeLandmarks(sigma_speed_mps=sigma_speed, sigma_steer_rad=sigma_steer,
                             sigma_range_m=sigma_range, sigma_bearing_rad=sigma_bearing,
                             wheelbase_m=4.0, max_distance_m=200.0)


def _world(seed: int, n: int = 12) -> World:
    xy = np.random.default_rng(seed).uniform(-25.0, 25.0, (n, 2))
    return World(ids=np.arange(n, dtype=np.int64), xy=xy, z=np.zeros(n), width=np.ones(n))


def test_noise_free_tracking_follows_the_landmarks_through_the_motion() -> None:
    world = _world(1)
    tr = _tracker()
    pose = (0.0, 0.0, 0.4)
    sensor = SensorConfig(fov_deg=360.0, max_range_m=100.0)
    rng = np.random.default_rng(0)
    obs = observe_landmarks(pose, world, sensor, rng, noise=False)
    tr.update(obs.ids, obs.z)
    for k in range(120):  # a curve, observed only at the start
        steer = 0.3 * math.sin(0.05 * k)
        pose = predict_true(pose, 3.0, steer, 4.0, 0.025)
        tr.predict(3.0, steer, 0.025)
    est = tr.in_map_frame(np.asarray(pose))
    assert np.allclose(est.means, world.xy[est.rows], atol=1e-9)
    # odometry only: the relative covariance grew from the sensor's alone
    assert np.all(np.linalg.eigvalsh(est.covs)[:, 0] > 0.0)


def test_relative_estimates_are_consistent_with_their_covariances() -> None:
    """Mean NEES over many landmarks and runs (2 dof) inside a 99.9% band."""
    nees = []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        world = _world(seed)
        tr = _tracker()
        true = (0.0, 0.0, 0.0)
        for k in range(160):
            steer = 0.2 * math.sin(0.03 * k + seed)
            v = 3.0 + 0.3 * float(rng.standard_normal())
            g = steer + 3.0 * DEG * float(rng.standard_normal())
            true = predict_true(true, v, g, 4.0, 0.025)
            tr.predict(3.0, steer, 0.025)
            if k % 40 == 39:
                obs = observe_landmarks(true, world, SENSOR, rng)
                tr.update(obs.ids, obs.z)
        # expressed through the true pose, the estimate is the true landmark position
        est = tr.in_map_frame(np.asarray(true))
        err = est.means - world.xy[est.rows]
        nees.extend(np.einsum("ki,kij,kj->k", err, np.linalg.inv(est.covs), err))
    mean = float(np.mean(nees))
    n = len(nees)
    # chi-square(2 n) / n bounds at 99.9%, normal approximation
    assert 2.0 - 3.3 * 2.0 / math.sqrt(n) < mean < 2.0 + 3.3 * 2.0 / math.sqrt(n)


def test_select_relative_uses_the_tighter_estimate_without_the_robot_covariance() -> None:
    lm = LandmarkMap(ids=np.array([4, 5, 6]), means=np.array([[0.0, 0.0], [5.0, 0.0],
                                                              [10.0, 0.0]]),
                     covs=np.array([np.eye(2) * 4.0, np.eye(2) * 0.01, np.eye(2) * 4.0]),
                     signatures=np.array([[1.0, 0.0]] * 3), counts=np.ones(3, np.int64))
    robot = np.eye(2) * 0.04
    rel = RelativeEstimates(rows=np.array([0, 1]), means=np.array([[0.5, 0.0], [5.5, 0.0]]),
                            covs=np.array([np.eye(2) * 0.09, np.eye(2) * 0.09]))
    centres, covs, used = select_relative(lm, robot, rel)
    assert used.tolist() == [True, False, False]
    assert np.allclose(centres[0], [0.5, 0.0]) and np.allclose(covs[0], np.eye(2) * 0.09)
    assert np.allclose(centres[1:], lm.means[1:]) and np.allclose(covs[1], np.eye(2) * 0.05)
    z = z_for_probability(0.01)
    d = chance_discs(lm, 0.5, 0.01, robot, 0.5, rel)
    assert d.radii == pytest.approx([1.5 + z * 0.3, 1.5 + z * math.sqrt(0.05),
                                     1.5 + z * math.sqrt(4.04)])
    with pytest.raises(InputError, match="rows"):
        select_relative(lm, robot, RelativeEstimates(rows=np.array([3]), means=np.zeros((1, 2)),
                                                     covs=np.eye(2)[None]))


def test_relative_margins_open_a_corridor_the_common_mode_error_closes() -> None:
    """A map that is the truth rigidly moved, with honest 2 m covariances for that common-mode
    error: the absolute margins close a 10 m wide corridor; margins relative to the localised
    robot open it, and the robot drives through without touching a true landmark."""
    xs = np.arange(0.0, 25.0, 4.0)
    xy = np.concatenate([np.stack([xs, np.full_like(xs, y)], 1) for y in (-5.0, 5.0)])
    n = xy.shape[0]
    world = World(ids=np.arange(n, dtype=np.int64), xy=xy, z=np.zeros(n), width=np.full(n, 0.5))
    T = np.array([1.5, -1.0, 2.0 * DEG])  # map frame <- true frame
    lm = LandmarkMap(ids=world.ids.copy(), means=transform_points(T, xy),
                     covs=np.broadcast_to(np.eye(2) * 4.0, (n, 2, 2)).copy(),
                     signatures=world.signatures, counts=np.ones(n, np.int64))
    true_start = np.array([-5.0, 0.0, 0.0])
    est_start = np.array([*transform_points(T, true_start[:2]), T[2]])
    goal = transform_points(T, np.array([40.0, 0.0]))
    assoc = {i: i for i in range(n)}
    planner = SafePlanner()
    with pytest.raises(UnreachableGoalError):
        drive_closed_loop(planner, lm, world, true_start, est_start, goal,
                          ClosedLoopConfig(relative_margins=False, relax_margins=False),
                          np.random.default_rng(2), assoc)
    for seed in range(3):
        res = drive_closed_loop(planner, lm, world, true_start, est_start, goal,
                                ClosedLoopConfig(), np.random.default_rng(seed), assoc)
        assert res.reached, res.reason
        ev = evaluate_path(res.true_poses, world.xy, world.width, 0.5)
        assert ev.collisions == 0 and ev.min_clearance_m > 0.5


def test_a_goal_only_within_the_margin_is_told_apart_from_one_inside_the_body() -> None:
    lm = LandmarkMap(ids=np.array([9]), means=np.array([[20.0, 0.0]]),
                     covs=np.array([np.eye(2) * 1.0]), signatures=np.array([[1.0, 0.0]]),
                     counts=np.array([1]))
    p = SafePlanner()
    discs, body = p.discs(lm), p.body_discs(lm)
    assert body.radii[0] == pytest.approx(1.5) and discs.radii[0] > 3.5
    with pytest.raises(UnreachableGoalError, match="collision-probability margin") as exc:
        p.plan_among(discs, (0.0, 0.0, 0.0), (23.0, 0.0), body)
    assert exc.value.kind == "goal_inside" and "landmark id 9" in str(exc.value)
    with pytest.raises(UnreachableGoalError) as exc:
        p.plan_among(discs, (0.0, 0.0, 0.0), (21.0, 0.0), body)
    assert exc.value.kind == "goal_inside" and "margin" not in str(exc.value)


def test_the_increment_matches_the_localisers_prediction() -> None:
    """The scalar increment equals the EKF prediction (same model) started at zero."""
    from mrslam.planning import EkfLocaliser

    lm = LandmarkMap(ids=np.array([0]), means=np.zeros((1, 2)), covs=np.eye(2)[None],
                     signatures=np.array([[1.0, 0.0]]), counts=np.array([1]))
    loc = EkfLocaliser(lm, np.zeros(3), np.zeros((3, 3)), sigma_speed_mps=0.3,
                       sigma_steer_rad=3.0 * DEG, sigma_range_m=0.1, sigma_bearing_rad=DEG,
                       wheelbase_m=4.0)
    tr = _tracker()
    for k in range(50):
        steer = 0.4 * math.sin(0.2 * k)
        loc.predict(3.0, steer, 0.025)
        tr.predict(3.0, steer, 0.025)
    inc, C = tr.increment()
    assert np.allclose(inc[:2], loc.pose[:2]) and inc[2] == pytest.approx(loc.pose[2])
    assert np.allclose(C, loc.pose_cov, rtol=1e-10, atol=1e-15)
