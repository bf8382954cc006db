"""FastSLAM 2.0's spurious-landmark drop (unknown association, ``drop_misses``): a landmark
made from one detection is removed once it has been in view unmatched, real landmarks seen
again are kept, and removal keeps every particle's landmarks dense and its own (copy-on-write
blocks shared after resampling are not disturbed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrslam.config import FilterConfig
from mrslam.errors import InputError
from mrslam.maps import combined_map
from mrslam.slam import FastSlam2, FilterNoise, ParticleSet
from mrslam.slam.models import h

NOISE = FilterNoise(np.diag([0.3**2, math.radians(3) ** 2]),
                    np.diag([0.1**2, math.radians(1) ** 2]), 4.0)
REAL = np.array([[10.0, 0.0], [10.0, 8.0]])


def _drive(f: FastSlam2, spurious_xy: tuple[float, float], scans: int = 30,
           spurious_at: int = 5) -> None:
    """The robot stands at the origin facing +x and sees the two REAL landmarks every scan;
    one scan also has a detection at ``spurious_xy`` that never comes again."""
    rng = np.random.default_rng(1)
    pose = np.zeros(3)
    for t in range(scans):
        f.predict(0.0, 0.0, 0.1)
        lm = REAL if t != spurious_at else np.vstack([REAL, spurious_xy])
        z = h(pose, lm) + rng.standard_normal((len(lm), 2)) * [0.1, math.radians(1)]
        f.update(z, np.zeros((len(lm), 2)))


def _assert_dense_and_distinct(ps: ParticleSet) -> None:
    ids, counts = ps.lm_id, ps.lm_count
    for m in range(ps.n_particles):
        n = int(ps.n_lm[m])
        assert np.all(counts[m, :n] >= 1)
        assert np.unique(ids[m, :n]).size == n


def test_a_detection_seen_once_is_dropped_after_it_was_in_view_unmatched() -> None:
    f = FastSlam2(20, NOISE, np.random.default_rng(0), association="unknown", drop_misses=3,
                  view_range_m=30.0, view_half_angle_rad=math.radians(90.0))
    _drive(f, (6.0, -4.0))
    ps = f.particles
    # the two trees are kept in every particle, with every observation of them
    assert np.all(ps.n_lm == 2)
    assert np.all(np.sort(ps.lm_count[:, :2], axis=1) >= 29)
    m = combined_map(ps, "moment_matched")
    assert len(m) == 2
    np.testing.assert_allclose(m.means[np.argsort(m.means[:, 1])], REAL, atol=0.3)
    # dropped three scans after it was seen, in every particle
    assert f.n_dropped == 20 and f.counters()["landmarks_dropped"] == 20
    _assert_dense_and_distinct(ps)

    # without the drop it stays, as a third landmark
    g = FastSlam2(20, NOISE, np.random.default_rng(0), association="unknown")
    _drive(g, (6.0, -4.0))
    assert np.all(g.particles.n_lm == 3)


def test_it_stays_until_the_misses_reach_the_count() -> None:
    # seen at scan 5, in view with no observation near it from scan 6 on: drop_misses = 3
    # removes it at scan 8, not before
    f = FastSlam2(10, NOISE, np.random.default_rng(0), association="unknown", drop_misses=3,
                  view_range_m=30.0)
    _drive(f, (6.0, -4.0), scans=8)
    assert np.all(f.particles.n_lm == 3) and f.n_dropped == 0
    assert np.all(np.sort(f.particles.lm_miss[:, :3], axis=1)[:, -1] == 2)
    _drive(f, (6.0, -4.0), scans=1, spurious_at=-1)
    assert np.all(f.particles.n_lm == 2) and f.n_dropped == 10


def test_a_landmark_out_of_view_is_not_counted_as_missed() -> None:
    # behind the robot (outside a 90-degree half field of view), or beyond the view range
    for xy, half, rng_m in (((-6.0, -4.0), 90.0, 30.0), ((6.0, -4.0), 180.0, 5.0)):
        f = FastSlam2(10, NOISE, np.random.default_rng(0), association="unknown",
                      drop_misses=1, view_range_m=rng_m,
                      view_half_angle_rad=math.radians(half))
        _drive(f, xy)
        assert np.all(f.particles.n_lm == 3) and f.n_dropped == 0


def _filled_set(rng: np.random.Generator, M: int = 6, C: int = 37) -> ParticleSet:
    ps = ParticleSet.create(M, capacity=C)
    n = rng.integers(C // 2, C + 1, M)
    ps.n_lm = n.astype(np.int64)
    ps.lm_mean = rng.normal(size=(M, ps.capacity, 2))
    ps.lm_id = np.tile(np.arange(ps.capacity), (M, 1)) + 1000 * np.arange(M)[:, None]
    ps.lm_count = rng.integers(1, 9, (M, ps.capacity))
    # share blocks between particles, as a resampling does
    ps.resample(rng.integers(0, M, M))
    return ps


@pytest.mark.parametrize("seed", range(6))
def test_removal_keeps_each_particles_other_landmarks_whole_and_dense(seed: int) -> None:
    rng = np.random.default_rng(seed)
    ps = _filled_set(rng)
    before = {f: getattr(ps, f"lm_{f}").copy() for f in ("mean", "id", "count")}
    n0 = ps.n_lm.copy()
    rows, slots = [], []
    for m in range(ps.n_particles):
        k = int(rng.integers(0, n0[m] + 1))
        s = rng.choice(n0[m], k, replace=False)
        rows += [m] * k
        slots += s.tolist()
    rr, ss = np.array(rows, np.int64), np.array(slots, np.int64)
    ps.remove_landmarks(rr, ss)
    for m in range(ps.n_particles):
        gone = set(ss[rr == m].tolist())
        keep = [s for s in range(n0[m]) if s not in gone]
        assert ps.n_lm[m] == len(keep)
        n = len(keep)
        # the kept landmarks, each with its own fields, in slots 0..n-1
        want = {int(before["id"][m, s]): (tuple(before["mean"][m, s]), before["count"][m, s])
                for s in keep}
        have = {int(ps.lm_id[m, s]): (tuple(ps.lm_mean[m, s]), ps.lm_count[m, s])
                for s in range(n)}
        assert have == want
    _assert_dense_and_distinct(ps)


def test_removing_nothing_changes_nothing_and_bad_slots_are_refused() -> None:
    ps = _filled_set(np.random.default_rng(0))
    mean = ps.lm_mean.copy()
    ps.remove_landmarks(np.zeros(0, np.int64), np.zeros(0, np.int64))
    np.testing.assert_array_equal(ps.lm_mean, mean)
    with pytest.raises(ValueError, match="beyond"):
        ps.remove_landmarks(np.array([0]), np.array([int(ps.n_lm[0])]))


def test_the_drop_is_checked() -> None:
    with pytest.raises(InputError, match="drop_misses"):
        FastSlam2(5, NOISE, np.random.default_rng(0), drop_misses=2)  # known association
    with pytest.raises(InputError, match="drop_misses"):
        FastSlam2(5, NOISE, np.random.default_rng(0), association="unknown", drop_misses=-1)
    with pytest.raises(InputError, match="view_range_m"):
        FastSlam2(5, NOISE, np.random.default_rng(0), association="unknown", drop_misses=2,
                  view_range_m=0.0)
    with pytest.raises(ValueError, match="drop_misses"):
        FilterConfig(drop_misses=2)
