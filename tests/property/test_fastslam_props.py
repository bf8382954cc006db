"""Property tests of the FastSLAM 2.0 proposal: stable for any control/scan timing."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrslam.slam import FastSlam2, FilterNoise
from mrslam.slam.association import Matches as _Matches
from mrslam.slam.models import H_m, H_x, h

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True)
LANDMARKS = np.array([[10.0, -2.0], [15.0, 10.0], [15.0, 15.0], [10.0, 20.0],
                      [3.0, 15.0], [-5.0, 20.0], [-5.0, 5.0], [-10.0, 15.0]])


def _noise(sd_v, sd_w, sd_r, sd_b):
    return FilterNoise(np.diag([sd_v, sd_w]) ** 2, np.diag([sd_r, sd_b]) ** 2, 1.0)


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


timings = st.lists(st.integers(1, 6), min_size=5, max_size=30)  # control steps before each scan


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), steps=timings, dt=st.floats(0.01, 0.5),
       v=st.floats(0.0, 2.0), sd_v=st.floats(0.01, 2.0), sd_w=st.floats(1e-3, 0.5),
       sd_r=st.floats(0.05, 3.0), sd_b=st.floats(1e-3, 0.3), unicycle=st.booleans(),
       relinearise=st.booleans())
def test_filter_never_fails_for_any_timing(seed, steps, dt, v, sd_v, sd_w, sd_r, sd_b,
                                           unicycle, relinearise):
    rng = np.random.default_rng(seed)
    f = FastSlam2(20, _noise(sd_v, sd_w, sd_r, sd_b), np.random.default_rng(seed),
                  relinearise=relinearise)
    pose = np.zeros(3)
    records = _Records()
    logging.getLogger("mrslam.slam.fastslam2").addHandler(records)
    for n in steps:
        for _ in range(n):
            w = 0.1
            pose = pose + dt * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])
            if unicycle:
                f.predict_unicycle(v + sd_v * rng.standard_normal(),
                                   w + sd_w * rng.standard_normal(), dt)
            else:
                f.predict(v + sd_v * rng.standard_normal(), 0.0, dt)
        z = h(pose, LANDMARKS) + rng.standard_normal((8, 2)) * [sd_r, sd_b]
        f.update(z, ids=np.arange(8))
        ps = f.particles
        assert np.all(np.isfinite(ps.pose))
        assert np.all(np.isfinite(ps.log_w))
        assert math.isclose(float(ps.weights.sum()), 1.0, rel_tol=1e-9)
    logging.getLogger("mrslam.slam.fastslam2").removeHandler(records)
    # well-posed data: no particle is ever dropped for a numerical failure
    assert not records.messages


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 8), log_scale=st.floats(-10.0, 0.0),
       rank2=st.booleans())
def test_batch_proposal_equals_dense_covariance_form(seed, k, log_scale, rank2):
    """The square-root information update equals the textbook covariance form
    ``P - P H^T (H P H^T + Sf)^-1 H P`` for ill-conditioned priors (rank 2 plus 1e-12 I, the
    prior after one control step) and is positive semi-definite."""
    rng = np.random.default_rng(seed)
    M = 4
    f = FastSlam2(M, _noise(0.5, 0.2, 0.5, 0.05), np.random.default_rng(seed))
    ps = f.particles
    ps.ensure_capacity(k)
    ps.pose[:] = rng.normal(0, 1, (M, 3))
    A = rng.normal(0, 1, (M, 3, 3 if not rank2 else 2)) * 10**log_scale
    ps.pose_cov = A @ np.swapaxes(A, 1, 2) + 1e-12 * np.eye(3)
    lm = ps.pose[:, None, :2] + rng.uniform(2, 15, (M, k, 1)) * np.stack(
        [np.cos(rng.uniform(0, 6.3, (M, k))), np.sin(rng.uniform(0, 6.3, (M, k)))], -1)
    B = rng.normal(0, 0.3, (M, k, 2, 2))
    lm_cov = B @ np.swapaxes(B, -1, -2) + 0.01 * np.eye(2)
    rows, slots = np.divmod(np.arange(M * k), k)
    ps.scatter(rows, slots, {"mean": lm.reshape(-1, 2), "cov": lm_cov.reshape(-1, 2, 2)})
    z = h(ps.pose[:, None], lm)[0] + rng.normal(0, 0.1, (k, 2))
    matches = _Matches(True, z, np.zeros((k, 2)), np.arange(k), None)
    xv, Pv, _ = f._proposal_batch(matches)
    R = f.noise.range_bearing_cov
    for m in range(M):
        P0 = ps.pose_cov[m]
        Hx = np.concatenate([H_x(ps.pose[m], lm[m, i]) for i in range(k)])
        S = Hx @ P0 @ Hx.T
        for i in range(k):
            Hm = H_m(ps.pose[m], lm[m, i])
            S[2 * i:2 * i + 2, 2 * i:2 * i + 2] += Hm @ lm_cov[m, i] @ Hm.T + R
        G = P0 @ Hx.T @ np.linalg.inv(S)
        v = (z - h(ps.pose[m], lm[m])).copy()
        v[:, 1] = (v[:, 1] + np.pi) % (2 * np.pi) - np.pi
        P_ref = P0 - G @ Hx @ P0
        scale = np.abs(P0).max()
        np.testing.assert_allclose(Pv[m], P_ref, atol=1e-7 * scale + 1e-15)
        np.testing.assert_allclose(xv[m], ps.pose[m] + G @ v.ravel(),
                                   atol=1e-6 * math.sqrt(scale) + 1e-9)
        assert np.linalg.eigvalsh(Pv[m]).min() >= -1e-12 * scale


def test_non_finite_particle_gets_zero_weight_and_is_resampled_away(caplog):
    f = FastSlam2(10, _noise(0.3, 0.05, 0.2, 0.02), np.random.default_rng(0))
    z = h(np.zeros(3), LANDMARKS)
    f.update(z, ids=np.arange(8))
    f.predict_unicycle(1.0, 0.1, 0.1)
    f.particles.pose_cov[3] = np.nan
    with caplog.at_level(logging.WARNING, logger="mrslam.slam.fastslam2"):
        info = f.update(h(np.array([0.1, 0.0, 0.01]), LANDMARKS), ids=np.arange(8))
    assert any("non-finite" in r.getMessage() for r in caplog.records)
    assert info.resampled
    ps = f.particles
    assert np.all(np.isfinite(ps.pose)) and np.all(np.isfinite(ps.lm_mean[:, :8]))
    assert np.all(np.isfinite(ps.log_w))


@pytest.mark.parametrize("relinearise", [False, True])
def test_every_particle_failing_resets_weights_without_raising(caplog, relinearise):
    f = FastSlam2(5, _noise(0.3, 0.05, 0.2, 0.02), np.random.default_rng(0),
                  relinearise=relinearise)
    f.update(h(np.zeros(3), LANDMARKS), ids=np.arange(8))
    f.particles.pose_cov[:] = np.nan
    with caplog.at_level(logging.WARNING, logger="mrslam.slam.fastslam2"):
        f.update(h(np.zeros(3), LANDMARKS), ids=np.arange(8))
    assert any("no particle" in r.getMessage() for r in caplog.records)
    np.testing.assert_allclose(f.particles.weights, 0.2)
    assert np.all(np.isfinite(f.particles.pose))


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 8), log_scale=st.floats(-6.0, 0.0),
       probability=st.floats(0.5, 0.9999))
def test_known_gate_equals_dense_innovation_covariance(seed, k, log_scale, probability):
    """The entrywise gate of known-id re-observations equals the weight-fraction rule on the
    dense ``S = H_x Pv H_x^T + H_m P H_m^T + R`` per particle and observation."""
    rng = np.random.default_rng(seed)
    M = 6
    f = FastSlam2(M, _noise(0.5, 0.2, 0.5, 0.05), np.random.default_rng(seed),
                  known_gate_probability=probability)
    ps = f.particles
    ps.ensure_capacity(k)
    ps.pose[:] = rng.normal(0, 1, (M, 3))
    A = rng.normal(0, 1, (M, 3, 3)) * 10**log_scale
    ps.pose_cov = A @ np.swapaxes(A, 1, 2) + 1e-12 * np.eye(3)
    ps.log_w = np.log(rng.dirichlet(np.ones(M)))
    lm = ps.pose[:, None, :2] + rng.uniform(2, 15, (M, k, 1)) * np.stack(
        [np.cos(rng.uniform(0, 6.3, (M, k))), np.sin(rng.uniform(0, 6.3, (M, k)))], -1)
    B = rng.normal(0, 0.3, (M, k, 2, 2))
    lm_cov = B @ np.swapaxes(B, -1, -2) + 0.01 * np.eye(2)
    rows, slots = np.divmod(np.arange(M * k), k)
    ps.scatter(rows, slots, {"mean": lm.reshape(-1, 2), "cov": lm_cov.reshape(-1, 2, 2)})
    # observations near particle 0's prediction, a few of them far off
    z = h(ps.pose[0], lm[0]) + rng.normal(0, 0.3, (k, 2)) * rng.choice([1.0, 20.0], (k, 1))
    keep = f._gate_known(_Matches(True, z, np.zeros((k, 2)), np.arange(k), None))
    R = f.noise.range_bearing_cov
    nis = np.empty((M, k))
    for m in range(M):
        for i in range(k):
            Hx, Hm = H_x(ps.pose[m], lm[m, i]), H_m(ps.pose[m], lm[m, i])
            S = Hx @ ps.pose_cov[m] @ Hx.T + Hm @ lm_cov[m, i] @ Hm.T + R
            v = z[i] - h(ps.pose[m], lm[m, i])
            v[1] = (v[1] + np.pi) % (2 * np.pi) - np.pi
            nis[m, i] = v @ np.linalg.solve(S, v)
    inside = ps.weights @ (nis < -2.0 * math.log1p(-probability))
    # entries within rounding of the gate may go either way
    gate = -2.0 * math.log1p(-probability)
    if np.any(np.abs(nis - gate) < 1e-6 * gate) or np.any(np.abs(inside - 0.5) < 1e-9):
        return
    expected = inside >= 0.5 if np.any(inside >= 0.5) else np.ones(k, bool)
    np.testing.assert_array_equal(keep, expected)
