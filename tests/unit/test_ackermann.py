"""The Victoria Park car (:mod:`mrslam.motion.ackermann`): the step against its closed form, the
Jacobians against finite differences, ``increment`` against stepping ``f`` with the EKF
prediction, and the bounds on the controls."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrslam.errors import InputError
from mrslam.geometry import wrap_angle
from mrslam.motion import AckermannModel, MotionModel, motion_model

CAR = AckermannModel()  # L=2.83, H=0.76, a=3.78, b=0.50
Q = np.array([[0.04, 0.002], [0.002, 0.003]])

poses = st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi, math.pi))
speeds = st.floats(-1.0, 8.0)
steers = st.floats(-0.6, 0.6)
dts = st.floats(0.001, 0.2)


def test_registered_with_the_victoria_park_defaults() -> None:
    m = motion_model("ackermann")
    assert isinstance(m, AckermannModel) and isinstance(m, MotionModel)
    assert (m.wheelbase_m, m.encoder_offset_m, m.laser_ahead_m, m.laser_left_m) == (
        2.83, 0.76, 3.78, 0.50)
    assert motion_model("ackermann", laser_ahead_m=0.95).laser_ahead_m == 0.95


def test_step_is_the_guivant_nebot_formula() -> None:
    x, y, phi = 3.0, -2.0, 0.7
    ve, G, dt = 4.0, 0.3, 0.025
    L, H, a, b = 2.83, 0.76, 3.78, 0.50
    vc = ve / (1 - math.tan(G) * H / L)
    ref = (x + dt * (vc * math.cos(phi) - vc / L * math.tan(G) * (a * math.sin(phi)
                                                                  + b * math.cos(phi))),
           y + dt * (vc * math.sin(phi) + vc / L * math.tan(G) * (a * math.cos(phi)
                                                                  - b * math.sin(phi))),
           phi + dt * vc / L * math.tan(G))
    np.testing.assert_allclose(CAR.f([x, y, phi], ve, G, dt), ref, rtol=0, atol=1e-14)


def test_straight_drive_moves_the_laser_by_speed_times_time() -> None:
    out = CAR.f(np.zeros(3), 2.0, 0.0, 0.5)
    np.testing.assert_allclose(out, [1.0, 0.0, 0.0], atol=1e-15)


def test_a_full_circle_closes_and_the_centre_speed_is_faster_on_a_left_turn() -> None:
    # constant controls: the laser drives a circle; 2 pi of heading brings it back (to O(dt))
    G, ve = 0.2, 3.0
    vc = ve / (1 - math.tan(G) * 0.76 / 2.83)
    assert vc > ve  # the encoder wheel is on the inside of a left turn
    w = vc * math.tan(G) / 2.83
    K = 20000
    dt = 2 * math.pi / w / K
    delta, _ = CAR.increment(np.full(K, ve), np.full(K, G), np.full(K, dt), Q)
    np.testing.assert_allclose(delta, [0.0, 0.0, 0.0], atol=2e-3)


def _fd(fun, x0: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(x0.size):
        e = np.zeros_like(x0)
        e[i] = eps
        d = fun(x0 + e) - fun(x0 - e)
        d[2] = float(wrap_angle(d[2]))
        cols.append(d / (2 * eps))
    return np.stack(cols, -1)


@settings(max_examples=60, deadline=None)
@given(poses, speeds, steers, dts)
def test_jacobians_match_finite_differences(pose: tuple[float, float, float], ve: float,
                                            G: float, dt: float) -> None:
    x = np.array(pose)
    Fx = CAR.F_x(x, ve, G, dt)
    Fu = CAR.F_u(x, ve, G, dt)
    np.testing.assert_allclose(Fx, _fd(lambda p: CAR.f(p, ve, G, dt), x), atol=1e-6)
    np.testing.assert_allclose(Fu, _fd(lambda u: CAR.f(x, u[0], u[1], dt), np.array([ve, G])),
                               atol=1e-6)


def test_batches_equal_one_by_one() -> None:
    rng = np.random.default_rng(3)
    P = np.column_stack([rng.uniform(-5, 5, (6, 2)), rng.uniform(-3, 3, 6)])
    ve, G = rng.uniform(0, 5, 6), rng.uniform(-0.5, 0.5, 6)
    for fun in (CAR.f, CAR.F_x, CAR.F_u):
        batch = fun(P, ve, G, 0.05)
        one = np.stack([fun(P[i], ve[i], G[i], 0.05) for i in range(6)])
        np.testing.assert_allclose(batch, one, atol=1e-15)
    # one control for a batch of poses (the particles)
    np.testing.assert_allclose(CAR.f(P.reshape(2, 3, 3), 2.0, 0.1, 0.05).reshape(6, 3),
                               np.stack([CAR.f(p, 2.0, 0.1, 0.05) for p in P]), atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 30), st.integers(0, 2**32 - 1), poses)
def test_increment_equals_k_ekf_predictions(K: int, seed: int,
                                            start: tuple[float, float, float]) -> None:
    rng = np.random.default_rng(seed)
    ve = rng.uniform(-0.5, 7.0, K)
    G = rng.uniform(-0.6, 0.6, K)
    dt = rng.uniform(0.01, 0.1, K)
    x0 = np.array(start)
    x, P = x0.copy(), np.zeros((3, 3))
    for k in range(K):
        Fx = CAR.F_x(x, ve[k], G[k], dt[k])
        Fu = CAR.F_u(x, ve[k], G[k], dt[k])
        x = CAR.f(x, ve[k], G[k], dt[k])
        P = Fx @ P @ Fx.T + Fu @ Q @ Fu.T
    delta, cov = CAR.increment(ve, G, dt, Q)
    # the increment is in the start frame: rotate it into the world by the start heading
    c, s = math.cos(x0[2]), math.sin(x0[2])
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(x0[:2] + R[:2, :2] @ delta[:2], x[:2], atol=1e-9)
    assert abs(float(wrap_angle(x0[2] + delta[2] - x[2]))) < 1e-10
    np.testing.assert_allclose(R @ cov @ R.T, P, atol=1e-10)
    assert np.all(np.linalg.eigvalsh(cov) > -1e-12)


def test_increment_of_nothing_and_of_one_scalar_step() -> None:
    d, S = CAR.increment(np.zeros(0), np.zeros(0), np.zeros(0), Q)
    assert np.array_equal(d, np.zeros(3)) and np.array_equal(S, np.zeros((3, 3)))
    d, S = CAR.increment(3.0, 0.2, 0.1, Q)
    Fu = CAR.F_u(np.zeros(3), 3.0, 0.2, 0.1)
    np.testing.assert_allclose(d, CAR.f(np.zeros(3), 3.0, 0.2, 0.1), atol=1e-15)
    np.testing.assert_allclose(S, Fu @ Q @ Fu.T, atol=1e-15)


def test_noise_on_the_controls_matches_the_increment_covariance() -> None:
    # Monte Carlo: controls perturbed by N(0, Q) at every step, end poses' spread vs cov
    rng = np.random.default_rng(8)
    K, n = 40, 4000
    ve, G, dt = np.full(K, 4.0), np.linspace(-0.3, 0.4, K), np.full(K, 0.025)
    _, cov = CAR.increment(ve, G, dt, Q * 0.01)
    noise = rng.multivariate_normal([0, 0], Q * 0.01, size=(n, K))
    ends = np.array([CAR.increment(ve + e[:, 0], G + e[:, 1], dt, Q)[0] for e in noise])
    emp = np.cov(ends.T)
    np.testing.assert_allclose(emp, cov, rtol=0.12, atol=1e-9)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"wheelbase_m": 0.0}, "wheelbase_m must be > 0"),
    ({"laser_ahead_m": float("nan")}, "laser_ahead_m must be a finite number"),
    ({"max_steer_rad": math.pi / 2}, r"max_steer_rad must be in \(0, pi/2\)"),
    ({"min_speed_factor": 0.0}, "min_speed_factor"),
])
def test_bad_geometry_is_refused(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(InputError, match=match):
        AckermannModel(**kwargs)


def test_controls_out_of_bounds_are_refused_with_the_sample_named() -> None:
    with pytest.raises(InputError, match=r"steer_rad 1\.5000 at sample 2 is beyond max_steer"):
        CAR.increment([1, 1, 1], [0.0, 0.1, 1.5], [0.1, 0.1, 0.1], Q)
    with pytest.raises(InputError, match="pi/2"):
        CAR.f(np.zeros(3), 1.0, -1.2, 0.1)
    # the H/L singularity: tan(G) = L / H at G = 1.308 rad, within a wide steering lock
    wide = AckermannModel(max_steer_rad=1.4)
    with pytest.raises(InputError, match=r"1 - tan\(steer\) H / L .*singular"):
        wide.F_u(np.zeros(3), 1.0, 1.3, 0.1)
    with pytest.raises(InputError, match="speed_mps has a NaN"):
        CAR.F_x(np.zeros(3), float("nan"), 0.0, 0.1)
    with pytest.raises(InputError, match="dt_s must be >= 0"):
        CAR.increment([1.0], [0.0], [-0.1], Q)
    with pytest.raises(InputError, match="motion_cov"):
        CAR.increment([1.0], [0.0], [0.1], np.eye(3))
    with pytest.raises(InputError, match=r"poses must be \(\.\.\., 3\)"):
        CAR.f(np.zeros(2), 1.0, 0.0, 0.1)


def test_path_ends_where_the_increment_does_and_steps_with_f() -> None:
    from mrslam.motion.ackermann import ackermann_path

    rng = np.random.default_rng(11)
    K = 50
    ve, G, dt = rng.uniform(0, 6, K), rng.uniform(-0.5, 0.5, K), np.full(K, 0.025)
    start = np.array([1.0, -2.0, 2.5])
    path = ackermann_path(CAR, ve, G, dt, start)
    assert path.shape == (K + 1, 3)
    x = start.copy()
    for k in range(K):
        x = CAR.f(x, ve[k], G[k], dt[k])
        np.testing.assert_allclose(path[k + 1, :2], x[:2], atol=1e-10)
        assert abs(float(wrap_angle(path[k + 1, 2] - x[2]))) < 1e-12
    delta, _ = CAR.increment(ve, G, dt, Q)
    c, s = math.cos(start[2]), math.sin(start[2])
    np.testing.assert_allclose(path[-1, :2], start[:2] + [c * delta[0] - s * delta[1],
                                                          s * delta[0] + c * delta[1]], atol=1e-10)
