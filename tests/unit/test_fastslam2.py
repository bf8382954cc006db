"""FastSLAM 2.0: the vectorised filter against a plain per-particle reference, resampling,
map combination, growth of storage and input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrslam.errors import InputError
from mrslam.maps import combined_map, max_weight_map
from mrslam.slam import FastSlam2, FilterNoise, ParticleSet, systematic_resample
from mrslam.slam.models import H_m, H_x, h
from mrslam.slam.particles import BLOCK

NOISE = FilterNoise(np.diag([0.3**2, math.radians(3) ** 2]),
                    np.diag([0.1**2, math.radians(1) ** 2]), 4.0)


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def gauss_logpdf(v, S):
    return float(-0.5 * v @ np.linalg.solve(S, v) - 0.5 * np.log(np.linalg.det(2 * np.pi * S)))


class ReferenceFastSlam2:
    """Plain per-particle FastSLAM 2.0 (known association), Bailey's structure, dict landmarks."""

    def __init__(self, M, noise, rng, relinearise):
        self.M, self.noise, self.rng, self.relin = M, noise, rng, relinearise
        self.particles = [{"x": np.zeros(3), "P": np.eye(3) * 1e-12, "w": 1.0 / M, "lm": {}}
                          for _ in range(M)]

    def predict(self, V, G, dt):
        WB = self.noise.wheelbase_m
        for p in self.particles:
            x = p["x"]
            a = G + x[2]
            Fx = np.array([[1, 0, -V * dt * np.sin(a)], [0, 1, V * dt * np.cos(a)], [0, 0, 1]])
            Fu = np.array([[dt * np.cos(a), -V * dt * np.sin(a)],
                           [dt * np.sin(a), V * dt * np.cos(a)],
                           [dt * np.sin(G) / WB, V * dt * np.cos(G) / WB]])
            p["P"] = Fx @ p["P"] @ Fx.T + Fu @ self.noise.motion_cov @ Fu.T
            p["x"] = np.array([x[0] + V * dt * np.cos(a), x[1] + V * dt * np.sin(a),
                               wrap(x[2] + V * dt * np.sin(G) / WB)])

    def update(self, z, ids):
        R = self.noise.range_bearing_cov
        eps = self.rng.standard_normal((self.M, 3))
        for m, p in enumerate(self.particles):
            x0, P0 = p["x"].copy(), p["P"].copy()
            x, P = x0.copy(), P0.copy()
            known = [k for k, i in enumerate(ids) if i in p["lm"]]
            for k in known:  # sequential EKF update of the pose, one landmark at a time
                mu, Pf = p["lm"][ids[k]]
                lin = x if self.relin else x0
                Hx, Hm = H_x(lin, mu), H_m(lin, mu)
                Sf = Hm @ Pf @ Hm.T + R
                S = Hx @ P @ Hx.T + Sf
                K = P @ Hx.T @ np.linalg.inv(S)
                v = z[k] - h(lin, mu) - (Hx @ (x - lin) if not self.relin else 0.0)
                v[1] = wrap(v[1])
                x = x + K @ v
                P = P - K @ Hx @ P
            P = 0.5 * (P + P.T)
            L = np.linalg.cholesky(P + np.eye(3) * 1e-12)
            xs = x + L @ eps[m]
            xs[2] = wrap(xs[2])
            like = 0.0
            for k in known:
                mu, Pf = p["lm"][ids[k]]
                Hm = H_m(xs, mu)
                S = Hm @ Pf @ Hm.T + R
                v = z[k] - h(xs, mu)
                v[1] = wrap(v[1])
                like += gauss_logpdf(v, S)
                W = Pf @ Hm.T @ np.linalg.inv(S)
                p["lm"][ids[k]] = (mu + W @ v, Pf - W @ S @ W.T)
            d0 = xs - x0
            d0[2] = wrap(d0[2])
            dq = xs - x
            dq[2] = wrap(dq[2])
            prior = gauss_logpdf(d0, P0 + np.eye(3) * 1e-12)
            prop = gauss_logpdf(dq, P + np.eye(3) * 1e-12)
            p["w"] *= np.exp(like + prior - prop)
            p["x"], p["P"] = xs, np.eye(3) * 1e-12
            for k, i in enumerate(ids):
                if i not in p["lm"]:
                    r, b = z[k]
                    a = b + xs[2]
                    Gz = np.array([[np.cos(a), -r * np.sin(a)], [np.sin(a), r * np.cos(a)]])
                    p["lm"][i] = (xs[:2] + r * np.array([np.cos(a), np.sin(a)]), Gz @ R @ Gz.T)
        w = np.array([p["w"] for p in self.particles])
        w /= w.sum()
        for p, wi in zip(self.particles, w, strict=True):
            p["w"] = wi
        if 1.0 / np.sum(w**2) < 0.75 * self.M:
            c = np.cumsum(w)
            c[-1] = 1.0
            pos = (self.rng.random() + np.arange(self.M)) / self.M
            idx = np.searchsorted(c, pos, side="right")
            self.particles = [{"x": self.particles[i]["x"].copy(),
                               "P": self.particles[i]["P"].copy(), "w": 1.0 / self.M,
                               "lm": {k: (a.copy(), b.copy())
                                      for k, (a, b) in self.particles[i]["lm"].items()}}
                              for i in idx]


def _scenario(seed=3, steps=120):
    rng = np.random.default_rng(seed)
    lm = rng.uniform(-20, 20, size=(8, 2)) + [10, 0]
    pose = np.zeros(3)
    out = []
    for t in range(steps):
        V, G = 3.0, 0.15 * np.sin(t / 15)
        a = G + pose[2]
        pose = np.array([pose[0] + V * 0.025 * np.cos(a), pose[1] + V * 0.025 * np.sin(a),
                         wrap(pose[2] + V * 0.025 * np.sin(G) / 4.0)])
        Vn, Gn = V + 0.3 * rng.standard_normal(), G + math.radians(3) * rng.standard_normal()
        scan = None
        if t % 4 == 3:
            zz = h(pose, lm)
            vis = np.flatnonzero(zz[:, 0] < 25)
            z = zz[vis] + rng.standard_normal((vis.size, 2)) * [0.1, math.radians(1)]
            scan = (z, vis)
        out.append((Vn, Gn, scan))
    return out


@pytest.mark.parametrize("relinearise", [False, True])
def test_vectorised_filter_agrees_with_per_particle_reference(relinearise):
    M = 12
    fast = FastSlam2(M, NOISE, np.random.default_rng(7), relinearise=relinearise)
    ref = ReferenceFastSlam2(M, NOISE, np.random.default_rng(7), relinearise)
    for V, G, scan in _scenario():
        fast.predict(V, G, 0.025)
        ref.predict(V, G, 0.025)
        if scan is not None:
            z, ids = scan
            fast.update(z, np.zeros((len(ids), 2)), ids)
            ref.update(z, list(ids))
    ps = fast.particles
    np.testing.assert_allclose(ps.pose, [p["x"] for p in ref.particles], atol=1e-8)
    np.testing.assert_allclose(ps.weights, [p["w"] for p in ref.particles], rtol=1e-6,
                               atol=1e-10)
    for m, p in enumerate(ref.particles):
        for slot in range(ps.n_lm[m]):
            mu, P = p["lm"][int(ps.lm_id[m, slot])]
            np.testing.assert_allclose(ps.lm_mean[m, slot], mu, atol=1e-8)
            np.testing.assert_allclose(ps.lm_cov[m, slot], P, atol=1e-10)
        assert ps.n_lm[m] == len(p["lm"])


def test_batch_and_relinearised_proposals_are_close():
    runs = {}
    for relin in (False, True):
        f = FastSlam2(50, NOISE, np.random.default_rng(1), relinearise=relin)
        for V, G, scan in _scenario(seed=5, steps=200):
            f.predict(V, G, 0.025)
            if scan is not None:
                f.update(scan[0], np.zeros((len(scan[1]), 2)), scan[1])
        runs[relin] = f.pose_estimate()[0]
    assert np.linalg.norm(runs[False][:2] - runs[True][:2]) < 0.05


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 10.0), min_size=1, max_size=200), st.integers(0, 2**31))
def test_systematic_resample_keeps_index_range(ws, seed):
    w = np.array(ws)
    if w.sum() == 0:
        w[0] = 1.0
    idx = systematic_resample(w, np.random.default_rng(seed))
    assert idx.shape == w.shape
    assert idx.min() >= 0 and idx.max() < w.size
    assert np.all(np.diff(idx) >= 0)
    assert np.all(w[idx] > 0)  # a zero-weight particle is never chosen
    # each particle is copied floor(M w) or ceil(M w) times
    counts = np.bincount(idx, minlength=w.size)
    expected = w / w.sum() * w.size
    assert np.all(counts >= np.floor(expected) - 1) and np.all(counts <= np.ceil(expected) + 1)


def test_resampling_copies_landmarks_and_normalises_weights():
    f = FastSlam2(30, NOISE, np.random.default_rng(2))
    for V, G, scan in _scenario(steps=200):
        f.predict(V, G, 0.025)
        if scan is not None:
            f.update(scan[0], np.zeros((len(scan[1]), 2)), scan[1])
    assert f.n_resamples > 0
    ps = f.particles
    assert abs(ps.weights.sum() - 1.0) < 1e-12
    # resampled particles share landmark blocks; a write to one copies its block first
    assert ps.live_blocks < ps.n_particles * ps.capacity // BLOCK
    before = ps.lm_mean
    with pytest.raises(ValueError, match="read-only"):  # a write into a copy would be lost
        before[0] += 100.0
    mean = ps.lm_mean.copy()
    mean[0] += 100.0
    ps.lm_mean = mean
    np.testing.assert_array_equal(ps.lm_mean[1:], before[1:])
    np.testing.assert_array_equal(ps.lm_mean[0], before[0] + 100.0)
    twin = ps.copy()
    ps.lm_mean = ps.lm_mean - 5.0
    np.testing.assert_array_equal(twin.lm_mean, mean)


def test_copy_on_write_blocks_match_dense_storage():
    """Random resamplings and writes through the block table agree with dense arrays."""
    rng = np.random.default_rng(8)
    M, C = 7, 3 * BLOCK
    ps = ParticleSet.create(M, capacity=C)
    dense = ps.lm_mean.copy()
    for _ in range(40):
        if rng.random() < 0.4:
            idx = np.sort(rng.integers(0, M, M))
            ps.resample(idx)
            dense = dense[idx]
        rows = rng.integers(0, M, 5)
        slots = rng.integers(0, C, 5)
        key = np.unique(rows * C + slots)
        rows, slots = key // C, key % C
        vals = rng.normal(size=(key.size, 2))
        ps.scatter(rows, slots, {"mean": vals})
        dense[rows, slots] = vals
        np.testing.assert_array_equal(ps.lm_mean, dense)
        np.testing.assert_array_equal(ps.gather("mean", rows, slots), vals)
        assert ps.live_blocks <= M * C // BLOCK


def test_block_written_by_all_its_sharers_stays_with_one():
    """Copy-on-write copies a block for all but one of its sharers when all of them write it
    (no copy made only to drop the original), through both write paths."""
    M = 5
    ps = ParticleSet.create(M, capacity=BLOCK)
    ps.scatter(np.arange(M), np.zeros(M, np.int64), {"mean": np.ones((M, 2))})
    ps.resample(np.zeros(M, np.intp))  # every particle shares particle 0's block
    assert ps.live_blocks == 1
    blocks_before = ps.pool_blocks
    vals = np.arange(2.0 * M).reshape(1, M, 2)  # (K, M, 2): one slot in every particle
    ps.scatter_all(np.array([3]), None, {"mean": vals})
    assert ps.live_blocks == M and ps.pool_blocks == blocks_before  # M - 1 copies, reused
    np.testing.assert_array_equal(ps.lm_mean[:, 3], vals[0])
    np.testing.assert_array_equal(ps.lm_mean[:, 0], 1.0)  # the shared content was kept
    ps.resample(np.array([1, 1, 1, 2, 2]))
    ps.scatter(np.array([0, 1, 2]), np.array([5, 5, 5]), {"mean": np.full((3, 2), 7.0)})
    assert ps.live_blocks == 4
    np.testing.assert_array_equal(ps.lm_mean[:3, 5], 7.0)
    np.testing.assert_array_equal(ps.lm_mean[3:, 5], 0.0)


def test_landmark_storage_grows_without_known_count():
    f = FastSlam2(5, NOISE, np.random.default_rng(0))
    assert f.particles.capacity == 16 == 2 * BLOCK
    for k in range(40):
        f.predict(1.0, 0.0, 0.1)
        f.update(np.array([[10.0 + 0.1 * k, 0.01 * k]]), np.array([[0.5, 1.0]]), np.array([k]))
    assert f.particles.capacity >= 40
    assert np.all(f.particles.n_lm == 40)
    m = max_weight_map(f.particles)
    np.testing.assert_array_equal(m.ids, np.arange(40))


def test_combined_maps_of_identical_particles_equal_each_particle():
    rng = np.random.default_rng(4)
    ps = ParticleSet.create(6, capacity=4)
    mu = rng.normal(size=(4, 2))
    A = rng.normal(size=(4, 2, 2))
    P = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(2)
    C = ps.capacity
    ps.lm_mean = np.concatenate([mu, np.zeros((C - 4, 2))])
    ps.lm_cov = np.concatenate([P, np.tile(np.eye(2), (C - 4, 1, 1))])
    ps.lm_sig = [0.5, 1.0]
    ps.lm_count = 3
    ps.lm_id = [4, 1, 7, 2] + [-1] * (C - 4)
    ps.n_lm[:] = 4
    ps.log_w = np.log(rng.dirichlet(np.ones(6)))
    order = np.argsort([4, 1, 7, 2])
    mw = max_weight_map(ps)
    mm = combined_map(ps, "moment_matched")
    np.testing.assert_allclose(mw.means, mu[order])
    np.testing.assert_allclose(mm.means, mu[order])
    np.testing.assert_allclose(mm.covs, P[order], atol=1e-12)
    np.testing.assert_array_equal(mm.ids, [1, 2, 4, 7])
    # the paper's eq. 15 shrinks identical covariances by sum(w^2)
    wp = combined_map(ps, "weighted")
    np.testing.assert_allclose(wp.covs, P[order] * np.sum(ps.weights**2), atol=1e-12)


def test_moment_matched_covariance_includes_spread():
    ps = ParticleSet.create(2, capacity=1)
    ps.scatter(np.array([0, 1]), np.array([0, 0]),
               {"mean": np.array([[0.0, 0.0], [2.0, 0.0]]),
                "cov": np.tile(np.eye(2) * 0.1, (2, 1, 1)),
                "id": np.zeros(2, np.int64), "count": np.ones(2, np.int64)})
    ps.n_lm[:] = 1
    m = combined_map(ps, "moment_matched")
    np.testing.assert_allclose(m.means[0], [1.0, 0.0])
    np.testing.assert_allclose(m.covs[0], [[1.1, 0.0], [0.0, 0.1]])


def test_unknown_association_matches_and_augments():
    f = FastSlam2(20, NOISE, np.random.default_rng(0), association="unknown")
    lm = np.array([[10.0, 0.0], [10.0, 8.0]])
    pose = np.zeros(3)
    rng = np.random.default_rng(1)
    for _ in range(30):
        f.predict(0.0, 0.0, 0.1)
        z = h(pose, lm) + rng.standard_normal((2, 2)) * [0.1, math.radians(1)]
        f.update(z, np.zeros((2, 2)))
    assert np.all(f.particles.n_lm == 2)
    m = max_weight_map(f.particles)
    np.testing.assert_allclose(np.sort(m.means[:, 1]), [0.0, 8.0], atol=0.2)
    assert np.all(m.counts >= 27)  # an observation between the gates is ignored, not mapped


def test_bad_inputs_are_clear_errors():
    with pytest.raises(InputError, match="association"):
        FastSlam2(10, NOISE, np.random.default_rng(0), association="maybe")
    f = FastSlam2(10, NOISE, np.random.default_rng(0))
    with pytest.raises(InputError, match="NaN"):
        f.update(np.array([[np.nan, 0.0]]), None, np.array([0]))
    with pytest.raises(InputError, match="ids"):
        f.update(np.array([[1.0, 0.0]]), None, None)
    with pytest.raises(InputError):
        systematic_resample(np.array([0.0, 0.0]), np.random.default_rng(0))


def test_signature_loop_closure_reidentifies_a_drifted_landmark():
    noise = FilterNoise(NOISE.motion_cov, NOISE.range_bearing_cov, 4.0,
                        signature_cov=np.diag([0.05**2, 0.05**2]))
    f = FastSlam2(10, noise, np.random.default_rng(0), association="unknown")
    sig = np.array([[0.8, 2.1]])
    for _ in range(5):  # map a landmark at (10, 0)
        f.predict(0.0, 0.0, 0.1)
        f.update(np.array([[10.0, 0.0]]), sig)
    assert np.all(f.particles.n_lm == 1)
    # the same landmark seen 3 m off (drift): far outside the pose gates
    f.update(np.array([[10.0, 0.3]]), sig + 0.02)
    assert np.all(f.particles.n_lm == 1)
    assert np.all(f.particles.lm_count[:, 0] == 6)
    # a different signature there is a new landmark
    f.update(np.array([[10.0, 0.3]]), np.array([[1.6, 0.4]]))
    assert np.all(f.particles.n_lm == 2)
    # and without the signature channel the drifted sighting is a new landmark too
    g = FastSlam2(10, noise, np.random.default_rng(0), association="unknown",
                  loop_closure_radius_m=0.0)
    for _ in range(5):
        g.predict(0.0, 0.0, 0.1)
        g.update(np.array([[10.0, 0.0]]), sig)
    g.update(np.array([[10.0, 0.3]]), sig)
    assert np.all(g.particles.n_lm == 2)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 12))
def test_deferred_composed_prediction_equals_sequential_steps(seed, k):
    """Control steps applied together (bicycle_increment) equal one EKF prediction per step;
    the pending mean pose equals the mean pose after applying them."""
    rng = np.random.default_rng(seed)
    M = 5
    f = FastSlam2(M, NOISE, np.random.default_rng(seed))
    ref = ReferenceFastSlam2(M, NOISE, np.random.default_rng(seed), False)
    x0 = rng.normal(0, 5, (M, 3))
    A = rng.normal(0, 0.1, (M, 3, 3))
    P0 = A @ np.swapaxes(A, 1, 2)
    f.particles.pose[:] = x0
    f.particles.pose_cov[:] = P0
    f.particles.log_w[:] = np.log(rng.dirichlet(np.ones(M)))
    for m, p in enumerate(ref.particles):
        p["x"], p["P"] = x0[m].copy(), P0[m].copy()
    w = f.particles.weights
    for _ in range(k):
        V, G, dt = rng.uniform(0, 5), rng.uniform(-0.5, 0.5), rng.uniform(0.01, 0.3)
        f.predict(V, G, dt)
        ref.predict(V, G, dt)
    pending = f.pending_pose_mean(w)
    ps = f.particles  # applies the pending steps
    np.testing.assert_allclose(ps.pose[:, :2], [p["x"][:2] for p in ref.particles], atol=1e-9)
    np.testing.assert_allclose(wrap(ps.pose[:, 2] - [p["x"][2] for p in ref.particles]), 0,
                               atol=1e-12)
    np.testing.assert_allclose(ps.pose_cov, [p["P"] for p in ref.particles], atol=1e-9)
    mean, _ = f.pose_estimate()
    np.testing.assert_allclose(pending[:2], mean[:2], atol=1e-9)
    assert abs(wrap(pending[2] - mean[2])) < 1e-12
def _mapped_filter(gate: float) -> tuple[FastSlam2, np.ndarray, np.ndarray]:
    """A filter that has seen three landmarks ten times from the origin (known ids)."""
    f = FastSlam2(50, NOISE, np.random.default_rng(3), known_gate_probability=gate)
    lm = np.array([[10.0, 0.0], [0.0, 8.0], [-6.0, -6.0]])
    z = np.column_stack([np.hypot(lm[:, 0], lm[:, 1]), np.arctan2(lm[:, 1], lm[:, 0])])
    rng = np.random.default_rng(4)
    for _ in range(10):
        f.update(z + rng.normal(0, [0.1, math.radians(1)], z.shape), ids=np.arange(3))
    return f, lm, z


def test_known_id_outlier_is_gated() -> None:
    """A 5 m range error on a mapped known id is dropped: the landmark and the pose stay put;
    without the gate the same measurement drags the landmark."""
    f, lm, z = _mapped_filter(0.999)
    before = combined_map(f.particles, "max_weight").means.copy()
    bad = z.copy()
    bad[0, 0] += 5.0
    f.update(bad, ids=np.arange(3))
    after = combined_map(f.particles, "max_weight").means
    assert f.n_gated == 1
    assert np.linalg.norm(after[0] - lm[0]) < 0.3
    assert np.linalg.norm(after - before, axis=1).max() < 0.2
    g, _, _ = _mapped_filter(1.0)
    g.update(bad, ids=np.arange(3))
    assert g.n_gated == 0
    assert np.linalg.norm(combined_map(g.particles, "max_weight").means[0] - lm[0]) > 0.4


def test_known_gate_keeps_consistent_measurements() -> None:
    f, _, z = _mapped_filter(0.999)
    f.update(z, ids=np.arange(3))
    assert f.n_gated == 0
    with pytest.raises(InputError, match="known_gate_probability"):
        FastSlam2(5, NOISE, np.random.default_rng(0), known_gate_probability=0.0)


def test_pending_pose_mean_follows_changes_made_through_particles():
    """The cached weighted sums behind pending_pose_mean are dropped when the poses may
    change (a write through ``particles``, an update): the pending mean stays the mean after
    the pending steps."""
    f = FastSlam2(10, NOISE, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    f.particles.pose[:] = rng.normal(0, 1, (10, 3))
    w = f.particles.weights
    f.predict(1.0, 0.1, 0.1)
    first = f.pending_pose_mean(w)
    f.particles.pose[:, 0] += 5.0  # applies the pending step, then moves every particle
    f.predict(1.0, 0.1, 0.1)
    second = f.pending_pose_mean(w)
    f.particles  # noqa: B018 - applies the pending step
    mean, _ = f.pose_estimate()
    np.testing.assert_allclose(second, mean, atol=1e-12)
    assert second[0] > first[0] + 4.0
    f.update(h(f.particles.pose[0], np.array([[5.0, 5.0]])), ids=np.array([0]))
    w = f.particles.weights
    f.predict(2.0, -0.2, 0.1)
    pending = f.pending_pose_mean(w)
    f.particles  # noqa: B018
    np.testing.assert_allclose(pending, f.pose_estimate()[0], atol=1e-12)


def test_block_reference_counts_stay_exact_through_resampling_and_writes():
    """Incremental reference counts after resampling and copy-on-write equal a recount of the
    table, and the free list holds exactly the unreferenced pool blocks."""
    rng = np.random.default_rng(5)
    M, C = 30, 40
    ps = ParticleSet.create(M, capacity=C)
    for _ in range(40):
        rows = rng.integers(0, M, 25)
        slots = rng.integers(0, ps.capacity, 25)
        ps.scatter(rows, slots, {"mean": rng.normal(size=(25, 2))})
        w = rng.dirichlet(np.ones(M) * 0.3)
        ps.resample(systematic_resample(w, rng))
        refs = np.bincount(ps._table.ravel(), minlength=ps._refs.size)
        refs[0] = 0
        np.testing.assert_array_equal(ps._refs, refs)
        free = np.sort(ps._free)
        assert free.size == np.unique(free).size  # no block listed twice
        np.testing.assert_array_equal(free, np.flatnonzero(refs == 0)[1:])


def test_sparse_pool_is_compacted_in_place_without_changing_the_maps():
    """After a first mapping gives every particle its own blocks, resampling leaves most of
    the pool unreferenced; the pool is then compacted (live blocks moved down, arrays shrunk
    in place) and every particle's landmarks, the reference counts and the free list stay
    exact, for the NumPy and the compiled resampling alike."""
    rng = np.random.default_rng(6)
    M, C = 300, 160
    for compiled in (False, True):
        ps = ParticleSet.create(M, capacity=C)
        rows = np.repeat(np.arange(M), C)
        slots = np.tile(np.arange(C), M)
        ps.scatter(rows, slots, {"mean": rng.normal(size=(M * C, 2)),
                                 "count": np.ones(M * C, np.int64)})
        big = ps.pool_blocks
        assert big > 4096
        w = np.zeros(M)
        w[:5] = 0.2  # five ancestors: 95 % of the blocks unreferenced
        dense = ps.lm_mean[np.repeat(np.arange(5), M // 5)]
        if compiled:  # (the filter reclaims when its free list runs out, as here)
            ps.resample_systematic(w, 0.5)
            assert not ps._refs_exact and ps.pool_blocks == big
            ps._recount()
            ps._compact_if_sparse()
        else:
            ps.resample(systematic_resample(w, np.random.default_rng(0)))
        assert ps.pool_blocks < big / 4
        np.testing.assert_array_equal(ps.lm_mean, dense)
        refs = np.bincount(ps._table.ravel(), minlength=ps._refs.size)
        refs[0] = 0
        np.testing.assert_array_equal(ps._refs, refs)
        np.testing.assert_array_equal(np.sort(ps._free), np.flatnonzero(refs == 0)[1:])
        # writes after compaction still copy shared blocks, never write through
        ps.scatter(np.array([0]), np.array([3]), {"mean": np.array([[99.0, 99.0]])})
        assert ps.lm_mean[0, 3, 0] == 99.0 and ps.lm_mean[1, 3, 0] == dense[1, 3, 0]


# ---------------------------------------------------------------------- fast paths
@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 30))
def test_scalar_bicycle_composition_equals_vectorised(seed, k):
    """The scalar composition of a short control run equals :func:`bicycle_increment`."""
    from mrslam.motion.bicycle import _bicycle_increment_scalar, bicycle_increment

    rng = np.random.default_rng(seed)
    steps = [(rng.uniform(0, 5), rng.uniform(-0.5, 0.5), rng.uniform(0.01, 0.3))
             for _ in range(k)]
    A = rng.normal(0, 0.3, (2, 2))
    Q = A @ A.T
    d_ref, S_ref = bicycle_increment(*np.array(steps).T, Q, 2.5)
    d, S = _bicycle_increment_scalar(steps, Q, 2.5)
    np.testing.assert_allclose(d, d_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(S, S_ref, rtol=1e-10, atol=1e-14)
    assert np.array_equal(S, S.T)


@pytest.mark.parametrize("w", [0.0, 1e-6, 0.7, -2.0])
def test_scalar_unicycle_step_equals_vectorised(w):
    from mrslam.motion.unicycle import unicycle_increment

    Q = np.array([[0.04, 0.01], [0.01, 0.09]])
    d, S = unicycle_increment(0.8, w, 0.1, Q)  # scalars: the scalar path
    d_ref, S_ref = unicycle_increment(np.array([0.8]), np.array([w]), np.array([0.1]), Q)
    np.testing.assert_allclose(d, d_ref, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(S, S_ref, rtol=1e-12, atol=1e-18)
    # non-finite scalars take the array path (NaN out, no exception from math)
    with np.errstate(invalid="ignore"):
        assert np.isnan(unicycle_increment(float("nan"), w, 0.1, Q)[0][:2]).all()
        assert np.isnan(unicycle_increment(0.8, float("inf"), 0.1, Q)[0]).any()


def test_row_writes_and_distinct_equal_numpy():
    from mrslam.slam.particles import _distinct, _set_rows

    rng = np.random.default_rng(0)
    for shape in [(50,), (50, 2), (50, 2, 2), (50, BLOCK, 2, 2)]:
        a = rng.normal(size=shape)
        b = a.copy()
        idx = rng.permutation(50)[:17]
        v = rng.normal(size=(17,) + shape[1:])
        _set_rows(a, idx, v)
        b[idx] = v
        assert np.array_equal(a, b)
        _set_rows(a, idx.reshape(1, -1), v[None])  # an index of any shape
        assert np.array_equal(a, b)
        _set_rows(a, idx[:3], 0.5)  # broadcast values
        b[idx[:3]] = 0.5
        assert np.array_equal(a, b)
    x = rng.integers(0, 9, 40)
    assert np.array_equal(_distinct(x), np.unique(x))
    assert _distinct(np.zeros(0, np.int64)).size == 0


def test_pose_covariance_storage_is_a_writable_view():
    ps = ParticleSet.create(4)
    P = np.array([[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 3.0]])
    ps.pose_cov[2] = P  # in place, through the view
    assert np.array_equal(ps.pose_cov_rows()[4], [0.0, 0.0, 0.3, 0.0])
    ps.resample(np.array([2, 2, 0, 1]))
    np.testing.assert_array_equal(ps.pose_cov[0], P)
    np.testing.assert_array_equal(ps.pose_cov[1], P)
    ps.pose_cov = np.eye(3)  # broadcast, copied
    ps.pose_cov[0, 0, 0] = 5.0
    assert ps.pose_cov[1, 0, 0] == 1.0 and ps.pose_cov[0, 0, 0] == 5.0
