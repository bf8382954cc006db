"""Unit tests of mrslam.merge: eq. 10-13, duplicates, sources, and the no-double-counting merger."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from mrslam.align import AssociationConfig
from mrslam.align.synthetic import make_map_pair
from mrslam.errors import InputError, MergeError
from mrslam.geometry import inverse, rot, transform_points
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.merge import (
    FollowerEntry,
    GlobalMap,
    MapMerger,
    MergeConfig,
    kalman_fuse,
    merge_into,
    merge_maps,
    point_jacobian,
    transformed_covariances,
)


def make_map(means, sigs=None, sigma=0.1, robot_id=1, ids=None, counts=None) -> LandmarkMap:
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    n = means.shape[0]
    return LandmarkMap(
        ids=np.arange(n) if ids is None else ids,
        means=means,
        covs=np.broadcast_to(sigma**2 * np.eye(2), (n, 2, 2)).copy(),
        signatures=np.ones((n, 2)) if sigs is None else np.asarray(sigs, dtype=float),
        counts=np.ones(n, np.int64) if counts is None else counts,
        robot_id=robot_id,
    )


def test_kalman_fuse_matches_scalar_formula() -> None:
    p, S = kalman_fuse([[0.0, 0.0]], [np.eye(2)], [[2.0, 4.0]], [3.0 * np.eye(2)])
    # K = 1/4: p = (0.5, 1.0), S = 3/4
    np.testing.assert_allclose(p, [[0.5, 1.0]])
    np.testing.assert_allclose(S, [0.75 * np.eye(2)])
    p0, S0 = kalman_fuse(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)),
                         np.zeros((0, 2, 2)))
    assert p0.shape == (0, 2) and S0.shape == (0, 2, 2)


def test_covariance_rotation_direction_eq11() -> None:
    """Eq. 11 corrected: R S R^T, checked by transforming samples (NOTES.md)."""
    rng = np.random.default_rng(0)
    S = np.array([[4.0, 0.0], [0.0, 0.01]])  # long along x in the follower frame
    T = np.array([1.0, 2.0, np.pi / 2])
    pts = rng.multivariate_normal([3.0, 1.0], S, size=20000)
    moved = transform_points(T, pts)
    C_mc = np.cov(moved.T)
    C = transformed_covariances(T, [[3.0, 1.0]], [S])[0]
    np.testing.assert_allclose(C, rot(T[2]) @ S @ rot(T[2]).T)
    np.testing.assert_allclose(C_mc, C, atol=0.1)
    assert C[1, 1] > 3.0  # now long along y


def test_point_jacobian_matches_numerical() -> None:
    T = np.array([1.0, -2.0, 0.7])
    p = np.array([[3.0, 4.0], [-1.0, 0.5]])
    J = point_jacobian(T, p)
    h = 1e-7
    for k in range(3):
        dT = np.zeros(3)
        dT[k] = h
        num = (transform_points(T + dT, p) - transform_points(T - dT, p)) / (2 * h)
        np.testing.assert_allclose(J[:, :, k], num, atol=1e-6)


def test_merge_two_maps_duplicates_sources_and_kinds() -> None:
    T = np.array([10.0, 5.0, 0.5])
    world = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0], [20.0, 20.0], [-20.0, 3.0]])
    leader = make_map(world[:4], ids=np.array([100, 101, 102, 103]), robot_id=1)
    # follower sees landmarks 0, 1, 2 and 4 (not 3), in its own frame, with different ids
    fw = np.concatenate([world[:3], world[4:]])
    follower = make_map(transform_points(inverse(T), fw), ids=np.array([7, 8, 9, 10]),
                        robot_id=2, sigma=0.2)
    gm = merge_into(GlobalMap.from_leader(leader), follower, T)
    assert len(gm) == 5
    assert gm.kinds() == ("fused", "fused", "fused", "leader_only", "follower_only")
    assert dict(gm.sources[0]) == {1: 100, 2: 7}
    assert dict(gm.sources[4]) == {2: 10}
    np.testing.assert_array_equal(gm.local_ids(2), [7, 8, 9, -1, 10])
    np.testing.assert_array_equal(gm.map.ids, np.arange(5))
    assert gm.robots == (1, 2)
    np.testing.assert_allclose(gm.map.means, np.concatenate([world[:4], world[4:]]), atol=1e-9)
    # fused covariance: 0.01 and 0.04 -> 0.008 (isotropic, rotation-invariant)
    np.testing.assert_allclose(gm.map.covs[0], 0.008 * np.eye(2), atol=1e-12)
    np.testing.assert_allclose(gm.map.covs[3], 0.01 * np.eye(2))
    np.testing.assert_array_equal(gm.map.counts, [2, 2, 2, 1, 1])
    with pytest.raises(TypeError):
        gm.sources[0][3] = 1  # type: ignore[index]


def test_signature_and_gate_prevent_false_duplicates() -> None:
    leader = make_map([[0.0, 0.0]], sigs=[[1.0, 1.0]])
    follower = make_map([[0.5, 0.0]], sigs=[[1.8, 1.0]], robot_id=2)
    gm = merge_into(GlobalMap.from_leader(leader), follower, np.zeros(3))
    assert gm.kinds() == ("leader_only", "follower_only")
    # same signature, 0.5 m apart: the Euclidean gate (1 m) fuses, the Mahalanobis gate
    # (sigma 0.01 each) does not
    follower = make_map([[0.5, 0.0]], robot_id=2, sigma=0.01)
    leader = make_map([[0.0, 0.0]], sigma=0.01)
    assert len(merge_into(GlobalMap.from_leader(leader), follower, np.zeros(3))) == 1
    cfg = MergeConfig(association=AssociationConfig(gate="mahalanobis"))
    assert len(merge_into(GlobalMap.from_leader(leader), follower, np.zeros(3), None, cfg)) == 2


def test_one_to_one_assignment() -> None:
    leader = make_map([[0.0, 0.0], [1.2, 0.0]])
    follower = make_map([[0.1, 0.0], [0.4, 0.0]], robot_id=2)
    gm = merge_into(GlobalMap.from_leader(leader), follower, np.zeros(3))
    # Hungarian: 0<-0 (0.1) and 1<-1 (0.8) rather than leaving one unmatched
    assert gm.kinds() == ("fused", "fused")
    cfg = MergeConfig(association=AssociationConfig(assignment="mutual_nearest"))
    gm = merge_into(GlobalMap.from_leader(leader), follower, np.zeros(3), None, cfg)
    assert Counter(gm.kinds()) == Counter({"fused": 1, "leader_only": 1, "follower_only": 1})


def test_transform_uncertainty_inflates_covariances() -> None:
    leader = make_map([[0.0, 0.0]], sigma=0.1)
    follower = make_map([[30.0, 0.0]], robot_id=2, sigma=0.1)
    T = np.array([-30.0, 0.0, 0.0])
    cov_T = np.diag([0.0, 0.0, 1e-4])
    gm_plain = merge_into(GlobalMap.from_leader(leader), follower, T, cov_T,
                          MergeConfig(inflate_transform_uncertainty=False))
    gm_infl = merge_into(GlobalMap.from_leader(leader), follower, T, cov_T)
    # the rotation uncertainty adds (30 m)^2 * 1e-4 = 0.09 m^2 along y
    S_f = 0.01 * np.eye(2) + np.diag([0.0, 0.09])
    S_exp = 0.01 * np.eye(2) - 0.01 * np.eye(2) @ np.linalg.inv(0.01 * np.eye(2) + S_f) * 0.01
    np.testing.assert_allclose(gm_infl.map.covs[0], S_exp, atol=1e-12)
    np.testing.assert_allclose(gm_plain.map.covs[0], 0.005 * np.eye(2), atol=1e-12)


def test_merge_into_rejects_repeat_and_bad_inputs() -> None:
    leader = make_map([[0.0, 0.0], [1.0, 1.0]])
    follower = make_map([[0.0, 0.0]], robot_id=2)
    gm = merge_into(GlobalMap.from_leader(leader), follower, np.zeros(3))
    with pytest.raises(MergeError, match="twice"):
        merge_into(gm, follower, np.zeros(3))
    with pytest.raises(MergeError, match="robot 1"):
        merge_into(gm, make_map([[0.0, 0.0]], robot_id=1), np.zeros(3))
    g0 = GlobalMap.from_leader(leader)
    with pytest.raises(InputError, match="T_leader_follower: contains NaN"):
        merge_into(g0, follower, [0.0, np.nan, 0.0])
    with pytest.raises(InputError, match="T_leader_follower: expected shape"):
        merge_into(g0, follower, [0.0, 0.0])
    with pytest.raises(InputError, match="cov_T: covariance is not positive semi-definite"):
        merge_into(g0, follower, np.zeros(3), -np.eye(3))
    with pytest.raises(InputError, match="cov_T: expected shape"):
        merge_into(g0, follower, np.zeros(3), np.eye(2))
    with pytest.raises(InputError, match="follower: expected a LandmarkMap"):
        merge_into(g0, "map", np.zeros(3))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="global_map"):
        merge_into(leader, follower, np.zeros(3))  # type: ignore[arg-type]


def _team(seed: int):
    rng = np.random.default_rng(seed)
    p2 = make_map_pair(rng, 15, 5, 5, (20.0, -3.0, 1.0), other_robot_id=2)
    p3 = make_map_pair(rng, 10, 0, 8, (-5.0, 8.0, -2.0), other_robot_id=3)
    return p2.map_self, p2, p3


def test_merger_is_idempotent_and_replaces_latest() -> None:
    leader, p2, _ = _team(0)
    merger = MapMerger(leader)
    once = merger.update_follower(p2.map_other, p2.T_self_other, 1e-4 * np.eye(3))
    twice = merger.update_follower(p2.map_other, p2.T_self_other, 1e-4 * np.eye(3))
    assert once == twice
    # a newer follower map replaces the old one: its evidence is not added on top
    newer = p2.map_other.subset(np.arange(len(p2.map_other) - 3))
    gm_new = merger.update_follower(newer, p2.T_self_other, 1e-4 * np.eye(3))
    fresh = MapMerger(leader)
    assert gm_new == fresh.update_follower(newer, p2.T_self_other, 1e-4 * np.eye(3))
    assert gm_new != once


def test_merger_deterministic_order_by_robot_id() -> None:
    leader, p2, p3 = _team(1)
    a = MapMerger(leader)
    a.update_follower(p2.map_other, p2.T_self_other)
    ga = a.update_follower(p3.map_other, p3.T_self_other)
    b = MapMerger(leader)
    b.update_follower(p3.map_other, p3.T_self_other)
    gb = b.update_follower(p2.map_other, p2.T_self_other)
    assert ga == gb
    assert ga.robots == (1, 2, 3)
    assert set(a.followers) == {2, 3}
    entries = {2: FollowerEntry(p2.map_other, p2.T_self_other),
               3: FollowerEntry(p3.map_other, p3.T_self_other)}
    assert merge_maps(leader, entries) == ga


def test_followers_fuse_with_each_other() -> None:
    leader = make_map([[0.0, 0.0]], robot_id=1)
    f2 = make_map([[50.0, 50.0]], robot_id=2, ids=np.array([5]))
    f3 = make_map([[50.1, 50.0]], robot_id=3, ids=np.array([9]))
    merger = MapMerger(leader)
    merger.update_follower(f3, np.zeros(3))
    gm = merger.update_follower(f2, np.zeros(3))
    assert gm.kinds() == ("leader_only", "fused")
    assert dict(gm.sources[1]) == {2: 5, 3: 9}


def test_rejected_update_leaves_state_unchanged() -> None:
    leader, p2, _ = _team(2)
    merger = MapMerger(leader)
    before = merger.update_follower(p2.map_other, p2.T_self_other)
    entry_before = merger.followers[2]
    with pytest.raises(InputError):
        merger.update_follower(p2.map_other.transformed(np.zeros(3)), [np.inf, 0.0, 0.0])
    with pytest.raises(InputError):
        merger.update_follower(p2.map_other, p2.T_self_other, np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="leader"):
        merger.update_follower(leader, np.zeros(3))
    with pytest.raises(InputError, match="robot_id"):
        merger.update_leader(p2.map_other)
    with pytest.raises(InputError, match="no follower 9"):
        merger.remove_follower(9)
    assert merger.global_map is before
    assert merger.followers[2] is entry_before and set(merger.followers) == {2}
    assert merger.remove_follower(2) == GlobalMap.from_leader(leader)
    with pytest.raises(TypeError):
        merger.followers[5] = entry_before  # type: ignore[index]


def test_merge_maps_rejects_inconsistent_keys() -> None:
    leader, p2, _ = _team(3)
    with pytest.raises(InputError, match="robot_id 2"):
        merge_maps(leader, {4: FollowerEntry(p2.map_other, p2.T_self_other)})
    with pytest.raises(InputError, match="is the leader"):
        merge_maps(leader, {1: FollowerEntry(leader, np.zeros(3))})
    with pytest.raises(InputError, match="expected FollowerEntry"):
        merge_maps(leader, {2: (p2.map_other, p2.T_self_other)})  # type: ignore[dict-item]


def test_empty_maps_merge() -> None:
    leader = LandmarkMap.empty(1)
    f = make_map([[1.0, 2.0]], robot_id=2)
    gm = merge_into(GlobalMap.from_leader(leader), f, np.array([1.0, 0.0, 0.0]))
    assert gm.kinds() == ("follower_only",)
    np.testing.assert_allclose(gm.map.means, [[2.0, 2.0]])
    gm2 = merge_into(GlobalMap.from_leader(f), LandmarkMap.empty(3), np.zeros(3))
    assert len(gm2) == 1


def test_match_ids_fuses_same_id_within_their_covariances() -> None:
    """Known ids: a follower landmark 3 m from the leader's same-id landmark, both with sigma 2 m,
    is fused (one entry per id); the distance gate alone would have made it a duplicate."""
    leader = make_map([[0, 0], [10, 0], [0, 10]], ids=np.array([4, 7, 9]), sigma=2.0)
    follower = make_map([[3, 0], [10, 0.1], [20, 20]], ids=np.array([4, 7, 11]), robot_id=2,
                        sigma=2.0)
    by_distance = merge_maps(leader, {2: FollowerEntry(follower, np.zeros(3))},
                             MergeConfig(association=AssociationConfig(gate="euclidean")))
    by_id = merge_maps(leader, {2: FollowerEntry(follower, np.zeros(3))},
                       MergeConfig(match_ids=True))
    assert len(by_distance) == 5
    assert len(by_id) == 4
    local = [sorted(set(s.values())) for s in by_id.sources]
    assert local == [[4], [7], [9], [11]]
    np.testing.assert_allclose(by_id.map.means[0], [1.5, 0.0], atol=1e-9)
    assert by_id.outliers == ()


def test_match_ids_gates_a_same_id_landmark_beyond_its_covariances() -> None:
    """Known ids, sigma 0.1 m: the same-id landmark 3 m off is an outlier (recorded, neither
    fused nor added); the one 0.1 m off is fused; without the gate both are fused."""
    leader = make_map([[0, 0], [10, 0], [0, 10]], ids=np.array([4, 7, 9]))
    follower = make_map([[3, 0], [10, 0.1], [20, 20]], ids=np.array([4, 7, 11]), robot_id=2)
    gm = merge_maps(leader, {2: FollowerEntry(follower, np.zeros(3))},
                    MergeConfig(match_ids=True))
    assert len(gm) == 4
    np.testing.assert_allclose(gm.map.means[0], [0.0, 0.0])  # the leader's alone
    assert dict(gm.sources[0]) == {1: 4}
    assert dict(gm.sources[1]) == {1: 7, 2: 7}
    assert len(gm.outliers) == 1
    o = gm.outliers[0]
    assert (o.robot_id, o.local_id, o.global_index) == (2, 4, 0)
    assert o.distance_m == pytest.approx(3.0)
    assert o.d2 == pytest.approx(9.0 / 0.02)
    # the written global map keeps the refused landmark (a merge never drops one silently)
    from mrslam.io.folders import global_map_from_dict, global_map_to_dict

    back = global_map_from_dict(json.loads(json.dumps(global_map_to_dict(gm))))
    assert back == gm and back.outliers == gm.outliers
    ungated = merge_maps(leader, {2: FollowerEntry(follower, np.zeros(3))},
                         MergeConfig(match_ids=True, outlier_gate_probability=None))
    np.testing.assert_allclose(ungated.map.means[0], [1.5, 0.0], atol=1e-9)
    assert ungated.outliers == ()


def _random_covs(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(0.0, 0.3, (n, 2, 2))
    return A @ np.swapaxes(A, 1, 2) + 0.01 * np.eye(2)


def test_covariance_intersection_minimises_the_determinant_in_closed_form() -> None:
    from mrslam.merge import covariance_intersection

    rng = np.random.default_rng(7)
    Sa, Sb = _random_covs(rng, 50), _random_covs(rng, 50)
    pa, pb = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    p, S = covariance_intersection(pa, Sa, pb, Sb)
    Ia, Ib = np.linalg.inv(Sa), np.linalg.inv(Sb)
    grid = np.linspace(0.0, 1.0, 2001)
    dets = np.array([np.linalg.det(np.linalg.inv(w * Ia + (1 - w) * Ib)) for w in grid])
    # the closed-form weight is the best one on a fine grid, and never worse than either input
    assert np.all(np.linalg.det(S) <= dets.min(axis=0) * (1 + 1e-6))
    assert np.all(np.linalg.det(S) <= np.minimum(np.linalg.det(Sa), np.linalg.det(Sb)) + 1e-15)
    # the mean is the information-weighted mean under that weight
    w = grid[np.argmin(dets, axis=0)]
    info = w[:, None, None] * Ia + (1 - w)[:, None, None] * Ib
    rhs = w[:, None] * np.einsum("nij,nj->ni", Ia, pa) + (1 - w)[:, None] * np.einsum(
        "nij,nj->ni", Ib, pb)
    np.testing.assert_allclose(p, np.linalg.solve(info, rhs[..., None])[..., 0], atol=2e-3)


def test_covariance_intersection_does_not_count_the_same_evidence_twice() -> None:
    from mrslam.merge import covariance_intersection, kalman_fuse

    S = np.array([[[0.04, 0.01], [0.01, 0.02]]])
    p = np.array([[1.0, 2.0]])
    _, S_kf = kalman_fuse(p, S, p, S)
    p_ci, S_ci = covariance_intersection(p, S, p, S)
    np.testing.assert_allclose(S_kf, S / 2)  # Kalman: as if it were new evidence
    np.testing.assert_allclose(S_ci, S)  # CI: the same estimate twice is that estimate
    np.testing.assert_allclose(p_ci, p)


def test_equal_weight_intersection_scales_by_the_robots_fused_and_keeps_the_means() -> None:
    from mrslam.merge import equal_weight_intersection

    leader = make_map([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]], sigma=0.1, robot_id=1)
    f2 = make_map([[0.02, 0.0], [1.0, 0.03]], sigma=0.1, robot_id=2)
    f3 = make_map([[0.0, -0.01], [5.0, 5.0]], sigma=0.2, robot_id=3, ids=np.array([0, 7]))
    gm = GlobalMap.from_leader(leader)
    for f in (f2, f3):
        gm = merge_into(gm, f, np.zeros(3), config=MergeConfig(match_ids=True))
    ci = equal_weight_intersection(gm)
    n = np.array([len(s) for s in gm.sources])
    assert n.tolist() == [3, 2, 1, 1]
    np.testing.assert_allclose(ci.map.means, gm.map.means)
    np.testing.assert_allclose(ci.map.covs, gm.map.covs * n[:, None, None])
    # the same map fused with itself n times is that map again (no evidence counted twice)
    same = merge_into(GlobalMap.from_leader(leader), make_map(leader.means, robot_id=2),
                      np.zeros(3), config=MergeConfig(match_ids=True))
    np.testing.assert_allclose(equal_weight_intersection(same).map.covs, leader.covs)
