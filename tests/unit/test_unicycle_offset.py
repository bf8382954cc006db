"""A unicycle robot's sensor ahead of / beside its reference point (issue 28 item 4): the model's
pose is the sensor's, its increment and Jacobians exact for that point, zero offset today's model
bit for bit; the offset set in the mission file; a log whose sensor is offset mapped far better
with the offset than without."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from synthetic_logs import write_two_robot_log

from mrslam.config import RealDataConfig
from mrslam.errors import InputError, MrSlamError
from mrslam.events import TruePose
from mrslam.experiments.mrclam import run_events
from mrslam.io.csvlog import read_log
from mrslam.io.scenario import load_mission_file
from mrslam.motion import UnicycleModel, motion_model
from mrslam.motion.unicycle import unicycle_f, unicycle_F_u, unicycle_F_x, unicycle_increment
from mrslam.scoring import score
from mrslam.scoring.truth import sensor_poses
from mrslam.team.event_mission import motion_models

Q = np.diag([0.05**2, 0.1**2])
A, B = 0.3, -0.12  # the sensor 0.3 m ahead, 0.12 m to the right


def _controls(K: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``K`` controls with turns in place, reversing and straight runs among them."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(-0.3, 0.9, K)
    w = rng.uniform(-1.5, 1.5, K)
    v[::5] = 0.0  # turning in place: the reference point stands, the sensor does not
    w[2::7] = 0.0  # straight: w = 0 exactly (the series branch of sin(a)/a)
    return v, w, rng.uniform(0.01, 0.12, K)


def _euler_sensor(v: np.ndarray, w: np.ndarray, dt: np.ndarray, a: float, b: float,
                  substeps: int) -> np.ndarray:
    """The sensor's pose after the controls by many small Euler steps of its own velocity:
    ``(v - w b, w a)`` in the body frame (the reference point's ``v`` plus ``w x (a, b)``)."""
    x = np.zeros(3)
    for vi, wi, ti in zip(v, w, dt, strict=True):
        h = ti / substeps
        for _ in range(substeps):
            c, s = math.cos(x[2]), math.sin(x[2])
            bx, by = vi - wi * b, wi * a
            x = x + h * np.array([c * bx - s * by, s * bx + c * by, wi])
    return x


def test_the_increment_is_the_sensor_points_motion() -> None:
    m = UnicycleModel(sensor_ahead_m=A, sensor_left_m=B)
    v, w, dt = _controls(12)
    delta, _ = m.increment(v, w, dt, Q)
    ref = _euler_sensor(v, w, dt, A, B, 2000)
    np.testing.assert_allclose(delta[:2], ref[:2], atol=2e-5)
    assert abs(math.remainder(delta[2] - ref[2], 2 * math.pi)) < 1e-12
    # the same controls without the offset end elsewhere: the test can tell the two apart
    plain, _ = unicycle_increment(v, w, dt, Q)
    assert np.hypot(*(plain[:2] - ref[:2])) > 0.01  # 0.015 m: 700 times the tolerance
    # one step of f from any pose is that pose composed with the one-step increment
    pose = np.array([1.0, -2.0, 2.5])
    one, _ = m.increment(v[:1], w[:1], dt[:1], Q)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    np.testing.assert_allclose(m.f(pose, v[0], w[0], dt[0])[:2],
                               pose[:2] + [c * one[0] - s * one[1], s * one[0] + c * one[1]],
                               atol=1e-14)


@pytest.mark.parametrize("K", [1, 7, 40])  # the scalar, short-scalar and vectorised paths
def test_the_covariance_is_that_of_K_ekf_predictions_of_the_sensor(K: int) -> None:
    m = UnicycleModel(sensor_ahead_m=A, sensor_left_m=B)
    v, w, dt = _controls(K, seed=K)
    delta, cov = m.increment(v, w, dt, Q)
    x, P = np.zeros(3), np.zeros((3, 3))
    for vi, wi, ti in zip(v, w, dt, strict=True):
        Fx, Fu = m.F_x(x, vi, wi, ti), m.F_u(x, vi, wi, ti)
        x = m.f(x, vi, wi, ti)
        P = Fx @ P @ Fx.T + Fu @ Q @ Fu.T
    np.testing.assert_allclose(delta, x, atol=1e-12)
    np.testing.assert_allclose(cov, P, atol=1e-14, rtol=1e-10)
    assert np.all(np.linalg.eigvalsh(cov) > -1e-15)


def test_the_jacobians_are_the_finite_differences_of_f() -> None:
    m = UnicycleModel(sensor_ahead_m=A, sensor_left_m=B)
    poses = np.array([[0.5, -1.0, 0.3], [2.0, 1.0, -2.9], [0.0, 0.0, math.pi - 1e-3]])
    h = 1e-6
    for pose in poses:
        for v, w, dt in ((0.7, 0.9, 0.1), (0.0, -1.2, 0.05), (0.4, 0.0, 0.2)):
            Jx = np.empty((3, 3))
            for j in range(3):
                e = np.zeros(3)
                e[j] = h
                d = m.f(pose + e, v, w, dt) - m.f(pose - e, v, w, dt)
                d[2] = math.remainder(d[2], 2 * math.pi)
                Jx[:, j] = d / (2 * h)
            Ju = np.empty((3, 2))
            for j, (dv, dw) in enumerate(((h, 0.0), (0.0, h))):
                d = m.f(pose, v + dv, w + dw, dt) - m.f(pose, v - dv, w - dw, dt)
                d[2] = math.remainder(d[2], 2 * math.pi)
                Ju[:, j] = d / (2 * h)
            np.testing.assert_allclose(m.F_x(pose, v, w, dt), Jx, atol=1e-8)
            np.testing.assert_allclose(m.F_u(pose, v, w, dt), Ju, atol=1e-8)
    # batched poses broadcast against one control
    np.testing.assert_allclose(m.F_u(poses, 0.7, 0.9, 0.1)[1], m.F_u(poses[1], 0.7, 0.9, 0.1))
    np.testing.assert_allclose(m.F_x(poses, 0.7, 0.9, 0.1)[2], m.F_x(poses[2], 0.7, 0.9, 0.1))


def test_zero_offset_is_todays_model_bit_for_bit() -> None:
    zero = UnicycleModel(sensor_ahead_m=0.0, sensor_left_m=-0.0)
    assert not zero.offset and repr(zero) == "UnicycleModel()"
    pose = np.array([0.3, -0.2, 1.1])
    for K in (1, 5, 24, 25, 60):  # every path of unicycle_increment
        v, w, dt = _controls(K, seed=100 + K)
        for args in ((v, w, dt), (float(v[0]), float(w[0]), float(dt[0]))):
            got, want = zero.increment(*args, Q), unicycle_increment(*args, Q)
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        for fn, ref in ((zero.f, unicycle_f), (zero.F_x, unicycle_F_x), (zero.F_u, unicycle_F_u)):
            assert np.array_equal(fn(pose, v[0], w[0], dt[0]), ref(pose, v[0], w[0], dt[0]))
    # a sensor only beside the point is an offset too (and moves on a turn in place)
    side = UnicycleModel(sensor_left_m=0.2)
    assert side.offset
    d, _ = side.increment(np.array([0.0]), np.array([math.pi / 2]), np.array([1.0]), Q)
    np.testing.assert_allclose(d, [-0.2, -0.2, math.pi / 2], atol=1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"sensor_ahead_m": float("nan")}, "sensor_ahead_m must be a finite number"),
    ({"sensor_left_m": True}, "sensor_left_m must be a finite number"),
    ({"sensor_ahead_m": 20.5}, r"sensor_ahead_m must be in \[-20.0, 20.0\] m"),
    ({"sensor_left_m": -5.5}, r"sensor_left_m must be in \[-5.0, 5.0\] m"),
])
def test_bad_offsets_are_refused_naming_the_field(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(InputError, match=match):
        UnicycleModel(**kwargs)
    with pytest.raises(InputError, match=match):
        motion_model("unicycle", **kwargs)


@pytest.mark.parametrize(("table", "field"), [
    ("sensor_ahead_m = 21.0", "unicycle.sensor_ahead_m"),
    ("sensor_left_m = -6.0", "unicycle.sensor_left_m"),
    ('sensor_ahead_m = "far"', "unicycle.sensor_ahead_m"),
    ("sensor_ahead_m = inf", "unicycle.sensor_ahead_m"),
    ("sensor_left_m = true", "unicycle.sensor_left_m"),
    ("sensor_behind_m = 0.2", "unicycle.sensor_behind_m"),
])
def test_bad_offsets_in_a_mission_file_are_refused_naming_the_field(
        tmp_path: Path, table: str, field: str) -> None:
    (tmp_path / "log").mkdir()
    path = _mission_file(tmp_path, table)
    with pytest.raises(MrSlamError) as err:
        load_mission_file(path)
    assert field in str(err.value) and "m.toml" in str(err.value)
    key, _, value = table.partition(" = ")
    if key in ("sensor_ahead_m", "sensor_left_m") and value in ("21.0", "-6.0"):
        with pytest.raises(InputError, match=field):
            RealDataConfig(unicycle={key: float(value)})


def _mission_file(folder: Path, unicycle_table: str) -> Path:
    path = folder / "m.toml"
    path.write_text('name = "offset"\n[source]\nkind = "csv"\npath = "log"\n[mission]\n'
                    f"robots = [1, 2]\n[mission.unicycle]\n{unicycle_table}\n")
    return path


def test_a_log_with_an_offset_sensor_is_mapped_well_only_with_its_offset(tmp_path: Path) -> None:
    """Two robots whose scans are taken 0.3 m ahead of their odometry's point: run with the
    offset from the mission file (the estimated poses the sensor's, the true ones moved there),
    the map and trajectories are several times better than run as if the sensor were at the
    point."""
    log = write_two_robot_log(tmp_path / "log", sensor_ahead_m=0.3, duration_s=40.0)
    mission, folder = load_mission_file(_mission_file(tmp_path, "sensor_ahead_m = 0.3"))
    cfg = mission.mission
    assert folder.resolve() == log.resolve()
    assert (cfg.unicycle.sensor_ahead_m, cfg.unicycle.sensor_left_m) == (0.3, 0.0)
    wheels, _ = motion_models(cfg)["unicycle"]
    assert isinstance(wheels, UnicycleModel) and wheels.sensor_ahead_m == 0.3
    assert cfg.to_dict()["unicycle"] == {"sensor_ahead_m": 0.3, "sensor_left_m": 0.0}

    stream = read_log(log)
    right = run_events(stream, cfg)
    wrong = run_events(stream, cfg.with_(unicycle={"sensor_ahead_m": 0.0}))
    m_right, m_wrong = score(right, right.truth), score(wrong, wrong.truth)
    g_right, g_wrong = m_right["global_map"], m_wrong["global_map"]
    assert g_right["robots_merged"] == g_wrong["robots_merged"] == [1, 2]
    assert g_right["landmarks"] == 15
    # measured: 0.028 m with the offset, 0.145 m without (smoother, the log's seed 0)
    assert g_right["landmark_rmse_aligned_m"] < 0.05
    assert g_wrong["landmark_rmse_aligned_m"] > 0.09
    for r in ("1", "2"):
        rr, rw = m_right["robots"][r], m_wrong["robots"][r]
        # in the robot's own frame (needs the true start pose at the same point as the
        # estimate's): 0.04 / 0.15 m with the offset, 0.66 / 0.70 m without
        assert rr["rmse_own_frame_m"] < 0.25 < 0.5 < rw["rmse_own_frame_m"]
        # after an SE(2) fit: 0.016 / 0.014 m with the offset, 0.14 / 0.076 m without
        assert rr["ate_rmse_m"] < 0.03 and rw["ate_rmse_m"] > 2 * rr["ate_rmse_m"]

    # the truth the offset run is scored against is the reference point's moved to the sensor
    raw = np.array([[e.t_s, e.x_m, e.y_m, e.theta_rad] for e in stream
                    if isinstance(e, TruePose) and e.robot_id == 1])
    np.testing.assert_array_equal(right.truth.poses_world[1], sensor_poses(raw, 0.3, 0.0))
    np.testing.assert_array_equal(wrong.truth.poses_world[1], raw)
    gap = np.hypot(*(right.truth.poses_world[1][:, 1:3] - raw[:, 1:3]).T)
    np.testing.assert_allclose(gap, 0.3, atol=1e-12)
