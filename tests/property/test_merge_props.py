"""Property tests of mrslam.merge (seeded, bounded Hypothesis runs)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrslam.align.synthetic import make_map_pair
from mrslam.errors import InputError
from mrslam.geometry import transform_points
from mrslam.merge import (
    GlobalMap,
    MapMerger,
    kalman_fuse,
    merge_into,
    transformed_covariances,
)

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True)
seeds = st.integers(0, 2**32 - 1)
transforms = st.tuples(
    st.floats(-100.0, 100.0), st.floats(-100.0, 100.0), st.floats(-math.pi, math.pi - 1e-9)
)


def random_spd(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    A = rng.standard_normal((n, 2, 2)) * scale
    return A @ np.swapaxes(A, -1, -2) + 1e-3 * scale**2 * np.eye(2)


@SETTINGS
@given(seed=seeds, n=st.integers(1, 20), scale_a=st.floats(0.01, 10.0),
       scale_b=st.floats(0.01, 10.0))
def test_kalman_fusion_is_the_information_form_product(seed, n, scale_a, scale_b):
    rng = np.random.default_rng(seed)
    S_a, S_b = random_spd(rng, n, scale_a), random_spd(rng, n, scale_b)
    p_a, p_b = rng.normal(0, 10, (n, 2)), rng.normal(0, 10, (n, 2))
    p, S = kalman_fuse(p_a, S_a, p_b, S_b)
    I_a, I_b = np.linalg.inv(S_a), np.linalg.inv(S_b)
    S_info = np.linalg.inv(I_a + I_b)
    p_info = (S_info @ ((I_a @ p_a[..., None]) + (I_b @ p_b[..., None])))[..., 0]
    np.testing.assert_allclose(S, S_info, rtol=1e-6, atol=1e-9 * max(scale_a, scale_b) ** 2)
    np.testing.assert_allclose(p, p_info, rtol=1e-6, atol=1e-6)
    # fusion reduces covariance: S_a - S and S_b - S are positive semi-definite
    for S_src in (S_a, S_b):
        eig = np.linalg.eigvalsh(S_src - S)
        assert np.all(eig >= -1e-9 * np.abs(S_src).max())
    np.testing.assert_allclose(S, np.swapaxes(S, -1, -2))


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=seeds, T=transforms, point=st.tuples(st.floats(-30, 30), st.floats(-30, 30)),
       sigma_xy=st.floats(0.0, 0.2), sigma_theta_deg=st.floats(0.0, 1.0),
       scale=st.floats(0.01, 1.0))
def test_transformed_covariances_agree_with_transformed_samples(seed, T, point, sigma_xy,
                                                               sigma_theta_deg, scale):
    """R S R^T (eq. 11 corrected) plus J_T cov_T J_T^T against samples of transform and point."""
    rng = np.random.default_rng(seed)
    S = random_spd(rng, 1, scale)[0]
    cov_T = np.diag([sigma_xy**2, (0.5 * sigma_xy) ** 2, math.radians(sigma_theta_deg) ** 2])
    n = 20000
    pts = rng.multivariate_normal(point, S, size=n)
    Ts = rng.multivariate_normal(T, cov_T, size=n)
    moved = transform_points(Ts, pts)
    C_mc = np.cov(moved.T)
    C = transformed_covariances(T, [point], [S], cov_T)[0]
    L = np.linalg.cholesky(C)
    W = np.linalg.solve(L, np.linalg.solve(L, C_mc).T)
    assert np.allclose(W, np.eye(2), atol=0.1), W
    # without transform uncertainty: exactly the rotated covariance of fixed-T samples
    C0 = transformed_covariances(T, [point], [S])[0]
    C0_mc = np.cov(transform_points(T, pts).T)
    L0 = np.linalg.cholesky(C0)
    W0 = np.linalg.solve(L0, np.linalg.solve(L0, C0_mc).T)
    assert np.allclose(W0, np.eye(2), atol=0.1), W0


@SETTINGS
@given(seed=seeds, n_shared=st.integers(0, 40), n_l=st.integers(0, 20), n_f=st.integers(0, 20),
       T=transforms)
def test_merging_is_idempotent_and_accounts_for_every_landmark(seed, n_shared, n_l, n_f, T):
    rng = np.random.default_rng(seed)
    pair = make_map_pair(rng, n_shared, n_l, n_f, T, position_sigma_m=0.05)
    leader, follower = pair.map_self, pair.map_other
    merger = MapMerger(leader)
    once = merger.update_follower(follower, T, 1e-6 * np.eye(3))
    twice = merger.update_follower(follower, T, 1e-6 * np.eye(3))
    assert once == twice
    functional = merge_into(GlobalMap.from_leader(leader), follower, T, 1e-6 * np.eye(3))
    assert functional == once
    kinds = once.kinds()
    n_fused = kinds.count("fused")
    assert len(once) == len(leader) + len(follower) - n_fused
    # every local landmark appears exactly once in the sources
    for rid, mp in ((leader.robot_id, leader), (follower.robot_id, follower)):
        local = once.local_ids(rid)
        assert sorted(local[local >= 0].tolist()) == sorted(mp.ids.tolist())
    # with the true transform and small noise, duplicates are (nearly all) the shared landmarks;
    # ids are true ids here, so a correct fusion joins equal local ids. Distinct landmarks closer
    # than the 1 m gate with signatures within 0.3 m are occasionally fused at this density.
    fused = [dict(src) for src, k in zip(once.sources, kinds, strict=True) if k == "fused"]
    correct = sum(src[leader.robot_id] == src[follower.robot_id] for src in fused)
    slack = 1 + (n_shared + n_l + n_f) // 10
    assert correct >= n_shared - slack
    assert n_fused - correct <= slack


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=seeds, bad=st.sampled_from(["nan", "asym", "neg", "shape"]))
def test_bad_transform_covariance_is_rejected_and_state_kept(seed, bad):
    rng = np.random.default_rng(seed)
    pair = make_map_pair(rng, 5, 2, 2)
    merger = MapMerger(pair.map_self)
    before = merger.update_follower(pair.map_other, pair.T_self_other)
    C = np.eye(3)
    if bad == "nan":
        C[1, 1] = np.nan
    elif bad == "asym":
        C[0, 1] = 0.5
    elif bad == "neg":
        C[2, 2] = -1.0
    else:
        C = np.eye(2)
    try:
        merger.update_follower(pair.map_other, pair.T_self_other, C)
    except InputError as exc:
        assert "cov_T" in str(exc)
    else:
        raise AssertionError("no InputError")
    assert merger.global_map is before
    assert merger.followers[2].cov_T is None
