"""Issue 23, item 2: when two methods disagree, each is checked on its own evidence before one
vetoes the other; with repeating geometry RANSAC's runner-up margin counts, and the right
transform wins."""

from __future__ import annotations

import numpy as np

from mrslam.align import (
    RansacConfig,
    Rendezvous,
    SelectionConfig,
    observe_rendezvous,
    ransac_align,
    rendezvous_transform,
)
from mrslam.align.synthetic import make_map_pair, repeating_grid_pair
from mrslam.align.verify import rival_evidence, verify_transform
from mrslam.geometry import compose, inverse, transform_error, transform_points
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.merge import MergeConfig
from mrslam.team.leader import Leader

NO_PAIRS = np.zeros((0, 2), np.int64)


def make_map(means, sigs, sigma, robot_id=1, ids=None) -> LandmarkMap:
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    n = means.shape[0]
    return LandmarkMap(ids=np.arange(n) if ids is None else ids, means=means,
                       covs=np.broadcast_to(sigma ** 2 * np.eye(2), (n, 2, 2)).copy(),
                       signatures=np.asarray(sigs, dtype=float), counts=np.ones(n, np.int64),
                       robot_id=robot_id)


def rendezvous_for(T_self_other, pose_self, pose_other_world, rng=None) -> Rendezvous:
    """A rendezvous in m's frame (the world here); the other robot's pose goes into m'."""
    obs = observe_rendezvous(pose_self, pose_other_world, sigma_range_m=0.1,
                             sigma_bearing_rad=np.radians(1.0), rng=rng)
    cov = np.diag([0.01, 0.01, 1e-4])
    return Rendezvous(np.asarray(pose_self, float), compose(inverse(T_self_other),
                                                            pose_other_world), obs, cov, cov)


def _repeating_world():
    """A 6 x 6 grid (4 m) of identical landmarks; the follower sees four columns, one of them
    outside the leader's map, so shifting by a column explains more landmarks than the truth:
    RANSAC's winner is wrong and a distinct hypothesis explains nearly as many (ambiguous)."""
    pair = repeating_grid_pair(np.random.default_rng(0), other_ids=np.arange(100, 124))
    rv = rendezvous_for(pair.T_self_other, np.array([2.0, 2.0, 0.0]), np.array([6.0, 5.0, 2.0]),
                        rng=np.random.default_rng(1))
    return pair.map_self, pair.map_other, pair.T_self_other, rv


def test_ambiguous_ransac_rival_cannot_veto_the_right_transform() -> None:
    m, o, T_true, rv = _repeating_world()
    ransac = ransac_align(m, o, RansacConfig(candidates="within"))
    assert ransac.success and np.linalg.norm(ransac.T[:2] - T_true[:2]) > 2.0  # wrong
    inter = rendezvous_transform(rv)
    assert np.linalg.norm(inter.T[:2] - T_true[:2]) < 1.0
    ok, why = rival_evidence("data_association", ransac, m, o, None)
    assert not ok and "ambiguous" in why
    v = verify_transform(m, o, inter, NO_PAIRS,
                         {"data_association": ransac, "inter_robot": inter})
    assert v.accepted, v.reason
    assert "data_association" in v.reason and "ambiguous" in v.reason


def test_earlier_transform_discredits_a_rival() -> None:
    """A reliable-looking rival that contradicts the pair's earlier transform cannot veto."""
    pair = make_map_pair(np.random.default_rng(3), 20, 5, 5, (10.0, -5.0, 0.5))
    ransac = ransac_align(pair.map_self, pair.map_other)
    assert ransac.success
    ok, _ = rival_evidence("data_association", ransac, pair.map_self, pair.map_other, None)
    assert ok
    wrong_prev = (ransac.T + np.array([3.0, 0.0, 0.2]), 1e-4 * np.eye(3))
    ok, why = rival_evidence("data_association", ransac, pair.map_self, pair.map_other,
                             wrong_prev)
    assert not ok and "earlier transform" in why


def test_reliable_ransac_still_vetoes_a_wrong_unverified_transform() -> None:
    """Unique geometry: RANSAC is right and unambiguous; a wrong robot-robot transform the
    shared landmarks cannot check is refused, and the refusal names both sides."""
    pair = make_map_pair(np.random.default_rng(5), 20, 5, 5, (10.0, -5.0, 0.5))
    ransac = ransac_align(pair.map_self, pair.map_other)
    assert ransac.success and transform_error(ransac.T, pair.T_self_other).max() < 0.05
    T_wrong = pair.T_self_other + np.array([3.0, -2.0, 0.2])
    rv = rendezvous_for(T_wrong, np.array([1.0, 1.0, 0.0]),
                        compose(T_wrong, np.array([3.0, 2.0, 1.0])))
    inter = rendezvous_transform(rv)
    v = verify_transform(pair.map_self, pair.map_other, inter, NO_PAIRS,
                         {"data_association": ransac, "inter_robot": inter})
    assert not v.accepted
    assert "this one:" in v.reason and "data_association: RANSAC reliable" in v.reason


def test_leader_merges_the_right_transform_in_a_repeating_world() -> None:
    """Through the leader (unknown association, the paper's selector: few shared landmarks by
    signature select the robot-robot observation): the ambiguous RANSAC no longer vetoes it, and
    the follower's landmarks land where the truth puts them."""
    m, o, T_true, rv = _repeating_world()
    sel = SelectionConfig(overlap_threshold=100, ransac=RansacConfig(candidates="within"))
    lead = Leader(sel, MergeConfig(), known_ids=False)
    arr = lead.receive(m, o, rv)
    assert arr.accepted, arr.verdict.reason
    assert np.linalg.norm(arr.T[:2] - T_true[:2]) < 1.0
    assert 2 in arr.global_map.robots
    placed = transform_points(arr.T, o.means)
    truth = transform_points(T_true, o.means)
    assert np.median(np.linalg.norm(placed - truth, axis=1)) < 1.0


def test_refusal_with_shape_covariances_records_both_sides() -> None:
    """With enough shared landmarks the shared landmarks decide, and the refusal says what both
    transforms got."""
    pair = make_map_pair(np.random.default_rng(9), 20, 0, 0, (4.0, 1.0, 0.2))
    good = ransac_align(pair.map_self, pair.map_other)
    wrong = rendezvous_transform(rendezvous_for(
        pair.T_self_other + np.array([2.0, 2.0, 0.1]), np.array([0.0, 0.0, 0.0]),
        np.array([3.0, 1.0, 0.5])))
    v = verify_transform(pair.map_self, pair.map_other, wrong, pair.shared,
                         {"data_association": good, "inter_robot": wrong})
    assert not v.accepted and "refused: support" in v.reason
    v2 = verify_transform(pair.map_self, pair.map_other, good, pair.shared,
                          {"data_association": good, "inter_robot": wrong})
    assert v2.accepted and "the landmarks support this one (inter_robot:" in v2.reason
    assert isinstance(pair.map_self, LandmarkMap)
