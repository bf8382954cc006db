"""PythonRobotics' FastSLAM 2.0 scenario (its 8 landmarks, its noise, every landmark in view,
known association, one control step per scan) through mrslam's filter: no failure, and an
estimate far better than dead reckoning."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from mrslam.maps import max_weight_map
from mrslam.motion.unicycle import unicycle_f
from mrslam.sim.circle import FILTER_OBS_COV, FILTER_ODOM_COV, circle_stream
from mrslam.slam import FastSlam2, FilterNoise


@pytest.mark.parametrize(("seed", "relinearise"), [(0, False), (1, False), (2, False), (0, True)])
def test_circle_scenario_one_step_per_scan(caplog, seed, relinearise):
    s = circle_stream(seed)
    f = FastSlam2(50, FilterNoise(FILTER_ODOM_COV, FILTER_OBS_COV, 1.0),
                  np.random.default_rng(seed), relinearise=relinearise)
    est = np.empty_like(s.truth)
    dr = np.empty_like(s.truth)
    x_dr = np.zeros(3)
    with caplog.at_level(logging.WARNING, logger="mrslam.slam.fastslam2"):
        for t, ((v, w), (z, ids)) in enumerate(zip(s.odometry, s.scans, strict=True)):
            f.predict_unicycle(v, w, s.dt_s)
            f.update(z, ids=ids)
            est[t] = f.pose_estimate()[0]
            x_dr = unicycle_f(x_dr, v, w, s.dt_s)
            dr[t] = x_dr
    assert not caplog.records
    rmse = float(np.sqrt(np.mean(np.sum((est[:, :2] - s.truth[:, :2]) ** 2, axis=1))))
    rmse_dr = float(np.sqrt(np.mean(np.sum((dr[:, :2] - s.truth[:, :2]) ** 2, axis=1))))
    assert rmse < 1.0
    assert rmse < 0.5 * rmse_dr
    m = max_weight_map(f.particles)
    np.testing.assert_array_equal(m.ids, np.arange(8))
    assert float(np.max(np.linalg.norm(m.means - s.landmarks, axis=1))) < 2.0


@pytest.mark.slow
def test_default_proposal_never_fails_over_100_seeds(caplog):
    """Issue 15's target: the default proposal at PythonRobotics' M = 100 runs all 100 seeds of
    its scenario without an exception, a non-finite estimate or a dropped particle."""
    noise = FilterNoise(FILTER_ODOM_COV, FILTER_OBS_COV, 1.0)
    worst = 0.0
    with caplog.at_level(logging.WARNING, logger="mrslam.slam.fastslam2"):
        for seed in range(100):
            s = circle_stream(seed)
            f = FastSlam2(100, noise, np.random.default_rng(seed + 1000))
            sq = 0.0
            for t, ((v, w), (z, ids)) in enumerate(zip(s.odometry, s.scans, strict=True)):
                f.predict_unicycle(v, w, s.dt_s)
                f.update(z, ids=ids)
                est = f.pose_estimate()[0]
                assert np.all(np.isfinite(est)), (seed, t)
                sq += float(np.sum((est[:2] - s.truth[t, :2]) ** 2))
            worst = max(worst, math.sqrt(sq / len(s.scans)))
    assert not caplog.records
    assert worst < 3.0
