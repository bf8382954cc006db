"""Issue 23: refinement on shape (covariances with the frame's gauge removed) that never does
worse than RANSAC's hypothesis, and the two NEES figures each with its own covariance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mrslam.align.ransac import RansacConfig, nearest_supports, ransac_align, support_cost
from mrslam.align.synthetic import make_map_pair
from mrslam.align.verify import support_check
from mrslam.errors import InputError
from mrslam.geometry import inverse, transform_error, transform_points
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.maps.shape import (
    gauge_free_covariances,
    rigid_basis,
)
from mrslam.merge import MergeConfig, merge_maps
from mrslam.merge.global_map import FollowerEntry
from mrslam.scoring.metrics import score_map


def _drifting_map(rng: np.random.Generator, truth: np.ndarray, sigma_shape: float,
                  sigma_xy: float, sigma_th: float, robot_id: int = 1,
                  common: tuple[float, float, float] | None = None,
                  signatures: np.ndarray | None = None) -> LandmarkMap:
    """A map of ``truth`` with independent shape noise ``sigma_shape`` plus one common rigid
    error (drawn from ``sigma_xy``, ``sigma_th`` about the map's centroid, or ``common``), with
    both covariances: the frame's (shape plus common mode) and the shape's (gauge removed)."""
    n = truth.shape[0]
    G = rigid_basis(truth)
    C = np.diag([sigma_xy ** 2, sigma_xy ** 2, sigma_th ** 2])
    joint = sigma_shape ** 2 * np.eye(2 * n) + G @ C @ G.T
    dT = rng.normal(0.0, [sigma_xy, sigma_xy, sigma_th]) if common is None else np.array(common)
    means = truth + sigma_shape * rng.standard_normal((n, 2)) + (G @ dT).reshape(n, 2)
    idx = np.arange(n)
    covs = joint.reshape(n, 2, n, 2)[idx, :, idx, :]
    return LandmarkMap(ids=np.arange(n), means=means, covs=covs,
                       signatures=np.ones((n, 2)) if signatures is None else signatures,
                       counts=np.ones(n, np.int64), robot_id=robot_id,
                       shape_covs=gauge_free_covariances(means, joint))


# ----------------------------------------------------------------------------- shape covariance
def test_gauge_free_covariance_ignores_any_common_rigid_motion() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 50, (30, 2))
    A = rng.standard_normal((60, 60))
    base = 0.01 * (A @ A.T) / 60 + 0.01 * np.eye(60)
    G = rigid_basis(pts)
    B = rng.standard_normal((3, 3))
    common = G @ (B @ B.T * 5.0) @ G.T  # metres of drift, radians of heading
    s0 = gauge_free_covariances(pts, base)
    s1 = gauge_free_covariances(pts, base + common)
    np.testing.assert_allclose(s1, s0, rtol=1e-6, atol=1e-9)
    idx = np.arange(30)
    marg = (base + common).reshape(30, 2, 30, 2)[idx, :, idx, :]
    assert np.trace(s1, axis1=1, axis2=2).max() < 0.1 * np.trace(marg, axis1=1, axis2=2).min()
    with pytest.raises(InputError, match="joint_cov"):
        gauge_free_covariances(pts, base[:10, :10])


# ------------------------------------------------------------------------------- refinement
def _pair_with_drift(seed: int):
    """Two maps of 40 common landmarks (the issue's failure): both with centimetres of shape
    error but a leader frame metres and degrees uncertain, its absolute covariances growing
    across the map, and the follower in another frame."""
    rng = np.random.default_rng(seed)
    truth = rng.uniform(0, 80, (40, 2))
    sig = np.stack([rng.uniform(0.2, 2.0, 40), rng.uniform(0.0, 10.0, 40)], axis=1)
    T_true = np.array([40.0, -40.0, 0.3])
    m = _drifting_map(rng, truth, 0.05, 0.5, 0.001, robot_id=1, common=(0.0, 0.0, 0.0),
                      signatures=sig + 0.02 * rng.standard_normal(sig.shape))
    # the leader's far landmarks claim metres (drift); near ones centimetres
    far = np.linalg.norm(truth, axis=1) / 80.0
    covs = m.covs + (far ** 2 * 9.0)[:, None, None] * np.eye(2)
    m = LandmarkMap(ids=m.ids, means=m.means, covs=covs, signatures=m.signatures,
                    counts=m.counts, robot_id=1, shape_covs=m.shape_covs)
    mo = _drifting_map(rng, transform_points(inverse(T_true), truth), 0.05, 0.5, 0.001,
                       robot_id=2, common=(0.0, 0.0, 0.0),
                       signatures=sig + 0.02 * rng.standard_normal(sig.shape))
    return m, mo, T_true


@pytest.mark.parametrize("seed", range(6))
def test_refined_transform_recovers_known_and_never_worse_than_hypothesis(seed: int) -> None:
    m, mo, T_true = _pair_with_drift(seed)
    cfg = RansacConfig()
    res = ransac_align(m, mo, cfg)
    assert res.success
    err = transform_error(res.T, T_true)
    assert err[:2].max() < 0.1 and err[2] < 0.003
    hyp_pairs = res.supports
    _, c_h = support_cost(m, mo, hyp_pairs, np.asarray(res.T_hypothesis), cfg)
    _, c_r = support_cost(m, mo, hyp_pairs, np.asarray(res.T), cfg)
    assert c_r <= c_h * (1 + 1e-9) + 1e-12
    assert res.supports.shape[0] >= res.score  # the support set never shrinks


def test_refinement_on_absolute_covariances_is_what_shape_fixes() -> None:
    """The same maps without shape covariances weight by the frames' absolute covariances;
    with them the refined transform is at least as close to the truth."""
    errs = {}
    for kind in ("frame", "shape"):
        out = []
        for seed in range(6):
            m, mo, T_true = _pair_with_drift(seed)
            if kind == "frame":
                m, mo = m.with_shape_covs(None), mo.with_shape_covs(None)
            res = ransac_align(m, mo)
            out.append(np.linalg.norm(transform_points(res.T, mo.means)
                                      - transform_points(T_true, mo.means), axis=1).mean())
        errs[kind] = np.mean(out)
    assert errs["shape"] <= errs["frame"] + 1e-3


@pytest.mark.parametrize("seed", range(20))
def test_refinement_never_worse_than_hypothesis_with_outliers(seed: int) -> None:
    """Maps with a quarter of their landmarks displaced by up to 1.5 m and overconfident (the
    heavy tail of real data): whatever the refinement and its re-association do, the result
    explains the hypothesis' supports at least as well as the hypothesis, and a rejected
    refinement returns the hypothesis itself."""
    rng = np.random.default_rng(100 + seed)
    pair = make_map_pair(rng, 30, 5, 5, (12.0, -3.0, 0.4), position_sigma_m=0.1)
    m = pair.map_self
    bad = rng.random(len(m)) < 0.25
    means = m.means.copy()
    means[bad] += rng.uniform(-1.5, 1.5, (int(bad.sum()), 2))
    covs = m.covs.copy()
    covs[bad] = 1e-4 * np.eye(2)
    m = LandmarkMap(ids=m.ids, means=means, covs=covs, signatures=m.signatures,
                    counts=m.counts, robot_id=1)
    cfg = RansacConfig()
    res = ransac_align(m, pair.map_other, cfg)
    assert res.success
    hyp = np.asarray(res.T_hypothesis)
    pairs0, _ = nearest_supports(hyp, cKDTree(m.means), pair.map_other.means,
                                 cfg.support_threshold_m)
    _, c_h = support_cost(m, pair.map_other, pairs0, hyp, cfg)
    _, c_r = support_cost(m, pair.map_other, pairs0, np.asarray(res.T), cfg)
    assert c_r <= c_h * (1 + 1e-9) + 1e-12
    if "rejected" in res.reason:
        np.testing.assert_array_equal(res.T, hyp)
    assert transform_error(res.T, pair.T_self_other)[:2].max() < 1.0


def test_support_gate_uses_shape_covariances() -> None:
    """A transform 1.5 m and 0.05 rad off passes the gate of metre-wide absolute covariances
    but not the gate of centimetre shape covariances."""
    m, mo, T_true = _pair_with_drift(0)
    big = np.broadcast_to(9.0 * np.eye(2), m.covs.shape)
    wide_m = LandmarkMap(ids=m.ids, means=m.means, covs=big, signatures=m.signatures,
                         counts=m.counts, robot_id=1, shape_covs=m.shape_covs)
    wide_o = LandmarkMap(ids=mo.ids, means=mo.means, covs=big, signatures=mo.signatures,
                         counts=mo.counts, robot_id=2, shape_covs=mo.shape_covs)
    wrong = T_true + np.array([1.5, 0.0, 0.05])
    pairs = np.stack([np.arange(40), np.arange(40)], axis=1)
    assert not support_check(wide_m, wide_o, wrong, pairs).passed
    assert support_check(wide_m.with_shape_covs(None), wide_o.with_shape_covs(None), wrong,
                         pairs).passed
    assert support_check(wide_m, wide_o, T_true, pairs).passed


# ------------------------------------------------------------------------------------- NEES
def test_both_nees_honest_with_a_known_common_mode_error() -> None:
    """Maps with a common rigid error (drift: 2 m, 0.03 rad) over shape noise of 5 cm: the NEES
    in the map's frame with the frame's covariance and the aligned NEES with the shape
    covariance both average the 2 dof; the aligned NEES with the frame's covariance (what was
    reported before) is far below."""
    rng = np.random.default_rng(5)
    truth = rng.uniform(0, 60, (50, 2))
    frame, shape, wrong = [], [], []
    for _ in range(300):
        m = _drifting_map(rng, truth, 0.05, 2.0, 0.03)
        s = score_map(m, np.arange(50), truth, np.arange(50))
        assert s.aligned_covariance == "shape"
        frame.append(s.nees_mean)
        shape.append(s.nees_aligned_mean)
        wrong.append(score_map(m.with_shape_covs(None), np.arange(50), truth,
                               np.arange(50)).nees_aligned_mean)
    assert 1.7 < np.mean(frame) < 2.3
    assert 1.7 < np.mean(shape) < 2.3
    assert np.mean(wrong) < 0.2


def test_global_map_carries_shape_covariances() -> None:
    """The same map merged as its own follower: every landmark fused from two estimates of
    equal covariance, so its shape covariance is half of one (the gains are 1/2 each) plus
    the placement's small uncertainty; without shape covariances on one side there are none."""
    m, _, _ = _pair_with_drift(1)
    T = np.array([40.0, -40.0, 0.3])
    mo = m.transformed(inverse(T), robot_id=2)
    gm = merge_maps(m, {2: FollowerEntry(mo, T, 1e-6 * np.eye(3))}, MergeConfig(match_ids=True))
    assert gm.map.shape_covs is not None and len(gm) == len(m)
    assert m.shape_covs is not None
    tr_g = np.trace(gm.map.shape_covs, axis1=1, axis2=2)
    tr_m = np.trace(m.shape_covs, axis1=1, axis2=2)
    assert np.all(tr_g >= 0.5 * tr_m * (1 - 1e-9))
    assert np.all(tr_g <= 0.6 * tr_m)
    gm0 = merge_maps(m, {2: FollowerEntry(mo.with_shape_covs(None), T, None)},
                     MergeConfig(match_ids=True))
    assert gm0.map.shape_covs is None


def test_shape_covs_follow_transform_and_subset() -> None:
    m, _, _ = _pair_with_drift(2)
    T = np.array([1.0, 2.0, 0.7])
    mt = m.transformed(T)
    assert mt.shape_covs is not None and m.shape_covs is not None
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s], [s, c]])
    np.testing.assert_allclose(mt.shape_covs, R @ m.shape_covs @ R.T)
    sub = m.subset(np.arange(5))
    np.testing.assert_allclose(sub.shape_covs, m.shape_covs[:5])
    with pytest.raises(InputError, match="shape_covs"):
        m.with_shape_covs(-np.broadcast_to(np.eye(2), m.covs.shape))
