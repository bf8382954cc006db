"""Odometry composed once, in scalar arithmetic for short runs: the same increment and
covariance as the vectorised path and as one EKF prediction per step."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mrslam.motion.unicycle as uni
from mrslam.geometry import wrap_angle

Q = np.array([[0.04, 0.003], [0.003, 0.02]])

runs = st.integers(1, uni._SCALAR_STEPS).flatmap(lambda k: st.tuples(
    st.lists(st.floats(-2.0, 3.0), min_size=k, max_size=k),
    st.lists(st.one_of(st.floats(-3.0, 3.0), st.floats(-1e-6, 1e-6)), min_size=k, max_size=k),
    st.lists(st.floats(0.0, 0.5), min_size=k, max_size=k)))


@settings(max_examples=150, deadline=None)
@given(runs)
def test_scalar_path_equals_vectorised_and_step_by_step(run: tuple) -> None:
    v, w, dt = (np.array(x, dtype=float) for x in run)
    delta, cov = uni.unicycle_increment(v, w, dt, Q)
    # the vectorised path
    saved = uni._SCALAR_STEPS
    try:
        uni._SCALAR_STEPS = 0
        d_vec, c_vec = uni.unicycle_increment(v, w, dt, Q)
    finally:
        uni._SCALAR_STEPS = saved
    np.testing.assert_allclose(delta, d_vec, atol=1e-12)
    np.testing.assert_allclose(cov, c_vec, atol=1e-12)
    # one EKF prediction per step from the origin
    x, P = np.zeros(3), np.zeros((3, 3))
    for vi, wi, ti in zip(v, w, dt, strict=True):
        Fx, Fu = uni.unicycle_F_x(x, vi, wi, ti), uni.unicycle_F_u(x, vi, wi, ti)
        x = uni.unicycle_f(x, vi, wi, ti)
        P = Fx @ P @ Fx.T + Fu @ Q @ Fu.T
    np.testing.assert_allclose(delta[:2], x[:2], atol=1e-10)
    assert abs(wrap_angle(delta[2] - x[2])) < 1e-10
    np.testing.assert_allclose(cov, P, atol=1e-10)


def test_one_element_arrays_take_the_scalar_path() -> None:
    d1, c1 = uni.unicycle_increment(np.array([0.7]), np.array([0.2]), np.array([0.1]), Q)
    d0, c0 = uni.unicycle_increment(0.7, 0.2, 0.1, Q)
    np.testing.assert_array_equal(d1, d0)
    np.testing.assert_array_equal(c1, c0)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_odometry_is_not_hidden_by_the_scalar_path(bad: float) -> None:
    with np.errstate(invalid="ignore"):
        d, c = uni.unicycle_increment(np.array([0.5, bad]), np.array([0.1, 0.1]),
                                      np.array([0.1, 0.1]), Q)
    assert not (np.isfinite(d).all() and np.isfinite(c).all())


def test_long_runs_use_the_vectorised_path_with_the_same_result() -> None:
    rng = np.random.default_rng(4)
    K = 3 * uni._SCALAR_STEPS
    v, w, dt = rng.uniform(0, 2, K), rng.uniform(-1, 1, K), rng.uniform(0, 0.1, K)
    delta, cov = uni.unicycle_increment(v, w, dt, Q)
    d1, c1 = uni.unicycle_increment(v[:K // 2], w[:K // 2], dt[:K // 2], Q)
    d2, c2 = uni.unicycle_increment(v[K // 2:], w[K // 2:], dt[K // 2:], Q)
    # composing the halves gives the whole, mean and covariance
    from mrslam.slam.smoother import compose_jacobians

    c, s = np.cos(d1[2]), np.sin(d1[2])
    np.testing.assert_allclose(delta[:2], d1[:2] + [c * d2[0] - s * d2[1], s * d2[0] + c * d2[1]],
                               atol=1e-12)
    J_a, J_b = compose_jacobians(d1, d2)
    np.testing.assert_allclose(cov, J_a @ c1 @ J_a.T + J_b @ c2 @ J_b.T, atol=1e-12)
