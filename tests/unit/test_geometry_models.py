"""SE(2) helpers, the vehicle and observation models and their Jacobians."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrslam.geometry import (
    between,
    compose,
    inverse,
    transform_covariances,
    transform_points,
    wrap_angle,
    wrap_angle_scalar,
)
from mrslam.motion.bicycle import F_u, F_x, f, predict_true
from mrslam.slam.models import G_x, G_z, H_m, H_x, g, h

pose_st = st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-np.pi, np.pi))


def numjac(fun, x, eps=1e-6):
    x = np.asarray(x, dtype=float)
    f0 = np.asarray(fun(x))
    J = np.zeros(f0.shape + x.shape)
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        diff = np.asarray(fun(x + d)) - np.asarray(fun(x - d))
        J[..., i] = diff / (2 * eps)
    return J


@settings(max_examples=50, deadline=None)
@given(pose_st, pose_st)
def test_compose_inverse_round_trip(a, b):
    a, b = np.array(a), np.array(b)
    back = compose(inverse(a), compose(a, b))
    np.testing.assert_allclose(back[:2], b[:2], atol=1e-8)
    assert abs(wrap_angle(back[2] - b[2])) < 1e-9  # headings agree modulo 2 pi
    ab = between(a, compose(a, b))
    np.testing.assert_allclose(ab[:2], b[:2], atol=1e-8)
    assert abs(wrap_angle(ab[2] - b[2])) < 1e-9


@settings(max_examples=50, deadline=None)
@given(pose_st, st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1,
                         max_size=5))
def test_transform_points_matches_compose(T, pts):
    T = np.array(T)
    p = np.array(pts)
    poses = np.column_stack([p, np.zeros(len(p))])
    np.testing.assert_allclose(transform_points(T, p), compose(T, poses)[:, :2], atol=1e-9)
    np.testing.assert_allclose(transform_points(inverse(T), transform_points(T, p)), p,
                               atol=1e-8)


def test_transformed_covariance_matches_samples(rng):
    T = np.array([3.0, -2.0, 0.7])
    C = np.array([[2.0, 0.6], [0.6, 0.5]])
    x = rng.multivariate_normal([1.0, 2.0], C, size=200_000)
    y = transform_points(T, x)
    np.testing.assert_allclose(np.cov(y.T), transform_covariances(T, C), rtol=0.02, atol=0.01)


def test_vehicle_jacobians_match_numerical():
    x = np.array([1.0, -2.0, 0.4])
    V, G, WB, dt = 3.0, 0.2, 4.0, 0.025
    np.testing.assert_allclose(F_x(x, V, G, dt), numjac(lambda p: f(p, V, G, WB, dt), x),
                               atol=1e-7)
    Ju = numjac(lambda u: f(x, u[0], u[1], WB, dt), np.array([V, G]))
    np.testing.assert_allclose(F_u(x, V, G, WB, dt), Ju, atol=1e-7)
    np.testing.assert_allclose(predict_true(tuple(x), V, G, WB, dt), f(x, V, G, WB, dt),
                               atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(pose_st, st.floats(1.0, 40.0), st.floats(-3.0, 3.0))
def test_observation_jacobians_match_numerical(pose, r, b):
    x = np.array(pose)
    m = g(x, np.array([r, b]))
    Jx = numjac(lambda p: h(p, m), x)
    Jm = numjac(lambda q: h(x, q), m)
    # bearing differences are continuous away from the wrap
    np.testing.assert_allclose(H_x(x, m), Jx, atol=1e-5)
    np.testing.assert_allclose(H_m(x, m), Jm, atol=1e-5)
    np.testing.assert_allclose(G_z(x, np.array([r, b])),
                               numjac(lambda zz: g(x, zz), np.array([r, b])), atol=1e-5)
    np.testing.assert_allclose(G_x(x, np.array([r, b])), numjac(lambda p: g(p, [r, b]), x),
                               atol=1e-5)


@settings(max_examples=60, deadline=None)
@given(pose_st, st.floats(0.5, 50.0), st.floats(-np.pi + 1e-6, np.pi - 1e-6))
def test_inverse_sensor_model_round_trips(pose, r, b):
    x = np.array(pose)
    z = np.array([r, b])
    back = h(x, g(x, z))
    assert abs(back[0] - r) < 1e-8
    assert abs(wrap_angle(back[1] - b)) < 1e-8


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_the_scalar_angle_wrap_is_the_array_one_bit_for_bit(a: float) -> None:
    w = wrap_angle_scalar(a)
    assert w == float(wrap_angle(a)) and -np.pi <= w <= np.pi  # pi itself only by rounding
    assert wrap_angle_scalar(np.float64(a)) == w
