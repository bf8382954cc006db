"""The smoother's GTSAM factors evaluate the project's own models; the smoother is consistent."""

from __future__ import annotations

import numpy as np
import pytest

gtsam = pytest.importorskip("gtsam")

from mrslam.config import SmootherConfig  # noqa: E402
from mrslam.geometry import compose, rot, wrap_angle  # noqa: E402
from mrslam.motion.bicycle import f  # noqa: E402
from mrslam.motion.unicycle import unicycle_f  # noqa: E402
from mrslam.slam.models import (  # noqa: E402
    FilterNoise,
    H_m,
    H_x,
    h,
)
from mrslam.slam.smoother import Smoother, to_tangent  # noqa: E402

Q = np.diag([0.3**2, np.radians(3.0) ** 2])
R = np.diag([0.1**2, np.radians(1.0) ** 2])
NOISE = FilterNoise(motion_cov=Q, range_bearing_cov=R, wheelbase_m=4.0,
                    signature_cov=np.eye(2) * 1e-4)


def _retract(pose: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """GTSAM's Pose2 retraction ``pose * Exp(xi)`` (to first order: the body-frame step)."""
    p = gtsam.Pose2(*pose).retract(xi)
    return np.array([p.x(), p.y(), p.theta()])


@pytest.mark.parametrize("seed", range(5))
def test_bearing_range_factor_is_the_projects_h_with_its_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pose = np.array([*rng.uniform(-20, 20, 2), rng.uniform(-np.pi, np.pi)])
    lm = pose[:2] + rng.uniform(3, 25) * np.array([np.cos(a := rng.uniform(-3, 3)), np.sin(a)])
    z = h(pose, lm) + rng.normal(0, [0.1, 0.02])
    fac = gtsam.BearingRangeFactor2D(1, 2, gtsam.Rot2(z[1]), z[0], gtsam.noiseModel.Unit.Create(2))
    v = gtsam.Values()
    v.insert(1, gtsam.Pose2(*pose))
    v.insert(2, gtsam.Point2(*lm))
    # error = h(x) - z, in GTSAM's (bearing, range) order
    e = fac.unwhitenedError(v)
    hz = h(pose, lm)
    np.testing.assert_allclose(e, [wrap_angle(hz[1] - z[1]), hz[0] - z[0]], atol=1e-12)
    A, _ = fac.linearize(v).jacobian()
    swap = np.array([[0.0, 1.0], [1.0, 0.0]])
    # GTSAM differentiates with respect to the body-frame perturbation of the pose
    B = np.eye(3)
    B[:2, :2] = rot(pose[2])
    np.testing.assert_allclose(A[:, :3], swap @ H_x(pose, lm) @ B, atol=1e-9)
    np.testing.assert_allclose(A[:, 3:], swap @ H_m(pose, lm), atol=1e-9)
    # and numerically, through the project's h and GTSAM's retraction
    eps = 1e-6
    num = np.zeros((2, 5))
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        dh = h(_retract(pose, d), lm) - h(_retract(pose, -d), lm)
        dh[1] = wrap_angle(dh[1])
        num[:, j] = swap @ dh / (2 * eps)
    for j in range(2):
        d = np.zeros(2)
        d[j] = eps
        dh = h(pose, lm + d) - h(pose, lm - d)
        num[:, 3 + j] = swap @ dh / (2 * eps)
    np.testing.assert_allclose(A, num, atol=1e-6)


def _numeric_increment_cov(step, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The increment of ``K`` steps from the origin and ``J Q J^T`` with ``J`` the numerical
    Jacobian with respect to all ``2K`` controls."""
    def run(uu: np.ndarray) -> np.ndarray:
        x = np.zeros(3)
        for k in range(uu.shape[0]):
            x = step(x, uu[k])
        return x
    x0 = run(u)
    J = np.zeros((3, u.size))
    eps = 1e-6
    for i in range(u.size):
        d = np.zeros(u.size)
        d[i] = eps
        diff = run(u + d.reshape(u.shape)) - run(u - d.reshape(u.shape))
        diff[2] = wrap_angle(diff[2])
        J[:, i] = diff / (2 * eps)
    return x0, J @ np.kron(np.eye(u.shape[0]), Q) @ J.T


def _motion_factor(sm: Smoother):
    graph = sm._isam.getFactorsUnsafe()
    fac = graph.at(1)
    assert isinstance(fac, gtsam.BetweenFactorPose2)
    return fac


@pytest.mark.parametrize("model", ["bicycle", "unicycle"])
def test_motion_factor_is_the_projects_motion_model_with_propagated_noise(model: str) -> None:
    rng = np.random.default_rng(7)
    K, dt = 8, 0.025
    u = np.column_stack([rng.uniform(2.0, 4.0, K), rng.uniform(-0.4, 0.4, K)])
    sm = Smoother(NOISE, SmootherConfig(keyframe_every=K))
    if model == "bicycle":
        def step(x: np.ndarray, uk: np.ndarray) -> np.ndarray:
            return f(x, uk[0], uk[1], 4.0, dt)
        for V, G in u:
            sm.predict(float(V), float(G), dt)
    else:
        def step(x: np.ndarray, uk: np.ndarray) -> np.ndarray:
            return unicycle_f(x, uk[0], uk[1], dt)
        sm.predict_unicycle(u[:4, 0], u[:4, 1], np.full(4, dt))
        sm.predict_unicycle(u[4:, 0], u[4:, 1], np.full(4, dt))
    sm.update(np.zeros((0, 2)), None, np.zeros(0, np.int64))
    delta, cov_num = _numeric_increment_cov(step, u)
    fac = _motion_factor(sm)
    m = fac.measured()
    np.testing.assert_allclose([m.x(), m.y(), m.theta()], delta, atol=1e-12)
    np.testing.assert_allclose(fac.noiseModel().covariance(),
                               to_tangent(delta, cov_num)
                               + sm.motion_var_floor * np.eye(3), rtol=1e-5,
                               atol=1e-10)
    # the factor's error vanishes at poses related by the model's increment
    v = gtsam.Values()
    a = np.array([3.0, -1.0, 0.7])
    v.insert(fac.keys()[0], gtsam.Pose2(*a))
    v.insert(fac.keys()[1], gtsam.Pose2(*compose(a, delta)))
    np.testing.assert_allclose(fac.unwhitenedError(v), 0.0, atol=1e-12)


def test_smoother_refuses_a_bad_association() -> None:
    from mrslam.errors import InputError

    with pytest.raises(InputError, match="association must be 'known' or 'unknown'"):
        Smoother(NOISE, association="maybe")
    with pytest.raises(InputError, match="gate_reject <= gate_augment"):
        Smoother(NOISE, association="unknown", gate_reject=30.0, gate_augment=25.0)


def _webmap(configs_dir, seed: int, association: str, steps: int | None,
            refresh: int = 1) -> dict:
    from mrslam.experiments.simulate import run_simulation
    from mrslam.io.scenario import load_scenario

    over: dict = {"seed": seed, "filter": {"estimator": "smoother", "association": association},
                  "smoother": {"marginal_refresh_scans": refresh}}
    if steps:
        over["sim"] = {"max_steps": steps, "end_at_max_steps": True}
    return run_simulation(load_scenario(configs_dir / "webmap.toml", over)).robots[1].metrics()


def test_smoother_unknown_association_maps_what_known_ids_map(configs_dir) -> None:
    # the first 37 s of webmap without the ids: every landmark found once, the same trajectory
    # and map as with the ids (measured: identical to 1 mm)
    known = _webmap(configs_dir, 1, "known", 1500)
    unknown = _webmap(configs_dir, 1, "unknown", 1500)
    assert unknown["landmarks_missing"] == 0 and unknown["landmarks_duplicated"] == 0
    assert unknown["landmarks_estimated"] == known["landmarks_estimated"] >= 5
    assert abs(unknown["pose_rmse_m"] - known["pose_rmse_m"]) < 0.01
    assert unknown["landmark_rmse_aligned_m"] < known["landmark_rmse_aligned_m"] + 0.01
    assert unknown["landmark_nees_mean"] < 3.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_smoother_unknown_association_closes_webmaps_loops(configs_dir, seed: int) -> None:
    # the whole webmap (two loops, metres of drift at the closures, past the marginals' gates:
    # the diameter re-identifies them). Measured (seeds 1, 2, 3): aligned landmark RMSE 0.32,
    # 0.50, 0.51 m against 0.33, 0.55, 0.51 m with the ids; 0, 1, 0 landmarks mapped twice
    known = _webmap(configs_dir, seed, "known", None)
    unknown = _webmap(configs_dir, seed, "unknown", None)
    assert unknown["landmarks_missing"] == 0 and unknown["landmarks_duplicated"] <= 1
    assert unknown["landmark_rmse_aligned_m"] < 1.1 * known["landmark_rmse_aligned_m"] + 0.02
    assert unknown["pose_rmse_m"] < 1.1 * known["pose_rmse_m"] + 0.1


@pytest.mark.slow
def test_smoother_nees_inside_the_chi_square_band_over_20_runs(data_dir, configs_dir) -> None:
    # the first 37 s of the webmap run, 20 seeds: the final pose (3 dof) and every landmark
    # mapped in all runs (2 dof) have a mean NEES inside the two-sided chi-square band
    from mrslam.experiments.simulate import run_simulation
    from mrslam.io.scenario import load_scenario
    from mrslam.scoring.metrics import nees_band

    runs = 20
    pose, per_landmark = [], {}
    for seed in range(runs):
        scn = load_scenario(configs_dir / "webmap.toml",
                            {"seed": seed, "filter": {"estimator": "smoother"},
                             "sim": {"max_steps": 1500, "end_at_max_steps": True}})
        res = run_simulation(scn)
        r = res.robots[1]
        pose.append(r.nees[-1])
        d = r.map.means - res.sim.landmarks_in_frame(1)[r.map.ids]
        nees = np.einsum("ni,ni->n", d, np.linalg.solve(r.map.covs, d[..., None])[..., 0])
        for i, v in zip(r.map.ids, nees, strict=True):
            per_landmark.setdefault(int(i), []).append(float(v))
    lo, hi = nees_band(3, runs)
    assert lo <= np.mean(pose) <= hi, f"final pose NEES {np.mean(pose):.2f} outside [{lo}, {hi}]"
    always = {i: float(np.mean(v)) for i, v in per_landmark.items() if len(v) == runs}
    assert len(always) >= 5
    lo, hi = nees_band(2, runs, 0.99)
    outside = {i: v for i, v in always.items() if not lo <= v <= hi}
    assert not outside, f"landmark NEES outside [{lo:.2f}, {hi:.2f}]: {outside}"


@pytest.mark.slow
def test_smoother_runs_the_whole_webmap(data_dir, configs_dir) -> None:
    # two loops with long stretches where one landmark is in view: a motion variance floor of
    # 1e-8 made GTSAM throw IndeterminateSystemException here on every seed
    from mrslam.experiments.simulate import run_simulation
    from mrslam.io.scenario import load_scenario

    scn = load_scenario(configs_dir / "webmap.toml",
                        {"seed": 1, "filter": {"estimator": "smoother"}})
    m = run_simulation(scn).robots[1].metrics()
    assert m["landmarks_missing"] == 0
    assert m["landmark_nees_mean"] < 6.0  # honest in its own frame over the whole run
    assert m["landmark_rmse_aligned_m"] < 1.0


def _circle_robot(start_world: np.ndarray, landmarks: np.ndarray, rng: np.random.Generator,
                  steps: int = 120) -> Smoother:
    """A smoother of a robot driving a circle from ``start_world`` (its own frame starts at the
    origin), seeing every landmark within 6 m at every step."""
    from mrslam.geometry import between, transform_points

    noise = FilterNoise(motion_cov=np.diag([0.05**2, 0.02**2]),
                        range_bearing_cov=np.diag([0.05**2, 0.01**2]), wheelbase_m=1.0)
    sm = Smoother(noise, SmootherConfig(keyframe_every=4))
    lm_own = transform_points(between(start_world, np.zeros(3)), landmarks)
    pose = np.zeros(3)
    for _ in range(steps):
        v, w, dt = 1.0, 0.25, 0.2
        pose = unicycle_f(pose[None, :], v, w, dt)[0]
        sm.predict_unicycle([v + rng.normal(0, 0.05)], [w + rng.normal(0, 0.02)], [dt])
        d = lm_own - pose[:2]
        rng_ = np.hypot(d[:, 0], d[:, 1])
        seen = np.flatnonzero(rng_ < 6.0)
        if seen.size:
            z = np.c_[rng_[seen] + rng.normal(0, 0.05, seen.size),
                      wrap_angle(np.arctan2(d[seen, 1], d[seen, 0]) - pose[2]
                                 + rng.normal(0, 0.01, seen.size))]
            sm.update(z, ids=seen)
    return sm


def test_joint_map_counts_each_robot_once_and_ties_frames_by_the_landmarks() -> None:
    from mrslam.slam.smoother import joint_landmark_map

    rng = np.random.default_rng(3)
    landmarks = rng.uniform(-4.0, 4.0, (10, 2))
    start_b = np.array([1.0, -0.5, 0.6])
    a = _circle_robot(np.zeros(3), landmarks, rng)
    b = _circle_robot(start_b, landmarks, rng)
    alone = joint_landmark_map({1: a, 2: b}, {}, 1)  # no accepted transform: the leader alone
    own = a.landmark_map(1)
    np.testing.assert_array_equal(alone.ids, own.ids)
    np.testing.assert_allclose(alone.means, own.means, atol=1e-3)
    np.testing.assert_allclose(alone.covs, own.covs, rtol=0.05, atol=1e-7)
    joint = joint_landmark_map({1: a, 2: b}, {2: start_b}, 1)
    wrong = joint_landmark_map({1: a, 2: b}, {2: start_b + np.array([0.3, -0.2, 0.05])}, 1)
    # the follower's transform only initialises: the landmarks tie the frames
    np.testing.assert_allclose(wrong.means, joint.means, atol=1e-3)
    np.testing.assert_array_equal(joint.counts, own.counts + b.landmark_map(2).counts)
    # two robots' evidence: every landmark at most as uncertain as with the leader alone
    assert np.all(np.linalg.det(joint.covs) < np.linalg.det(own.covs))
    err_joint = np.linalg.norm(joint.means - landmarks[joint.ids], axis=1)
    err_own = np.linalg.norm(own.means - landmarks[own.ids], axis=1)
    assert np.sqrt(np.mean(err_joint**2)) < np.sqrt(np.mean(err_own**2)) + 0.02


def test_pruned_candidates_change_no_gated_distance(configs_dir, monkeypatch) -> None:
    """The smoother leaves out, before computing their marginals, the landmarks whose distance
    bound already exceeds gate_augment (``_may_gate``). Over the first 37 s of webmap without
    ids, every scan's distances below gate_augment are the same as with every candidate's
    marginal computed, and the pruning did leave some out."""
    plain = Smoother._association_distances
    seen = {"scans": 0, "pruned": 0}

    def checked(self, x, P, z, sig, ids, means):  # type: ignore[no-untyped-def]
        got = plain(self, x, P, z, sig, ids, means)
        saved = self._lm_marg
        self._lm_marg = {}  # no bounds: every candidate's marginal computed
        try:
            full = plain(self, x, P, z, sig, ids, means)
        finally:
            self._lm_marg = saved
        gate = self.gate_augment
        assert np.array_equal(np.where(full < gate, full, np.inf),
                              np.where(got < gate, got, np.inf))
        seen["scans"] += 1
        seen["pruned"] += int(np.count_nonzero(np.isfinite(full).any(axis=0)
                                               & ~np.isfinite(got).any(axis=0)))
        return got

    monkeypatch.setattr(Smoother, "_association_distances", checked)
    _webmap(configs_dir, 1, "unknown", 1500)
    assert seen["scans"] > 50 and seen["pruned"] > 0


def test_marginals_reused_for_ten_scans_map_the_same(configs_dir) -> None:
    """``marginal_refresh_scans = 10``: a landmark's marginal in its gate is computed again
    only once it is ten scans old; on the first 37 s of webmap without ids every landmark is
    still found once, with the trajectory and map of every-scan marginals."""
    exact = _webmap(configs_dir, 1, "unknown", 1500)
    reused = _webmap(configs_dir, 1, "unknown", 1500, refresh=10)
    assert reused["landmarks_missing"] == 0 and reused["landmarks_duplicated"] == 0
    assert reused["landmarks_estimated"] == exact["landmarks_estimated"]
    assert abs(reused["pose_rmse_m"] - exact["pose_rmse_m"]) < 0.01
    assert abs(reused["landmark_rmse_aligned_m"] - exact["landmark_rmse_aligned_m"]) < 0.01


def test_a_landmarks_marginal_is_computed_again_once_it_is_refresh_scans_old() -> None:
    sm = Smoother(NOISE, settings=SmootherConfig(marginal_refresh_scans=3), association="unknown")
    versions = []
    for _ in range(9):
        sm.predict(0.0, 0.0, 0.1)
        sm.update(np.array([[5.0, 0.1]]))
        if 0 in sm._lm_marg:
            versions.append(sm._lm_marg[0][0])
    # computed at the first scan that had it as a candidate, then every third scan
    assert sorted(set(versions)) == [1, 4, 7]
    exact = Smoother(NOISE, association="unknown")
    for _ in range(4):
        exact.predict(0.0, 0.0, 0.1)
        exact.update(np.array([[5.0, 0.1]]))
    assert exact._lm_marg[0][0] == 3  # every scan
