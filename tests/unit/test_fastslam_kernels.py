"""FastSLAM 2.0's compiled kernels against the NumPy reference path.

From the same filter state, one update (or prediction, or pose estimate) by the compiled
kernels and by the NumPy code must give the same particles, weights, maps and counters, to
rounding, in every branch of the compiled scan: the gate passing, the gate dropping an
outlier, copy-on-write with and without a free list to take blocks from, new landmarks in the
same scan, duplicate ids, signatures, both weightings; and a non-finite observation must be an
error that changes nothing.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrslam.config import FilterConfig, SensorConfig, VehicleConfig
from mrslam.errors import InputError
from mrslam.slam import FastSlam2, FilterNoise
from mrslam.slam.models import h
from mrslam.slam.runner import make_filter

NOISE = FilterNoise(np.diag([0.3**2, math.radians(3) ** 2]),
                    np.diag([0.1**2, math.radians(1) ** 2]), 4.0)
LANDMARKS = np.array([[10.0, 0.0], [0.0, 8.0], [-6.0, -6.0], [7.0, 7.0], [-9.0, 2.0],
                      [3.0, -9.0], [12.0, -4.0], [-3.0, 11.0], [15.0, 6.0], [-12.0, -8.0]])


def _mapped(M: int = 40, seed: int = 3, weighting: str = "sampled", n: int = 6,
            steps: int = 12, resample_threshold: float = 0.75) -> FastSlam2:
    """A filter that has driven a little and mapped the first ``n`` landmarks (NumPy path, so
    that the state does not depend on the code under test)."""
    f = FastSlam2(M, NOISE, np.random.default_rng(seed), weighting=weighting, compiled=False,
                  resample_threshold=resample_threshold)
    rng = np.random.default_rng(seed + 1)
    pose = np.zeros(3)
    for _ in range(steps):
        f.predict_unicycle(1.0, 0.05, 0.1)
        pose = pose + [0.1 * math.cos(pose[2]), 0.1 * math.sin(pose[2]), 0.005]
        z = h(pose, LANDMARKS[:n]) + rng.normal(0, [0.1, math.radians(1)], (n, 2))
        f.update(z, ids=np.arange(n))
    return f


def _pair(f: FastSlam2) -> tuple[FastSlam2, FastSlam2]:
    """Two independent copies of ``f`` (state and generator), NumPy and compiled."""
    a, b = copy.deepcopy(f), copy.deepcopy(f)
    a.compiled, b.compiled = False, True
    return a, b


def _assert_same(a: FastSlam2, b: FastSlam2, atol: float = 1e-9) -> None:
    pa, pb = a.particles, b.particles
    np.testing.assert_allclose(pb.pose, pa.pose, atol=atol, rtol=0)
    np.testing.assert_allclose(pb.pose_cov, pa.pose_cov, atol=atol, rtol=0)
    np.testing.assert_allclose(pb.log_w, pa.log_w, atol=1e3 * atol, rtol=0)
    np.testing.assert_array_equal(pb.n_lm, pa.n_lm)
    C = int(pa.n_lm.max())
    np.testing.assert_allclose(pb.lm_mean[:, :C], pa.lm_mean[:, :C], atol=atol, rtol=0)
    np.testing.assert_allclose(pb.lm_cov[:, :C], pa.lm_cov[:, :C], atol=atol, rtol=0)
    np.testing.assert_allclose(pb.lm_sig[:, :C], pa.lm_sig[:, :C], atol=atol, rtol=0)
    np.testing.assert_array_equal(pb.lm_count[:, :C], pa.lm_count[:, :C])
    np.testing.assert_array_equal(pb.lm_id[:, :C], pa.lm_id[:, :C])
    assert (a.n_gated, a.n_resamples, a._next_tag) == (b.n_gated, b.n_resamples, b._next_tag)
    # the compiled copy-on-write keeps the pool's bookkeeping right: no free block is in use,
    # none is listed twice, and the counts are exact unless a compiled resampling left them
    # to be recounted (a recount then finds the free list complete but for unreferenced blocks)
    free = np.sort(pb._free)
    assert free.size == np.unique(free).size
    assert not np.isin(free, pb._table).any()
    refs = np.bincount(pb._table.ravel(), minlength=pb._refs.size)
    refs[0] = 0
    if pb._refs_exact:
        np.testing.assert_array_equal(pb._refs, refs)
    assert set(free.tolist()) <= set(np.flatnonzero(refs == 0)[1:].tolist())


def _scan(f: FastSlam2, ids: np.ndarray, seed: int, offset: float = 0.0) -> np.ndarray:
    """Observations of ``LANDMARKS[ids]`` from the filter's mean pose."""
    pose = f.pose_estimate()[0]
    rng = np.random.default_rng(seed)
    z = h(pose, LANDMARKS[ids]) + rng.normal(0, [0.1, math.radians(1)], (ids.size, 2))
    z[0, 0] += offset
    return z


def _step_both(f: FastSlam2, ids: np.ndarray, z: np.ndarray, sig: np.ndarray | None = None
               ) -> tuple[FastSlam2, FastSlam2]:
    a, b = _pair(f)
    ia = a.update(z, sig, ids=ids)
    ib = b.update(z, sig, ids=ids)
    assert (ia.n_observations, ia.n_reobserved, ia.n_new, ia.resampled) == (
        ib.n_observations, ib.n_reobserved, ib.n_new, ib.resampled)
    assert ib.n_eff == pytest.approx(ia.n_eff, rel=1e-6)
    return a, b


@pytest.mark.parametrize("weighting", ["sampled", "marginal"])
def test_one_scan_agrees_with_numpy(weighting: str) -> None:
    f = _mapped(weighting=weighting)
    f.predict_unicycle(1.0, 0.05, 0.1)
    for _ in range(3):  # several control steps: a well-conditioned proposal
        f.predict_unicycle(1.0, 0.05, 0.1)
    ids = np.arange(6)
    a, b = _step_both(f, ids, _scan(f, ids, 7))
    _assert_same(a, b)
    np.testing.assert_allclose(b.pose_estimate()[0], a.pose_estimate()[0], atol=1e-12)
    np.testing.assert_allclose(b.pose_estimate()[1], a.pose_estimate()[1], atol=1e-12)


def test_one_scan_after_a_single_control_step_agrees_with_numpy() -> None:
    """One control step per scan: the predicted pose covariance is rank 2 plus 1e-12 I, and
    the two paths still agree from the same state (across many scans rounding is amplified
    by that conditioning, so a long run is compared statistically, not here)."""
    f = _mapped(steps=20)
    f.predict_unicycle(1.0, 0.05, 0.1)
    ids = np.arange(6)
    a, b = _step_both(f, ids, _scan(f, ids, 8))
    _assert_same(a, b, atol=1e-7)


def test_gated_outlier_new_landmarks_and_duplicates_agree() -> None:
    """A 5 m outlier on a mapped id (the gate drops it), two first sightings and a repeated id
    in one scan."""
    f = _mapped()
    for _ in range(3):
        f.predict_unicycle(1.0, 0.05, 0.1)
    ids = np.array([0, 1, 2, 3, 4, 5, 6, 7, 2])
    z = _scan(f, ids, 9, offset=5.0)
    a, b = _step_both(f, ids, z)
    assert a.n_gated == b.n_gated == 1
    _assert_same(a, b)


def test_signatures_and_resampling_agree() -> None:
    f = _mapped(resample_threshold=1.0)  # resample every scan
    for _ in range(3):
        f.predict_unicycle(1.0, 0.05, 0.1)
    ids = np.arange(6)
    sig = np.random.default_rng(2).uniform(0.2, 2.0, (6, 2))
    a, b = _step_both(f, ids, _scan(f, ids, 10), sig)
    assert b.particles.has_signatures
    _assert_same(a, b)


def test_copy_on_write_when_the_free_list_runs_out() -> None:
    """Right after resampling every block is shared; with an empty free list the compiled scan
    grows the pool and goes on, to the same result."""
    f = _mapped(resample_threshold=1.0)
    ps = f.particles
    ps._free = ps._free[:0]
    for _ in range(3):
        f.predict_unicycle(1.0, 0.05, 0.1)
    ids = np.arange(6)
    a, b = _step_both(f, ids, _scan(f, ids, 11))
    _assert_same(a, b)
    assert b.particles.pool_blocks > ps.pool_blocks


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10**6), n_steps=st.integers(1, 6), n_obs=st.integers(1, 10),
       M=st.sampled_from([1, 7, 40]))
def test_random_timings_and_scans_agree(seed: int, n_steps: int, n_obs: int, M: int) -> None:
    """Any number of control steps before a scan of any subset of the landmarks (re-observed
    and new, in any order): the compiled update equals the NumPy one."""
    rng = np.random.default_rng(seed)
    f = _mapped(M=M, seed=seed % 1000, n=int(rng.integers(1, 8)))
    for _ in range(n_steps):
        f.predict_unicycle(float(rng.uniform(0, 2)), float(rng.normal(0, 0.2)), 0.1)
    ids = rng.permutation(LANDMARKS.shape[0])[:n_obs]
    z = _scan(f, ids, seed)
    a, b = _step_both(f, ids, z)
    _assert_same(a, b, atol=1e-6 if n_steps == 1 else 1e-9)


def test_prediction_and_pose_estimate_agree() -> None:
    f = _mapped()
    a, b = _pair(f)
    for fi in (a, b):
        fi.predict_unicycle(np.array([1.0, 1.2, 0.8]), np.array([0.1, -0.2, 0.05]), 0.1)
        fi.predict(2.0, 0.1, 0.025)
    _assert_same(a, b, atol=1e-12)
    for x, y in zip(a.pose_estimate(), b.pose_estimate(), strict=True):
        np.testing.assert_allclose(y, x, atol=1e-12)


def test_non_finite_observation_is_an_error_that_changes_nothing() -> None:
    f = _mapped()
    f.predict_unicycle(1.0, 0.05, 0.1)
    before = copy.deepcopy(f)
    ids = np.arange(6)
    z = _scan(f, ids, 12)
    z[3, 1] = np.nan
    with pytest.raises(InputError, match="NaN or infinite"):
        f.update(z, ids=ids)
    _assert_same(before, f, atol=0.0)
    with pytest.raises(InputError, match="NaN or infinite"), np.errstate(invalid="ignore"):
        f.predict_unicycle(float("inf"), 0.0, 0.1)
    _assert_same(before, f, atol=0.0)


def test_deep_copied_filter_evolves_as_the_original() -> None:
    """``copy.deepcopy`` of a filter (as these tests use) gives an independent filter whose
    copy-on-write writes land in its own pool: it evolves exactly as the original."""
    f = _mapped(resample_threshold=1.0)
    f.particles.lm_mean  # noqa: B018 - fills the pool's cached block views
    g = copy.deepcopy(f)
    ids = np.arange(6)
    z = _scan(f, ids, 13, offset=5.0)
    for fi in (f, g):
        fi.compiled = False
        fi.predict_unicycle(1.0, 0.05, 0.1)
        fi.update(z, ids=ids)
    _assert_same(f, g, atol=0.0)


def test_config_selects_the_numpy_path() -> None:
    rng = np.random.default_rng(0)
    est = make_filter(FilterConfig(compiled=False), VehicleConfig(), SensorConfig(), rng)
    assert isinstance(est, FastSlam2) and not est.compiled
    assert make_filter(FilterConfig(), VehicleConfig(), SensorConfig(), rng).compiled


def test_landmarks_mapped_at_once_are_stored_near_their_neighbours() -> None:
    """A first scan of a 32 x 32 grid of landmarks: slots follow the Morton order of where the
    landmarks are, so the 8 nearest landmarks of a place share few storage blocks (in id order
    they span three grid rows: 4.5 blocks on average), and each id still maps to its own
    landmark."""
    from mrslam.slam.particles import BLOCK

    g = np.stack(np.meshgrid(np.arange(32.0), np.arange(32.0)), -1).reshape(-1, 2) * 4.0 - 62.0
    f = FastSlam2(5, NOISE, np.random.default_rng(0))
    f.update(h(np.zeros(3), g), ids=np.arange(g.shape[0]))
    ps = f.particles
    slot_of = f._slot_of_id
    np.testing.assert_allclose(ps.lm_mean[0, [slot_of[i] for i in range(g.shape[0])]], g,
                               atol=1e-3)  # (the first scan's pose is sampled, 1e-6 from 0)
    rng = np.random.default_rng(1)
    blocks = []
    for p in rng.uniform(-50, 50, (40, 2)):
        near = np.argsort(np.hypot(*(g - p).T))[:8]
        blocks.append(len({slot_of[int(i)] // BLOCK for i in near}))
    assert np.mean(blocks) < 3.5
