"""The smoother's incremental bookkeeping equals the direct computation it replaces: control
steps composed in one pass equal one EKF prediction per step, the keyframe pose read from its
iSAM2 marginal equals iSAM2's own estimate, the cached marginals equal fresh ones."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

gtsam = pytest.importorskip("gtsam")

from mrslam.config import SmootherConfig  # noqa: E402
from mrslam.geometry import compose  # noqa: E402
from mrslam.motion.bicycle import F_u, F_x, f  # noqa: E402
from mrslam.slam.models import FilterNoise, h  # noqa: E402
from mrslam.slam.smoother import Smoother, compose_jacobians  # noqa: E402

Q = np.diag([0.3**2, np.radians(3.0) ** 2])
R = np.diag([0.1**2, np.radians(1.0) ** 2])
NOISE = FilterNoise(motion_cov=Q, range_bearing_cov=R, wheelbase_m=4.0,
                    signature_cov=np.eye(2) * 1e-4)

steps_st = st.lists(st.tuples(st.floats(0.0, 5.0), st.floats(-0.5, 0.5),
                              st.floats(0.005, 0.2)), min_size=1, max_size=40)


@settings(max_examples=60, deadline=None)
@given(steps_st)
def test_composed_steps_equal_one_ekf_prediction_per_step(steps: list) -> None:
    sm = Smoother(noise=NOISE, settings=SmootherConfig(keyframe_every=1000))
    delta, P = np.zeros(3), np.zeros((3, 3))
    for V, G, dt in steps:
        Fx, Fu = F_x(delta, V, G, dt), F_u(delta, V, G, 4.0, dt)
        delta = f(delta, V, G, 4.0, dt)
        P = Fx @ P @ Fx.T + Fu @ Q @ Fu.T
        sm.predict(V, G, dt)
        # the mean between keyframes follows step by step
        np.testing.assert_allclose(sm.pose_mean(), delta, atol=1e-9)
    mean, cov = sm.pose_estimate()
    np.testing.assert_allclose(mean, delta, atol=1e-9)
    # plus the start pose's prior (1e-4 m and rad), carried through the increment
    J_a, _ = compose_jacobians(np.zeros(3), delta)
    np.testing.assert_allclose(cov, P + 1e-8 * J_a @ J_a.T, atol=1e-11, rtol=1e-7)


@pytest.mark.parametrize("seed", range(3))
def test_keyframe_pose_from_its_marginal_is_isam2s_estimate(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sm = Smoother(noise=NOISE, settings=SmootherConfig(keyframe_every=4, relinearize_skip=1,
                                                       relinearize_threshold=0.01))
    lms = rng.uniform(-30, 30, (12, 2))

    def check() -> None:
        p = sm._isam.calculateEstimatePose2(sm._X(sm._k))
        np.testing.assert_allclose(sm.pose_mean(), [p.x(), p.y(), p.theta()], atol=1e-9)
        mean, cov = sm.pose_estimate()
        P = np.asarray(sm._isam.marginalCovariance(sm._X(sm._k)))
        c, s = np.cos(mean[2]), np.sin(mean[2])
        A = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        np.testing.assert_allclose(cov, A @ P @ A.T, atol=1e-12)
        # a second call gives the cached marginal, the same
        np.testing.assert_array_equal(sm.pose_estimate()[1], cov)

    _drive(sm, rng, lms, 60, each=check)
    # the handed-off map's means are the full back-substitution's
    m = sm.landmark_map(1)
    best = sm._isam.calculateBestEstimate()
    for i, lid in enumerate(m.ids):
        np.testing.assert_allclose(m.means[i], best.atPoint2(sm._L(int(lid))), atol=1e-12)
    # and close to the true landmarks
    assert np.max(np.linalg.norm(m.means - lms[m.ids], axis=1)) < 1.0


def test_unicycle_and_bicycle_steps_compose_in_order() -> None:
    """A unicycle increment after pending bicycle steps composes after them."""
    from mrslam.motion.unicycle import unicycle_increment

    sm = Smoother(noise=NOISE, settings=SmootherConfig(keyframe_every=1000))
    sm.predict(2.0, 0.1, 0.1)
    sm.predict(2.0, -0.2, 0.1)
    sm.predict_unicycle([1.0, 0.5], [0.3, -0.1], [0.2, 0.1])
    d = f(f(np.zeros(3), 2.0, 0.1, 4.0, 0.1), 2.0, -0.2, 4.0, 0.1)
    inc, _ = unicycle_increment([1.0, 0.5], [0.3, -0.1], [0.2, 0.1], Q)
    np.testing.assert_allclose(sm.pose_mean(), compose(d, inc), atol=1e-12)


def test_non_finite_control_is_refused() -> None:
    from mrslam.errors import InputError

    sm = Smoother(noise=NOISE)
    with pytest.raises(InputError, match="controls"):
        sm.predict(float("nan"), 0.0, 0.1)


class _CallCounter:
    """An ``ISAM2`` that counts the calls of each of its methods (and passes them on)."""

    def __init__(self, isam: object):
        self._isam = isam
        self.calls: dict[str, int] = {}

    def __getattr__(self, name: str) -> object:
        attr = getattr(self._isam, name)
        if not callable(attr):
            return attr

        def counted(*args: object) -> object:
            self.calls[name] = self.calls.get(name, 0) + 1
            return attr(*args)
        return counted


def _drive(sm: Smoother, rng: np.random.Generator, lms: np.ndarray, scans: int,
           each=None) -> None:
    pose = np.zeros(3)
    for _ in range(scans):
        for _ in range(4):
            pose = f(pose, 3.0, 0.15, 4.0, 0.05)
            sm.predict(3.0 + rng.normal(0, 0.05), 0.15 + rng.normal(0, 0.01), 0.05)
        ids = [i for i, lm in enumerate(lms) if h(pose, lm)[0] < 25.0]
        z = np.array([h(pose, lms[i]) + rng.normal(0, [0.1, 0.017]) for i in ids])
        sm.update(z.reshape(-1, 2), None, np.array(ids, dtype=np.int64))
        if each is not None:
            each()


def test_a_scan_never_computes_the_whole_estimate_or_the_full_marginals() -> None:
    # per scan: one iSAM2 update, the latest keyframe's marginal (its pose and covariance);
    # the whole estimate and gtsam.Marginals only when the map is asked for
    rng = np.random.default_rng(7)
    sm = Smoother(noise=NOISE, settings=SmootherConfig(keyframe_every=4))
    spy = _CallCounter(sm._isam)
    sm._isam = spy  # type: ignore[assignment]
    scans = 80
    _drive(sm, rng, rng.uniform(-30, 30, (12, 2)), scans, each=sm.pose_estimate)
    assert spy.calls.get("update") == scans
    for whole in ("calculateEstimate", "calculateBestEstimate", "getFactorsUnsafe"):
        assert spy.calls.get(whole, 0) == 0, (whole, spy.calls)
    assert spy.calls.get("marginalFactor") == scans  # the new keyframe's pose
    assert spy.calls.get("marginalCovariance") == scans  # pose_estimate: once per update
    sm.landmark_map(1)
    assert spy.calls.get("calculateBestEstimate") == 1


@pytest.mark.parametrize("seed", range(2))
def test_fast_path_equals_the_full_computation(seed: int) -> None:
    # the latest pose from the keyframe's own marginal equals the whole estimate's, its
    # covariance (cached per update) a fresh iSAM2 marginal, and the handed-off map (cached
    # per update) fresh gtsam.Marginals at the whole estimate, to 1e-9, after every update.
    # (gtsam.Marginals relinearises at the estimate, iSAM2 keeps its linearisation point within
    # relinearize_threshold: the pose's covariance differs from Marginals' by ~1e-3 relative,
    # the same before and after the fast path)
    from mrslam.slam.smoother import from_tangent

    rng = np.random.default_rng(seed)
    sm = Smoother(noise=NOISE, settings=SmootherConfig(keyframe_every=4))
    lms = rng.uniform(-30, 30, (12, 2))

    def check() -> None:
        est = sm._isam.calculateBestEstimate()  # the whole estimate, back-substituted in full
        p = est.atPose2(sm._X(sm._k))
        np.testing.assert_allclose(sm.pose_mean(), [p.x(), p.y(), p.theta()], atol=1e-9)
        P = from_tangent(np.array([p.x(), p.y(), p.theta()]),
                         np.asarray(sm._isam.marginalCovariance(sm._X(sm._k))))
        np.testing.assert_allclose(sm.pose_estimate()[1], P, atol=1e-9)
        marg = gtsam.Marginals(sm._isam.getFactorsUnsafe(), est)
        m = sm.landmark_map(1)
        assert sm.landmark_map(1) is m  # cached until the next update
        covs = np.array([marg.marginalCovariance(sm._L(int(i))) for i in m.ids])
        np.testing.assert_allclose(m.covs, covs, atol=1e-9)
        means = np.array([est.atPoint2(sm._L(int(i))) for i in m.ids])
        np.testing.assert_allclose(m.means, means, atol=1e-9)

    _drive(sm, rng, lms, 40, each=check)
