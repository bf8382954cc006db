"""Unit tests of mrslam.align: RANSAC (III.A), rendezvous (III.B), overlap, selection (VI),
fusion and the consistency/trust rule."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from mrslam.align import (
    AlignmentResult,
    AssociationConfig,
    ConsistencyConfig,
    OverlapConfig,
    RansacConfig,
    Rendezvous,
    RendezvousObservation,
    SelectionConfig,
    align_maps,
    associate_landmarks,
    candidate_correspondences,
    check_consistency,
    choose_method,
    count_overlap,
    fuse_alignments,
    gauss_newton_align,
    observe_rendezvous,
    overlap_true,
    pair_hypotheses,
    ransac_align,
    rendezvous_jacobian,
    rendezvous_model,
    rendezvous_transform,
    signature_matches,
)
from mrslam.align.synthetic import make_map_pair, repeating_grid_pair
from mrslam.errors import AlignmentError, InputError
from mrslam.geometry import compose, inverse, transform_points, wrap_angle
from mrslam.maps.landmark_map import LandmarkMap


# ------------------------------------------------------------------------------------ helpers
def make_map(means, sigs=None, sigma=0.05, robot_id=1, ids=None) -> LandmarkMap:
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    n = means.shape[0]
    if sigs is None:
        sigs = np.ones((n, 2))
    return LandmarkMap(
        ids=np.arange(n) if ids is None else ids,
        means=means,
        covs=np.broadcast_to(sigma**2 * np.eye(2), (n, 2, 2)).copy(),
        signatures=np.asarray(sigs, dtype=float),
        counts=np.ones(n, np.int64),
        robot_id=robot_id,
    )


ONE_DEG = math.radians(1.0)


def rendezvous_for(T_self_other, pose_self, pose_other_world, rng=None, bearing_error_rad=0.0,
                   sigma_range_m=0.1, sigma_bearing_rad=ONE_DEG, pose_cov=None) -> Rendezvous:
    """A rendezvous in m's frame (= the world here); the other robot's pose goes into m'."""
    obs = observe_rendezvous(pose_self, pose_other_world, sigma_range_m=sigma_range_m,
                             sigma_bearing_rad=sigma_bearing_rad, rng=rng)
    if bearing_error_rad:
        obs = RendezvousObservation(
            obs.range_self_other_m, obs.bearing_self_other_rad + bearing_error_rad,
            obs.range_other_self_m, obs.bearing_other_self_rad,
            sigma_range_m, sigma_bearing_rad, sigma_range_m, sigma_bearing_rad,
        )
    pose_other = compose(inverse(T_self_other), pose_other_world)
    cov = np.diag([0.01, 0.01, 1e-4]) if pose_cov is None else pose_cov
    return Rendezvous(np.asarray(pose_self, float), pose_other, obs, cov, cov)


def point_error(T_est, T_true, points) -> float:
    """Largest displacement [m] of ``points`` between two transforms (frame-independent check)."""
    return float(np.max(np.linalg.norm(
        transform_points(T_est, points) - transform_points(T_true, points), axis=1)))


def slow_ransac(map_m: LandmarkMap, map_o: LandmarkMap, cfg: RansacConfig):
    """Obviously-correct reference: loops over every pair of candidates and every landmark."""
    cands = candidate_correspondences(map_m.signatures, map_o.signatures, cfg)
    best = None
    n_hyp = 0
    for a in range(len(cands)):
        for b in range(a + 1, len(cands)):
            pi, ppi = map_m.means[cands[a, 0]], map_o.means[cands[a, 1]]
            pj, ppj = map_m.means[cands[b, 0]], map_o.means[cands[b, 1]]
            A, B = ppi - ppj
            C, D = pi - pj
            lo, lm = math.hypot(A, B), math.hypot(C, D)
            if lo < 1e-9 or lm < 1e-9:
                continue
            if cfg.geometric_constraint == "squared":
                ok = abs((A * A + B * B) - (C * C + D * D)) < cfg.geometric_threshold
            else:
                ok = abs(lo - lm) < cfg.geometric_threshold
            if not ok:
                continue
            n_hyp += 1
            th = math.atan2(A * D - B * C, A * C + B * D)
            R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
            d = pi - R @ ppi
            count, total = 0, 0.0
            for q in map_o.means:
                dist = np.min(np.linalg.norm(map_m.means - (R @ q + d), axis=1))
                if dist < cfg.support_threshold_m:
                    count += 1
                    total += dist
            key = (-count, total)
            if best is None or key < best[0]:
                best = (key, np.array([d[0], d[1], th]))
    return n_hyp, best


# ------------------------------------------------------------------------------------- RANSAC
@pytest.mark.parametrize("n_shared,n_extra", [(5, 0), (12, 4), (40, 15)])
def test_ransac_recovers_known_transform(n_shared: int, n_extra: int) -> None:
    rng = np.random.default_rng(10 + n_shared)
    T_true = np.array([25.0, -7.5, 2.4])
    pair = make_map_pair(rng, n_shared, n_extra, n_extra, T_true, position_sigma_m=0.05)
    res = ransac_align(pair.map_self, pair.map_other)
    assert res.success, res.reason
    assert res.method == "data_association"
    err = res.T - T_true
    err[2] = wrap_angle(err[2])
    assert np.all(np.abs(err[:2]) < 0.2) and abs(err[2]) < 0.02
    # supports are true correspondences
    true_pairs = {tuple(p) for p in pair.shared.tolist()}
    assert {tuple(p) for p in res.supports.tolist()} <= true_pairs
    assert res.score >= n_shared - 1
    assert res.cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(res.cov) > 0)


def test_two_exact_pairs_give_exact_transform() -> None:
    """Eq. 2-6 as corrected in NOTES.md: the angle from u' to u and d = p_i - R p'_i."""
    T_true = np.array([3.0, -2.0, 0.9])
    p_o = np.array([[1.0, 2.0], [4.0, -1.0]])
    p_m = transform_points(T_true, p_o)
    cands = np.array([[0, 0], [1, 1]])
    T, pairs = pair_hypotheses(p_m, p_o, cands)
    assert pairs.tolist() == [[0, 1]]
    np.testing.assert_allclose(T[0], T_true, atol=1e-12)


def test_geometric_constraint_forms_differ() -> None:
    """|u| = 10 vs |u'| = 10.05: squared difference 1.0025 > 0.8, plain difference 0.05 < 0.8."""
    p_m = np.array([[0.0, 0.0], [10.0, 0.0]])
    p_o = np.array([[0.0, 0.0], [10.05, 0.0]])
    cands = np.array([[0, 0], [1, 1]])
    T_d, _ = pair_hypotheses(p_m, p_o, cands, RansacConfig(geometric_constraint="distance"))
    T_s, _ = pair_hypotheses(p_m, p_o, cands, RansacConfig(geometric_constraint="squared"))
    assert T_d.shape[0] == 1 and T_s.shape[0] == 0


@pytest.mark.parametrize("constraint", ["distance", "squared"])
@pytest.mark.parametrize("candidates", ["min", "within"])
def test_fast_ransac_matches_slow_reference(constraint: str, candidates: str) -> None:
    rng = np.random.default_rng(7)
    pair = make_map_pair(rng, 8, 4, 4, (4.0, 1.0, -0.8), position_sigma_m=0.1)
    cfg = RansacConfig(geometric_constraint=constraint, candidates=candidates,  # type: ignore[arg-type]
                       signature_threshold_m=0.6 if candidates == "within" else 1.0,
                       refine=False, batch_points=37)
    res = ransac_align(pair.map_self, pair.map_other, cfg)
    n_hyp, best = slow_ransac(pair.map_self, pair.map_other, cfg)
    assert res.n_hypotheses == n_hyp
    assert res.score == -best[0][0]
    np.testing.assert_allclose(res.T_hypothesis, best[1], atol=1e-9)


def test_candidates_min_and_within() -> None:
    sig_m = np.array([[1.0, 1.0], [1.3, 1.0], [3.0, 3.0]])
    sig_o = np.array([[1.1, 1.0], [5.0, 5.0]])
    c_min = candidate_correspondences(sig_m, sig_o)
    assert c_min.tolist() == [[0, 0]]
    c_all = candidate_correspondences(sig_m, sig_o, RansacConfig(candidates="within"))
    assert c_all.tolist() == [[0, 0], [1, 0]]
    c_k = candidate_correspondences(
        sig_m, sig_o, RansacConfig(candidates="within", max_candidates_per_landmark=1)
    )
    assert c_k.tolist() == [[0, 0]]


def test_ransac_covariance_matches_monte_carlo() -> None:
    """The refined transform's covariance agrees with its spread over noise draws."""
    rng = np.random.default_rng(3)
    base = make_map_pair(rng, 20, 0, 0, (5.0, 2.0, 0.4), position_sigma_m=1e-9)
    T_true = base.T_self_other
    sigma = 0.05
    est, covs = [], []
    for _ in range(300):
        m = make_map(base.map_self.means + sigma * rng.standard_normal((20, 2)),
                     base.map_self.signatures, sigma)
        o = make_map(base.map_other.means + sigma * rng.standard_normal((20, 2)),
                     base.map_other.signatures, sigma, robot_id=2)
        r = ransac_align(m, o, RansacConfig(huber_k=None))
        assert r.success
        e = r.T - T_true
        e[2] = wrap_angle(e[2])
        est.append(e)
        covs.append(r.cov)
    E = np.array(est)
    C_mc = np.cov(E.T)
    C_an = np.mean(covs, axis=0)
    np.testing.assert_allclose(np.sqrt(np.diag(C_mc)), np.sqrt(np.diag(C_an)), rtol=0.2)
    assert np.all(np.abs(E.mean(axis=0)) < 4 * np.sqrt(np.diag(C_an)) / np.sqrt(len(E)) + 1e-4)


def test_gauss_newton_is_exact_without_noise() -> None:
    rng = np.random.default_rng(0)
    p_o = rng.uniform(-10, 10, (6, 2))
    T_true = np.array([1.0, 2.0, -1.2])
    p_m = transform_points(T_true, p_o)
    S = np.broadcast_to(0.01 * np.eye(2), (6, 2, 2))
    sol = gauss_newton_align(p_m, S, p_o, S, T_true + np.array([0.3, -0.2, 0.1]))
    np.testing.assert_allclose(sol.T, T_true, atol=1e-9)
    assert sol.chi2 < 1e-12


# ------------------------------------------------------------------------ RANSAC failure modes
def test_ransac_too_few_landmarks_fails_with_reason() -> None:
    one = make_map([[0.0, 0.0]])
    two = make_map([[0.0, 0.0], [1.0, 0.0]])
    res = ransac_align(one, two)
    assert not res.success and "map_m has 1 landmark" in res.reason
    assert np.all(np.isnan(res.T))
    with pytest.raises(AlignmentError, match="at least 2"):
        res.require()
    res = ransac_align(two, LandmarkMap.empty(2))
    assert not res.success and "map_o has 0" in res.reason


def test_ransac_no_candidates_or_no_admissible_pair() -> None:
    m = make_map([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]], sigs=[[1, 1], [1.5, 1], [2, 1]])
    far = make_map([[0.0, 0.0], [1.0, 0.0]], sigs=[[9, 9], [9, 8]], robot_id=2)
    res = ransac_align(m, far)
    assert not res.success and "candidate" in res.reason
    # candidates exist but their distances differ by 50 m: no admissible pair
    o = make_map([[0.0, 0.0], [51.0, 0.0]], sigs=[[1, 1], [1.5, 1]], robot_id=2)
    res = ransac_align(m, o)
    assert not res.success and "no admissible pair" in res.reason


def test_ransac_min_supports_and_max_pairs() -> None:
    rng = np.random.default_rng(1)
    pair = make_map_pair(rng, 10, 0, 0)
    res = ransac_align(pair.map_self, pair.map_other, RansacConfig(min_supports=50))
    assert not res.success and "min_supports" in res.reason and res.score >= 9
    res = ransac_align(pair.map_self, pair.map_other, RansacConfig(max_pairs=10))
    assert not res.success and "max_pairs" in res.reason


def test_ransac_rejects_bad_arguments() -> None:
    m = make_map([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(InputError, match="map_o: expected a LandmarkMap"):
        ransac_align(m, np.zeros((2, 2)))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="config"):
        ransac_align(m, m, config={"th0": 1})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"signature_threshold_m": -1.0}, "signature_threshold_m"),
        ({"support_threshold_m": float("nan")}, "support_threshold_m"),
        ({"geometric_constraint": "cubic"}, "geometric_constraint"),
        ({"candidates": "all"}, "candidates"),
        ({"min_supports": 0}, "min_supports"),
        ({"workers": 0}, "workers"),
    ],
)
def test_ransac_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        RansacConfig(**kwargs)


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("means", [[0.0, np.nan], [1.0, 0.0]], "NaN"),
        ("means", [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "shape"),
        ("covs", [[[1.0, 0.0], [0.0, -1.0]], [[1.0, 0.0], [0.0, 1.0]]], "positive definite"),
        ("covs", [[[1.0, 0.0], [0.0, np.inf]], [[1.0, 0.0], [0.0, 1.0]]], "NaN or infinite"),
    ],
)
def test_bad_maps_are_rejected_with_named_argument(field: str, value, match: str) -> None:
    kwargs = dict(ids=[0, 1], means=[[0.0, 0.0], [1.0, 0.0]], covs=np.stack([np.eye(2)] * 2),
                  signatures=np.ones((2, 2)), counts=[1, 1])
    kwargs[field] = value
    with pytest.raises(InputError, match=match):
        LandmarkMap(**kwargs)


# --------------------------------------------------------------------------------- rendezvous
def test_rendezvous_exact_for_noise_free_observations() -> None:
    T_w_m = np.array([2.0, -3.0, 0.4])
    T_w_o = np.array([-10.0, 7.0, -2.6])
    pose1_w = np.array([4.0, 1.0, 2.9])
    pose2_w = np.array([9.0, -3.0, -1.1])
    obs = observe_rendezvous(pose1_w, pose2_w)
    rv = Rendezvous(compose(inverse(T_w_m), pose1_w), compose(inverse(T_w_o), pose2_w), obs)
    res = rendezvous_transform(rv)
    T_true = compose(inverse(T_w_m), T_w_o)
    assert res.success and res.method == "inter_robot"
    np.testing.assert_allclose(res.T[:2], T_true[:2], atol=1e-9)
    assert abs(wrap_angle(res.T[2] - T_true[2])) < 1e-12
    assert -math.pi <= res.T[2] < math.pi


def test_rendezvous_jacobian_matches_numerical() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        z = np.concatenate([rng.uniform(-20, 20, 2), rng.uniform(-3, 3, 1),
                            rng.uniform(-20, 20, 2), rng.uniform(-3, 3, 1),
                            rng.uniform(1, 20, 1), rng.uniform(-3, 3, 1),
                            rng.uniform(1, 20, 1), rng.uniform(-3, 3, 1)])
        F = rendezvous_jacobian(z)
        h = 1e-6
        F_num = np.zeros((3, 10))
        for k in range(10):
            dz = np.zeros(10)
            dz[k] = h
            diff = rendezvous_model(z + dz) - rendezvous_model(z - dz)
            diff[2] = wrap_angle(diff[2])
            F_num[:, k] = diff / (2 * h)
        np.testing.assert_allclose(F, F_num, atol=1e-6)


def test_rendezvous_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(11)
    T_true = np.array([30.0, -20.0, 1.0])
    pose1 = np.array([3.0, 4.0, 0.2])
    pose2_w = np.array([10.0, 9.0, 2.0])
    P = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.002], [0.0, 0.002, 4e-4]])
    rv = rendezvous_for(T_true, pose1, pose2_w, pose_cov=P)
    res = rendezvous_transform(rv)
    z = rng.multivariate_normal(rv.z, rv.z_cov, size=20000)
    T_s = rendezvous_model(z)
    d = T_s - res.T
    d[:, 2] = wrap_angle(d[:, 2])
    C_mc = d.T @ d / len(d)
    L = np.linalg.cholesky(res.cov)
    W = np.linalg.solve(L, np.linalg.solve(L, C_mc).T)
    np.testing.assert_allclose(W, np.eye(3), atol=0.06)


def test_observe_rendezvous_noise_and_errors() -> None:
    a, b = np.array([0.0, 0.0, 0.0]), np.array([3.0, 4.0, math.pi])
    obs = observe_rendezvous(a, b)
    assert obs.range_self_other_m == pytest.approx(5.0)
    assert obs.bearing_self_other_rad == pytest.approx(math.atan2(4, 3))
    noisy = observe_rendezvous(a, b, rng=np.random.default_rng(0), sigma_range_m=0.5)
    assert noisy.range_self_other_m != obs.range_self_other_m
    with pytest.raises(InputError, match="same position"):
        observe_rendezvous(a, a)


def test_rendezvous_bad_inputs() -> None:
    obs = observe_rendezvous([0, 0, 0], [1, 0, 0])
    with pytest.raises(InputError, match="pose_self: contains NaN"):
        Rendezvous(np.array([np.nan, 0, 0]), np.zeros(3), obs)
    with pytest.raises(InputError, match="pose_other: expected shape"):
        Rendezvous(np.zeros(3), np.zeros(2), obs)
    with pytest.raises(InputError, match="pose_self_cov: covariance is not positive semi"):
        Rendezvous(np.zeros(3), np.zeros(3), obs, pose_self_cov=np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match="pose_other_cov: covariance is not symmetric"):
        Rendezvous(np.zeros(3), np.zeros(3), obs,
                   pose_other_cov=np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(InputError, match="range_self_other_m"):
        RendezvousObservation(-1.0, 0.0, 1.0, 0.0)
    with pytest.raises(InputError, match="bearing_other_self_rad"):
        RendezvousObservation(1.0, 0.0, 1.0, float("inf"))
    with pytest.raises(InputError, match="rendezvous: expected Rendezvous"):
        rendezvous_transform(obs)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------ overlap
def test_overlap_counts_mutual_nearest_signatures() -> None:
    sig_a = np.array([[0.5, 1.0], [1.0, 1.0], [1.5, 2.0], [1.9, 0.1]])
    sig_b = np.array([[0.52, 1.01], [1.04, 0.98], [1.06, 1.0], [0.3, 2.9]])
    pairs = signature_matches(sig_a, sig_b)
    # b1 and b2 both nearest to a1: only the mutual one (b1) counts
    assert pairs.tolist() == [[0, 0], [1, 1]]
    a, b = make_map(np.zeros((4, 2)) + np.arange(4)[:, None], sig_a), \
        make_map(np.zeros((4, 2)) + np.arange(4)[:, None], sig_b, robot_id=2)
    assert count_overlap(a, b) == 2
    assert count_overlap(a, b, OverlapConfig(signature_threshold_m=0.01)) == 0
    # width only: a3 (1.9) matches nothing, (0.3) nearest to a0 (0.5) at 0.2 > 0.15
    assert count_overlap(a, b, OverlapConfig(components="width")) >= 1


def test_overlap_true() -> None:
    assert overlap_true(np.array([1, 2, 3, 7]), np.array([3, 7, 9])) == 2
    assert overlap_true(np.array([], np.int64), np.array([1])) == 0
    with pytest.raises(InputError, match="ids_a"):
        overlap_true(np.array([[1, 2]]), np.array([1]))


# ---------------------------------------------------------------------------------- selection
def test_choose_method_threshold() -> None:
    assert choose_method(10, 10) == "data_association"
    assert choose_method(9, 10) == "inter_robot"
    with pytest.raises(InputError):
        choose_method(-1)


def _scene(seed: int, n_shared: int, n_extra: int):
    rng = np.random.default_rng(seed)
    T_true = np.array([40.0, -39.0, 0.1])
    pair = make_map_pair(rng, n_shared, n_extra, n_extra, T_true, position_sigma_m=0.05)
    pose1 = np.array([10.0, 10.0, 0.3])
    pose2_w = np.array([18.0, 14.0, -2.5])
    rv = rendezvous_for(T_true, pose1, pose2_w, rng=rng)
    return pair, rv, T_true


def test_selection_uses_data_association_above_threshold(caplog) -> None:
    pair, rv, T_true = _scene(1, 30, 5)
    with caplog.at_level(logging.INFO, logger="mrslam.align.select"):
        sel = align_maps(pair.map_self, pair.map_other, rv)
    assert sel.overlap >= 10 and sel.decision == "data_association"
    assert sel.method == "data_association" and not sel.fallback
    assert np.allclose(sel.result.T[:2], T_true[:2], atol=0.2)
    assert "data association" in caplog.text


def test_selection_uses_inter_robot_below_threshold() -> None:
    pair, rv, T_true = _scene(2, 3, 3)
    sel = align_maps(pair.map_self, pair.map_other, rv, SelectionConfig(overlap_threshold=50))
    assert sel.decision == "inter_robot" and sel.method == "inter_robot"
    assert "inter-robot" in sel.reason
    assert np.allclose(sel.result.T[:2], T_true[:2], atol=1.5)


def test_selection_falls_back_when_ransac_fails(caplog) -> None:
    pair, rv, _ = _scene(3, 30, 0)
    cfg = SelectionConfig(ransac=RansacConfig(min_supports=1000))
    with caplog.at_level(logging.WARNING, logger="mrslam.align.select"):
        sel = align_maps(pair.map_self, pair.map_other, rv, cfg)
    assert sel.decision == "data_association" and sel.method == "inter_robot"
    assert sel.fallback and "RANSAC failed" in sel.reason and "fell back" in sel.reason
    assert "fell back" in caplog.text
    # without a rendezvous there is nothing to fall back on
    sel = align_maps(pair.map_self, pair.map_other, None, cfg)
    assert not sel.result.success and "no rendezvous" in sel.reason


def test_selection_without_rendezvous_tries_ransac() -> None:
    pair, _, T_true = _scene(4, 8, 0)
    sel = align_maps(pair.map_self, pair.map_other, None, SelectionConfig(overlap_threshold=100))
    assert sel.decision == "inter_robot" and sel.method == "data_association" and sel.fallback
    assert sel.result.success
    assert point_error(sel.result.T, T_true, pair.map_other.means) < 0.3


def test_selection_fused_strategy() -> None:
    pair, rv, T_true = _scene(5, 30, 5)
    sel = align_maps(pair.map_self, pair.map_other, rv, SelectionConfig(strategy="fused"))
    assert sel.consistency is not None and sel.consistency.consistent
    assert sel.method == "fused" and sel.result.success
    assert np.allclose(sel.result.T[:2], T_true[:2], atol=0.2)


def test_selection_bad_arguments() -> None:
    pair, rv, _ = _scene(6, 5, 0)
    with pytest.raises(InputError, match="rendezvous"):
        align_maps(pair.map_self, pair.map_other, rv.observation)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="strategy"):
        SelectionConfig(strategy="vote")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="map_self"):
        align_maps(None, pair.map_other)  # type: ignore[arg-type]


# ----------------------------------------------------------------------- fusion & consistency
def test_fused_estimate_combines_both_and_shrinks_covariance() -> None:
    pair, rv, T_true = _scene(7, 15, 3)
    ransac = ransac_align(pair.map_self, pair.map_other)
    v = rendezvous_transform(rv)
    fused = fuse_alignments(pair.map_self, pair.map_other, v, ransac)
    assert fused.success and fused.method == "fused" and fused.score >= 14
    assert np.all(np.diag(fused.cov) <= np.diag(ransac.cov) + 1e-15)
    assert np.all(np.diag(fused.cov) <= np.diag(v.cov))
    assert np.allclose(fused.T[:2], T_true[:2], atol=0.2)
    # without RANSAC the correspondences come from the rendezvous prior
    alone = fuse_alignments(pair.map_self, pair.map_other, v)
    np.testing.assert_allclose(alone.T, fused.T, atol=1e-6)


def test_fused_with_no_correspondence_returns_prior() -> None:
    m = make_map([[0.0, 0.0], [5.0, 0.0]], sigs=[[1, 1], [2, 2]])
    o = make_map([[100.0, 0.0], [200.0, 0.0]], sigs=[[1, 1], [2, 2]], robot_id=2)
    prior = AlignmentResult(T=np.zeros(3), cov=np.diag([0.1, 0.1, 0.01]), method="inter_robot",
                            success=True, reason="test")
    res = fuse_alignments(m, o, prior)
    assert res.success and "prior only" in res.reason
    np.testing.assert_array_equal(res.T, prior.T)
    failed = AlignmentResult.failure("inter_robot", "no data")
    assert not fuse_alignments(m, o, failed).success


def _grid_scene():
    """A 6x6 grid (spacing 4 m) of identical landmarks; m' sees columns -1..2 of it, so the true
    transform has 18 supports while shifting by one or two columns gives 24: RANSAC is wrong."""
    pair = repeating_grid_pair(np.random.default_rng(0))
    assert pair.shared.shape == (18, 2)
    return pair.map_self, pair.map_other, pair.T_self_other


def test_trust_inter_robot_when_ransac_wrong_on_repetitive_map() -> None:
    m, o, T_true = _grid_scene()
    cfg = RansacConfig(candidates="within")
    ransac = ransac_align(m, o, cfg)
    assert ransac.success and ransac.score == 24
    assert np.linalg.norm(ransac.T[:2] - T_true[:2]) > 2.0  # wrong solution
    assert ransac.ambiguity > 0.9
    rv = rendezvous_for(T_true, np.array([2.0, 2.0, 0.0]), np.array([6.0, 5.0, 2.0]),
                        rng=np.random.default_rng(1))
    v = rendezvous_transform(rv)
    cons = check_consistency(ransac, v, overlap=count_overlap(m, o))
    assert not cons.consistent and not cons.ransac_reliable
    assert cons.trusted == "inter_robot" and "ambiguous" in cons.reason
    sel = align_maps(m, o, rv, SelectionConfig(strategy="fused", ransac=cfg))
    assert sel.method == "inter_robot"
    assert np.linalg.norm(sel.result.T[:2] - T_true[:2]) < 1.0


def test_trust_ransac_when_rendezvous_bearing_is_bad() -> None:
    rng = np.random.default_rng(8)
    T_true = np.array([40.0, -39.0, 0.1])
    pair = make_map_pair(rng, 30, 5, 5, T_true, position_sigma_m=0.05)
    rv = rendezvous_for(T_true, np.array([10.0, 10.0, 0.3]), np.array([25.0, 14.0, -2.5]),
                        bearing_error_rad=math.radians(20.0))
    v = rendezvous_transform(rv)
    assert np.linalg.norm(v.T[:2] - T_true[:2]) > 2.0
    ransac = ransac_align(pair.map_self, pair.map_other)
    overlap = count_overlap(pair.map_self, pair.map_other)
    cons = check_consistency(ransac, v, overlap)
    assert not cons.consistent and cons.ransac_reliable
    assert cons.trusted == "data_association" and cons.mahalanobis2 > cons.threshold
    sel = align_maps(pair.map_self, pair.map_other, rv, SelectionConfig(strategy="fused"))
    assert sel.method == "data_association"
    assert np.allclose(sel.result.T[:2], T_true[:2], atol=0.2)


def test_consistency_with_failed_inputs() -> None:
    ok = AlignmentResult(T=np.zeros(3), cov=np.eye(3), method="inter_robot", success=True,
                         reason="")
    bad = AlignmentResult.failure("data_association", "nothing")
    c = check_consistency(bad, ok)
    assert c.trusted == "inter_robot" and not c.consistent
    c = check_consistency(ok, AlignmentResult.failure("inter_robot", "none"),
                          config=ConsistencyConfig(min_supports=1))
    assert c.trusted == "data_association"
    with pytest.raises(InputError):
        check_consistency(ok, "x")  # type: ignore[arg-type]


# -------------------------------------------------------------------------------- association
def test_associate_one_to_one_and_gates() -> None:
    a = np.array([[0.0, 0.0], [10.0, 0.0]])
    b = np.array([[0.3, 0.0], [0.1, 0.0], [10.5, 0.0], [50.0, 0.0]])
    S = np.broadcast_to(0.01 * np.eye(2), (4, 2, 2))
    sig = np.ones((4, 2))
    pairs, cost = associate_landmarks(a, S[:2], sig[:2], b, S, sig)
    assert pairs.tolist() == [[0, 1], [1, 2]]
    np.testing.assert_allclose(cost, [0.1, 0.5])
    pairs, _ = associate_landmarks(a, S[:2], sig[:2], b, S, sig,
                                   AssociationConfig(assignment="mutual_nearest"))
    assert pairs.tolist() == [[0, 1], [1, 2]]
    # Mahalanobis: sigma 0.1 each, 0.5 m is 3.5 sigma of the difference -> rejected at 0.99
    pairs, _ = associate_landmarks(a, S[:2], sig[:2], b, S, sig,
                                   AssociationConfig(gate="mahalanobis"))
    assert pairs.tolist() == [[0, 1]]
    # incompatible signature
    sig_b = sig.copy()
    sig_b[1] = [3.0, 3.0]
    pairs, _ = associate_landmarks(a, S[:2], sig[:2], b, S, sig_b)
    assert pairs.tolist() == [[0, 0], [1, 2]]


def test_gauss_newton_rejects_bad_inputs() -> None:
    S = np.broadcast_to(0.01 * np.eye(2), (2, 2, 2))
    p = np.zeros((2, 2))
    with pytest.raises(InputError, match="means_o: expected shape"):
        gauss_newton_align(p, S, np.zeros((3, 2)), S, np.zeros(3))
    with pytest.raises(InputError, match="T0: contains NaN"):
        gauss_newton_align(p, S, p, S, [0.0, np.nan, 0.0])
    with pytest.raises(InputError, match="prior_cov: required"):
        gauss_newton_align(p, S, p, S, np.zeros(3), prior_T=np.zeros(3))
    with pytest.raises(InputError, match="prior_cov: covariance is not positive semi"):
        gauss_newton_align(p, S, p, S, np.zeros(3), prior_T=np.zeros(3), prior_cov=-np.eye(3))
