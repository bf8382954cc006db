"""Property tests of mrslam.align (seeded, bounded Hypothesis runs)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrslam.align import (
    Rendezvous,
    fuse_alignments,
    observe_rendezvous,
    ransac_align,
    rendezvous_model,
    rendezvous_transform,
)
from mrslam.align.synthetic import make_map_pair
from mrslam.errors import InputError
from mrslam.geometry import compose, inverse, transform_points, wrap_angle
from mrslam.maps.landmark_map import LandmarkMap

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True)

seeds = st.integers(0, 2**32 - 1)
transforms = st.tuples(
    st.floats(-100.0, 100.0), st.floats(-100.0, 100.0), st.floats(-math.pi, math.pi - 1e-9)
)
poses = st.tuples(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0), st.floats(-math.pi, math.pi))


def point_error(T_est, T_true, points) -> float:
    """Largest displacement [m] of ``points`` between two transforms."""
    return float(np.max(np.linalg.norm(
        transform_points(T_est, points) - transform_points(T_true, points), axis=1)))


def _pair(seed, n_shared, frac_self, frac_other, T, sigma):
    rng = np.random.default_rng(seed)
    n_self = round(frac_self * n_shared)
    n_other = round(frac_other * n_shared)
    pair = make_map_pair(rng, n_shared, n_self, n_other, T, position_sigma_m=sigma,
                         signature_sigma_m=0.05)
    shared_o = pair.map_other.means[pair.shared[:, 1]]
    return rng, pair, shared_o


@SETTINGS
@given(seed=seeds, n_shared=st.integers(3, 100), frac_self=st.floats(0.0, 0.5),
       frac_other=st.floats(0.0, 0.5), T=transforms, sigma=st.floats(0.01, 0.1))
def test_ransac_aligns_a_moved_noisy_map_back(seed, n_shared, frac_self, frac_other, T, sigma):
    _, pair, shared_o = _pair(seed, n_shared, frac_self, frac_other, T, sigma)
    res = ransac_align(pair.map_self, pair.map_other)
    if n_shared < 5 and not res.success:
        # the paper's minimum-signature candidates can miss one of only 3-4 shared landmarks
        # (about 1 % of draws at 3), leaving fewer than min_supports: a clean failure is allowed
        assert "support" in res.reason and np.all(np.isnan(res.T))
        return
    assert res.success, res.reason
    # each landmark's noise is sigma in both maps: the fitted transform errs by a fraction of
    # sigma * sqrt(2) at the landmarks; 6 sigma * sqrt(2) bounds it with a wide margin
    assert point_error(res.T, pair.T_self_other, shared_o) < 6.0 * sigma * math.sqrt(2.0)
    assert np.all(np.isfinite(res.cov)) and np.all(np.linalg.eigvalsh(res.cov) > 0)


@SETTINGS
@given(seed=seeds, n_shared=st.integers(3, 100), frac_self=st.floats(0.0, 0.5),
       frac_other=st.floats(0.0, 0.5), T=transforms, sigma=st.floats(0.01, 0.1))
def test_fused_aligns_a_moved_noisy_map_back(seed, n_shared, frac_self, frac_other, T, sigma):
    rng, pair, shared_o = _pair(seed, n_shared, frac_self, frac_other, T, sigma)
    T_true = pair.T_self_other
    # a rendezvous near the landmarks, with noisy measurements and pose uncertainty
    c = pair.map_self.means.mean(axis=0)
    p1 = np.array([c[0], c[1], rng.uniform(-math.pi, math.pi)])
    ang = rng.uniform(-math.pi, math.pi)
    p2_w = np.array([c[0] + 8 * math.cos(ang), c[1] + 8 * math.sin(ang), rng.uniform(-3, 3)])
    obs = observe_rendezvous(p1, p2_w, sigma_range_m=0.1, sigma_bearing_rad=math.radians(1.0),
                             rng=rng)
    P = np.diag([0.01, 0.01, 1e-4])
    rv = Rendezvous(p1 + rng.multivariate_normal(np.zeros(3), P),
                    compose(inverse(T_true), p2_w) + rng.multivariate_normal(np.zeros(3), P),
                    obs, P, P)
    v = rendezvous_transform(rv)
    ransac = ransac_align(pair.map_self, pair.map_other)
    # when RANSAC fails, the fused estimate finds its correspondences from the rendezvous prior
    fused = fuse_alignments(pair.map_self, pair.map_other, v, ransac)
    assert fused.success
    assert point_error(fused.T, T_true, shared_o) < 6.0 * sigma * math.sqrt(2.0)
    # the fused covariance is no larger than either source's (information adds up)
    assert np.all(np.diag(fused.cov) <= np.diag(v.cov) * (1 + 1e-9))


@SETTINGS
@given(T_w_m=poses, T_w_o=poses, a=poses, b=poses)
def test_rendezvous_is_exact_for_noise_free_observations(T_w_m, T_w_o, a, b):
    a, b = np.array(a), np.array(b)
    if np.hypot(*(a[:2] - b[:2])) < 0.1:
        b[0] += 1.0
    obs = observe_rendezvous(a, b)
    rv = Rendezvous(compose(inverse(T_w_m), a), compose(inverse(T_w_o), b), obs)
    res = rendezvous_transform(rv)
    T_true = compose(inverse(T_w_m), T_w_o)
    assert np.allclose(res.T[:2], T_true[:2], atol=1e-8)
    assert abs(float(wrap_angle(res.T[2] - T_true[2]))) < 1e-10


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=seeds, a=poses, rng_m=st.floats(1.0, 30.0), direction=st.floats(-math.pi, math.pi),
       heading_b=st.floats(-math.pi, math.pi), T=transforms,
       sigma_xy=st.floats(0.01, 0.3), sigma_phi_deg=st.floats(0.1, 2.0),
       sigma_range=st.floats(0.05, 0.3), sigma_bearing_deg=st.floats(0.1, 2.0))
def test_rendezvous_covariance_agrees_with_monte_carlo(seed, a, rng_m, direction, heading_b, T,
                                                       sigma_xy, sigma_phi_deg, sigma_range,
                                                       sigma_bearing_deg):
    """First-order covariance vs the spread of transforms from noisy observations and poses.

    Robots within the sensor's 30 m range and noise in realistic ranges; standard deviations
    agree within 10 % (plus 5 % of the largest translation one: the second-order curvature of
    bearing noise can dominate a translation direction whose first-order variance is tiny) and
    correlations within 0.1.
    """
    rng = np.random.default_rng(seed)
    a = np.array(a)
    b = np.array([a[0] + rng_m * math.cos(direction), a[1] + rng_m * math.sin(direction),
                  heading_b])
    P = np.diag([sigma_xy**2, sigma_xy**2, math.radians(sigma_phi_deg) ** 2])
    obs = observe_rendezvous(a, b, sigma_range_m=sigma_range,
                             sigma_bearing_rad=math.radians(sigma_bearing_deg))
    rv = Rendezvous(a, compose(inverse(T), b), obs, P, P)
    res = rendezvous_transform(rv)
    z = rng.multivariate_normal(rv.z, rv.z_cov, size=10000, method="eigh")
    d = rendezvous_model(z) - res.T
    d[:, 2] = wrap_angle(d[:, 2])
    C_mc = d.T @ d / len(d)
    sd_mc, sd_an = np.sqrt(np.diag(C_mc)), np.sqrt(np.diag(res.cov))
    slack = np.array([0.05, 0.05, 0.0]) * np.max(sd_an[:2])
    assert np.all(np.abs(sd_mc - sd_an) <= 0.1 * sd_an + slack), (sd_mc, sd_an)
    corr_mc = C_mc / np.outer(sd_mc, sd_mc)
    corr_an = res.cov / np.outer(sd_an, sd_an)
    assert np.allclose(corr_mc, corr_an, atol=0.1), (corr_mc, corr_an)


@settings(max_examples=50, deadline=None, derandomize=True)
@given(seed=seeds, n_m=st.integers(0, 5), n_o=st.integers(0, 5))
def test_ransac_never_crashes_on_tiny_maps(seed, n_m, n_o):
    rng = np.random.default_rng(seed)

    def tiny(n, rid):
        return LandmarkMap(ids=np.arange(n), means=rng.uniform(-3, 3, (n, 2)),
                           covs=np.broadcast_to(0.01 * np.eye(2), (n, 2, 2)).copy(),
                           signatures=rng.uniform(0, 1.5, (n, 2)) * rng.integers(0, 2),
                           counts=np.ones(n, np.int64), robot_id=rid)

    res = ransac_align(tiny(n_m, 1), tiny(n_o, 2))
    assert isinstance(res.success, bool) and res.reason
    if not res.success:
        assert np.all(np.isnan(res.T))
    else:
        assert np.all(np.isfinite(res.T))


@settings(max_examples=30, deadline=None, derandomize=True)
@given(shape=st.sampled_from([(2,), (4,), (3, 1), (1, 3)]),
       bad=st.sampled_from([np.nan, np.inf, -np.inf]))
def test_bad_poses_raise_input_error(shape, bad):
    obs = observe_rendezvous([0, 0, 0], [1, 0, 0])
    try:
        Rendezvous(np.zeros(shape), np.zeros(3), obs)
    except InputError as exc:
        assert "pose_self" in str(exc)
    else:
        raise AssertionError("no InputError")
    try:
        Rendezvous(np.zeros(3), np.array([0.0, bad, 0.0]), obs)
    except InputError as exc:
        assert "pose_other" in str(exc)
    else:
        raise AssertionError("no InputError")
