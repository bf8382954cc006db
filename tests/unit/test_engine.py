"""The mission engine: its clock, the unicycle robot's motion between instants, encounters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mrslam.errors import DataError
from mrslam.events import (
    EventLog,
    Odometry,
    Scan,
    Sighting,
    sorted_events,
)
from mrslam.geometry import compose
from mrslam.io.mrclam import OdometrySegments
from mrslam.io.scenario import load_scenario
from mrslam.motion import UnicycleModel
from mrslam.motion.unicycle import unicycle_increment
from mrslam.team.engine import (
    MapArrival,
    MotionRobot,
    arrival_schedule,
    find_encounters,
    run_engine,
)
from mrslam.team.intake import mission_log


class _Recorder:
    """An estimator double that records what the robot asks of it."""

    def __init__(self) -> None:
        self.motion: list[tuple[np.ndarray, np.ndarray]] = []
        self.updates: list[np.ndarray] = []
        self.n_resamples = 0

    def predict_increment(self, delta, cov) -> None:
        self.motion.append((np.asarray(delta), np.asarray(cov)))

    def update(self, z, signatures, ids) -> None:
        self.updates.append(np.asarray(ids).copy())

    def pose_estimate(self):
        return np.zeros(3), np.eye(3)


def _scan(t: float, robot: int, ids: list[int]) -> Scan:
    k = len(ids)
    return Scan(t, robot, np.asarray(ids, dtype=np.int64), np.ones((k, 2)), np.zeros((k, 2)))


def _odometry(robot: int, table: np.ndarray, hold: float) -> list[Odometry]:
    seg = OdometrySegments.from_odometry(table, hold)
    return [Odometry(float(t), robot, float(v), float(w), float(e - t), "unicycle")
            for t, e, v, w in zip(seg.start_s, seg.end_s, seg.v_mps, seg.w_radps, strict=True)]


def test_unicycle_robot_applies_the_clipped_motion_between_its_instants() -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.02, 300)) + 10.0
    t[150:] += 2.0  # a gap longer than the hold: the robot stands still
    table = np.column_stack([t, rng.uniform(0, 0.3, t.size), rng.uniform(-0.5, 0.5, t.size)])
    instants = np.sort(rng.uniform(t[0], t[-1], 25))
    events = _odometry(1, table, hold=0.5) + [_scan(float(s), 1, []) for s in instants]
    stream = EventLog(dt_s=None, robot_ids=(1,), events=sorted_events(events), source="test")
    est = _Recorder()
    Q = np.diag([0.01, 0.02])
    robot = MotionRobot(est, float(t[0]), {"unicycle": (UnicycleModel(), Q)})  # type: ignore[arg-type]
    run_engine(stream, {1: robot}, [], lambda a: None)
    assert robot.times == instants.tolist()
    # each instant gets exactly the motion of the segments between it and the previous one,
    # composed by the motion model with its covariance
    seg = OdometrySegments.from_odometry(table, 0.5)
    prev = float(t[0])
    calls = iter(est.motion)
    dr = np.zeros(3)
    for s in instants:
        v, w, dt = seg.steps(prev, float(s))
        if dt.size:
            delta, cov = next(calls)
            want, want_cov = unicycle_increment(v, w, dt, Q)
            np.testing.assert_allclose(delta, want, rtol=0, atol=1e-12)
            np.testing.assert_allclose(cov, want_cov, rtol=0, atol=1e-15)
            dr = compose(dr, want)
        prev = float(s)
    assert next(calls, None) is None
    # dead reckoning is recorded at every instant; the whole motion is the same however split
    np.testing.assert_allclose(robot.odo[-1], dr, atol=1e-12)
    whole = unicycle_increment(*seg.steps(t[0], instants[-1]), np.zeros((2, 2)))[0]
    np.testing.assert_allclose(robot.odo[-1], whole, atol=1e-9)


def test_motion_robot_composes_each_model_s_run_in_time_order() -> None:
    # a robot whose odometry switches model: each run of one model's samples is one increment
    from mrslam.motion import BicycleModel

    est = _Recorder()
    bike = BicycleModel(wheelbase_m=2.0)
    Qb, Qu = np.diag([0.04, 0.001]), np.diag([0.01, 0.02])
    events = [Odometry(0.0, 1, 1.0, 0.1, 0.5, "bicycle"), Odometry(0.5, 1, 1.0, 0.1, 0.5,
                                                                     "bicycle"),
              Odometry(1.0, 1, 0.5, 0.3, 1.0, "unicycle"), _scan(2.0, 1, [])]
    stream = EventLog(dt_s=None, robot_ids=(1,), events=sorted_events(events), source="test")
    robot = MotionRobot(est, 0.0, {"bicycle": (bike, Qb),  # type: ignore[arg-type]
                                   "unicycle": (UnicycleModel(), Qu)})
    run_engine(stream, {1: robot}, [], lambda a: None)
    assert len(est.motion) == 2
    b = bike.increment(np.array([1.0, 1.0]), np.array([0.1, 0.1]), np.array([0.5, 0.5]), Qb)
    u = unicycle_increment(0.5, 0.3, 1.0, Qu)
    np.testing.assert_allclose(est.motion[0][0], b[0], atol=1e-12)
    np.testing.assert_allclose(est.motion[1][1], u[1], atol=1e-15)
    np.testing.assert_allclose(robot.odo[-1], compose(b[0], u[0]), atol=1e-12)
    with pytest.raises(DataError, match="ackermann control for a robot with motion model"):
        robot.odometry(Odometry(3.0, 1, 0.1, 0.0, 0.1, "ackermann"))


def test_unicycle_robot_ignores_scans_before_its_start_and_thins_landmarks() -> None:
    est = _Recorder()
    events = [Odometry(1.0, 1, 0.1, 0.0, 5.0, "unicycle"), _scan(0.5, 1, [6]),
              _scan(1.0, 1, [7]), _scan(1.2, 1, [6, 7]), _scan(1.6, 1, [6, 8]),
              _scan(2.1, 1, [7])]
    stream = EventLog(dt_s=None, robot_ids=(1,), events=sorted_events(events), source="test")
    robot = MotionRobot(est, 1.0, {"unicycle": (UnicycleModel(), np.zeros((2, 2)))},  # type: ignore[arg-type]
                        landmark_interval_s=1.0)
    run_engine(stream, {1: robot}, [], lambda a: None)
    # 0.5 s: before the start (not an instant) but it counts for the thinning of landmark 6
    assert robot.times == [1.0, 1.2, 1.6, 2.1]
    assert [u.tolist() for u in est.updates] == [[7], [6, 8], [7]]
    assert robot.n_scans == 3
    with pytest.raises(DataError, match="bicycle control for a robot with motion model"):
        robot.odometry(Odometry(3.0, 1, 0.1, 0.0, 0.1))


def test_the_clock_orders_instants_arrivals_and_controls() -> None:
    calls: list[tuple[str, float, int]] = []

    class Robot:
        steps_per_control = False

        def __init__(self, rid: int) -> None:
            self.rid = rid

        def odometry(self, ev: Odometry) -> None:
            calls.append(("odometry", ev.t_s, self.rid))

        def instant(self, t_s: float, scan: Scan | None) -> None:
            calls.append(("instant", t_s, self.rid))

    events = [Odometry(1.0, 1, 0, 0, 1.0, "unicycle"), _scan(1.0, 1, []),
              Sighting(1.0, 2, 1, 1.0, 0.0), Odometry(2.0, 2, 0, 0, 1.0, "unicycle"),
              _scan(3.0, 3, [])]  # robot 3 is not run
    stream = EventLog(dt_s=None, robot_ids=(1, 2, 3), events=sorted_events(events))
    arrivals = [MapArrival(0.5, 2), MapArrival(1.0, 2), MapArrival(1.5, 2), MapArrival(9.0, 2)]
    run_engine(stream, {1: Robot(1), 2: Robot(2)}, arrivals,
               lambda a: calls.append(("arrival", a.time_s, a.follower_id)))
    assert calls == [("arrival", 0.5, 2), ("instant", 1.0, 1), ("instant", 1.0, 2),
                     ("arrival", 1.0, 2), ("odometry", 1.0, 1), ("arrival", 1.5, 2),
                     ("odometry", 2.0, 2), ("arrival", 9.0, 2)]
    with pytest.raises(DataError, match="two scans"):
        run_engine(EventLog(None, (1,), (_scan(1.0, 1, []), _scan(1.0, 1, [6]))),
                   {1: Robot(1)}, [], lambda a: None)


def test_encounters_pair_mutual_sightings_within_the_window_after_a_gap() -> None:
    s = [Sighting(10.0, 1, 2, 5.0, 0.1), Sighting(10.4, 2, 1, 5.1, -0.1),
         Sighting(10.9, 2, 1, 5.2, -0.2),  # farther from 10.0 than 10.4
         Sighting(20.0, 1, 2, 4.0, 0.0), Sighting(20.5, 2, 1, 4.0, 0.0),  # same encounter
         Sighting(60.0, 1, 2, 3.0, 0.0), Sighting(60.3, 2, 1, 3.0, 0.0),  # after the gap
         Sighting(70.0, 1, 3, 2.0, 0.0),  # one-sided: robot 3 never saw the leader
         Sighting(80.0, 1, 4, 2.0, 0.0), Sighting(82.0, 4, 1, 2.0, 0.0)]  # outside the window
    enc = find_encounters(s, 1, window_s=1.0, gap_s=30.0)
    assert [(e.follower_id, e.time_s) for e in enc] == [(2, 10.4), (2, 60.3)]
    assert enc[0].t_leader_s == 10.0 and enc[0].t_follower_s == 10.4
    assert enc[0].z_leader_follower == (5.0, 0.1) and enc[0].z_follower_leader == (5.1, -0.1)
    # window 0: only sightings at the same time pair up
    assert find_encounters(s, 1, window_s=0.0, gap_s=30.0) == []
    sched = arrival_schedule(enc, {2: (0.0, 65.0)}, 30.0)
    assert [(a.time_s, a.encounter is not None) for a in sched] == [
        (10.4, True), (30.0, False), (60.0, False), (60.3, True)]


def test_the_simulated_mission_refuses_a_variable_rate_stream() -> None:
    scenario = load_scenario(Path(__file__).resolve().parents[2] / "configs" / "two_robots.toml")
    stream = EventLog(dt_s=None, robot_ids=tuple(scenario.robot_ids),
                      events=(Odometry(0.0, scenario.robot_ids[0], 0.1, 0.0, 0.01, "unicycle"),),
                      world=scenario.world)
    with pytest.raises(DataError, match="variable-rate stream"):
        mission_log(scenario, stream)
