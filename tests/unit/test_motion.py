"""The motion models behind one interface: the registry, the protocol, and ``increment`` equal
to the EKF prediction stepped with ``f``, ``F_x`` and ``F_u``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrslam.errors import InputError
from mrslam.geometry import wrap_angle
from mrslam.motion import (
    MOTION_MODELS,
    BicycleModel,
    MotionModel,
    UnicycleModel,
    available_motion_models,
    motion_model,
)
from mrslam.motion.bicycle import bicycle_increment, bicycle_increment_of_steps, compose_step

Q = np.array([[0.04, 0.003], [0.003, 0.01]])


def test_registry_builds_both_models() -> None:
    assert available_motion_models() == ("ackermann", "bicycle", "unicycle")
    assert set(MOTION_MODELS) == {"ackermann", "bicycle", "unicycle"}
    bike = motion_model("bicycle", wheelbase_m=2.5)
    assert isinstance(bike, BicycleModel) and bike.wheelbase_m == 2.5
    assert isinstance(motion_model("unicycle"), UnicycleModel)
    for m in (bike, motion_model("unicycle")):
        assert isinstance(m, MotionModel)
        assert m.name in MOTION_MODELS


def test_registry_errors_name_the_problem() -> None:
    with pytest.raises(InputError, match="available: ackermann, bicycle, unicycle"):
        motion_model("tricycle")
    with pytest.raises(InputError, match="bicycle"):
        motion_model("bicycle")  # no wheelbase
    with pytest.raises(InputError, match="wheelbase"):
        BicycleModel(0.0)


@pytest.mark.parametrize("model", [BicycleModel(2.5), UnicycleModel()], ids=lambda m: m.name)
def test_increment_equals_stepped_ekf_prediction(model: MotionModel) -> None:
    rng = np.random.default_rng(4)
    K = 7
    u0 = rng.uniform(0.2, 3.0, K)
    u1 = rng.uniform(-0.4, 0.4, K)
    dt = rng.uniform(0.02, 0.2, K)
    x = np.zeros(3)
    P = np.zeros((3, 3))
    for k in range(K):
        Fx = model.F_x(x, float(u0[k]), float(u1[k]), float(dt[k]))
        Fu = model.F_u(x, float(u0[k]), float(u1[k]), float(dt[k]))
        x = model.f(x, float(u0[k]), float(u1[k]), float(dt[k]))
        P = Fx @ P @ Fx.T + Fu @ Q @ Fu.T
    delta, cov = model.increment(u0, u1, dt, Q)
    np.testing.assert_allclose(delta[:2], x[:2], atol=1e-12)
    assert abs(float(wrap_angle(delta[2] - x[2]))) < 1e-12
    np.testing.assert_allclose(cov, P, atol=1e-12)


def test_bicycle_steps_and_pending_mean_agree_with_the_vectorised_increment() -> None:
    rng = np.random.default_rng(5)
    for K in (1, 24, 25, 60):  # both sides of the scalar/vectorised switch
        steps = [(rng.uniform(0, 5), rng.uniform(-0.5, 0.5), rng.uniform(0.01, 0.3))
                 for _ in range(K)]
        d, S = bicycle_increment_of_steps(steps, Q, 2.5)
        d_ref, S_ref = bicycle_increment(*np.array(steps).T, Q, 2.5)
        np.testing.assert_allclose(d, d_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(S, S_ref, rtol=1e-10, atol=1e-14)
        mean = (0.0, 0.0, 0.0)
        for V, G, dt in steps:
            mean = compose_step(mean, V, G, dt, 2.5)
        np.testing.assert_allclose(mean, d_ref, rtol=1e-12, atol=1e-12)


def test_unicycle_model_drives_a_circle() -> None:
    m = UnicycleModel()
    delta, _ = m.increment(np.full(4, math.pi / 2), np.full(4, math.pi / 2), np.ones(4), Q)
    np.testing.assert_allclose(delta, [0.0, 0.0, 0.0], atol=1e-12)
