"""Metrics in their own frame and after the SE(2) fit to the truth."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrslam.geometry import compose, inverse, transform_covariances, transform_points
from mrslam.maps import LandmarkMap
from mrslam.scoring.metrics import score_map, trajectory_errors


def _map(means: np.ndarray, covs: np.ndarray) -> LandmarkMap:
    n = len(means)
    return LandmarkMap(ids=np.arange(n), means=means, covs=covs, signatures=np.zeros((n, 2)),
                       counts=np.ones(n, np.int64))


@settings(max_examples=30, deadline=None)
@given(x=st.floats(-50, 50), y=st.floats(-50, 50), th=st.floats(-3.1, 3.1),
       seed=st.integers(0, 10_000))
def test_aligned_map_metrics_recover_a_rigid_offset_exactly(x: float, y: float, th: float,
                                                            seed: int) -> None:
    rng = np.random.default_rng(seed)
    truth = rng.uniform(-40, 40, (12, 2))
    noise = rng.normal(0.0, 0.2, (12, 2))
    covs = np.tile(np.diag([0.04, 0.09]), (12, 1, 1))
    exact = score_map(_map(truth + noise, covs), np.arange(12), truth, np.arange(12))
    # the same map seen in a frame offset by T: own-frame error grows, aligned is unchanged
    T_map_truth = np.array([x, y, th])
    moved = _map(transform_points(T_map_truth, truth + noise),
                 transform_covariances(T_map_truth, covs))
    s = score_map(moved, np.arange(12), truth, np.arange(12))
    np.testing.assert_allclose(s.rmse_aligned_m, exact.rmse_aligned_m, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(s.nees_aligned_mean, exact.nees_aligned_mean, rtol=1e-9)
    assert s.rmse_aligned_m <= exact.rmse_m + 1e-12  # the fit never makes it worse
    # without noise the aligned error is zero and the fit is the inverse offset
    clean = score_map(_map(transform_points(T_map_truth, truth), covs), np.arange(12), truth,
                      np.arange(12))
    assert clean.rmse_aligned_m < 1e-9
    np.testing.assert_allclose(compose(np.array(clean.T_truth_map), T_map_truth), 0.0,
                               atol=1e-9)


def test_trajectory_errors_own_frame_and_aligned() -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0, 20, 200)
    truth = np.column_stack([10 * np.cos(t / 5), 5 * np.sin(t / 3), t / 7])
    T = np.array([3.0, -2.0, 0.4])
    est = compose(T, truth)
    e = trajectory_errors(est, truth)
    assert e["ate_rmse_m"] < 1e-9
    assert e["pose_rmse_m"] > 1.0
    noisy = est + np.column_stack([rng.normal(0, 0.1, (200, 2)), np.zeros(200)])
    e2 = trajectory_errors(noisy, truth)
    d = transform_points(inverse(T), noisy[:, :2]) - truth[:, :2]
    assert e2["ate_rmse_m"] <= float(np.sqrt(np.mean(np.sum(d * d, 1)))) + 1e-12


def test_mapped_twice_counts_entries_one_landmark_would_explain() -> None:
    """No truth: a tree mapped again 0.2 m off with its width (sigma 0.3 m) is counted; one as
    near but 0.5 m wider, or 3 m away, is another tree; three copies of one count two."""
    from mrslam.scoring.metrics import mapped_twice

    means = np.array([[0.0, 0.0], [0.2, 0.0], [10.0, 0.0], [10.2, 0.1], [20.0, 0.0],
                      [23.0, 0.0], [30.0, 0.0], [30.1, 0.0], [30.0, 0.15]])
    widths = np.array([0.4, 0.42, 0.4, 0.9, 0.5, 0.5, 0.6, 0.6, 0.62])
    n = means.shape[0]
    m = LandmarkMap(ids=np.arange(n), means=means,
                    covs=np.broadcast_to(np.eye(2) * 0.3**2, (n, 2, 2)).copy(),
                    signatures=np.stack([widths, np.zeros(n)], axis=1),
                    counts=np.ones(n, np.int64))
    assert mapped_twice(m, 0.2) == 1 + 2  # (0, 1), and 7 and 8 copies of 6
    # the gauge-free covariances decide where the map has them: tight shapes, no pair
    tight = m.with_shape_covs(np.broadcast_to(np.eye(2) * 0.01**2, (n, 2, 2)).copy())
    assert mapped_twice(tight, 0.2) == 0
    assert mapped_twice(m.subset(np.array([True] + [False] * (n - 1))), 0.2) == 0
