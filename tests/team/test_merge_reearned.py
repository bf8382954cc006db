"""Every merge re-earned (issue 23 item 3, issue 26 item 2): a follower's newer map goes in only
under a transform it verifiably supports; a map that contradicts the accepted transform takes
the follower out of the global map until a transform is accepted again; same-id landmarks that
disagree beyond their covariances are outliers; a landmark-fitted transform on fewer than 3
shared landmarks needs a second method."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mrslam.align import AlignmentResult, Rendezvous, SelectionConfig, observe_rendezvous
from mrslam.align.synthetic import make_map_pair
from mrslam.align.verify import verify_transform
from mrslam.geometry import compose, transform_points
from mrslam.maps import LandmarkMap
from mrslam.merge import FollowerEntry, MergeConfig, merge_maps
from mrslam.team.leader import Leader

T_TRUE = np.array([10.0, -5.0, 0.5])
POSE_SELF = np.array([1.0, 2.0, 0.3])
POSE_OTHER = np.array([-2.0, 1.0, -0.4])


def leader(strategy: str = "paper") -> Leader:
    return Leader(SelectionConfig(), MergeConfig(match_ids=True), known_ids=True,
                  strategy=strategy)


def rendezvous(pose_other: np.ndarray = POSE_OTHER) -> Rendezvous:
    obs = observe_rendezvous(POSE_SELF, compose(T_TRUE, POSE_OTHER))
    cov = np.diag([0.01, 0.01, 1e-4])
    return Rendezvous(POSE_SELF, pose_other, obs, cov, cov)


def vague_lie() -> Rendezvous:
    """The follower reports a pose 3 m and 0.2 rad off with a covariance that covers it: the
    robot-robot gate passes it, the inter-robot transform it gives is wrong."""
    rv = rendezvous(POSE_OTHER + np.array([3.0, -2.0, 0.2]))
    return replace(rv, pose_other_cov=np.diag([25.0, 25.0, 0.25]))


def with_means(m: LandmarkMap, means: np.ndarray) -> LandmarkMap:
    return replace(m, means=np.asarray(means, dtype=float))


@pytest.fixture()
def pair():
    return make_map_pair(np.random.default_rng(11), 15, 6, 8, T_TRUE)


def alone(leader_map: LandmarkMap, follower: LandmarkMap | None, T=None, cov=None):
    """The global map of the leader's map with ``follower`` under ``T`` (or the leader alone)."""
    followers = ({} if follower is None
                 else {follower.robot_id: FollowerEntry(follower, T, cov)})
    return merge_maps(leader_map, followers, MergeConfig(match_ids=True))


def test_a_scrambled_map_takes_the_follower_out_until_a_transform_is_accepted(pair) -> None:
    lead = leader("inter_robot")
    first = lead.receive(pair.map_self, pair.map_other, rendezvous())
    assert first.accepted and first.merged and first.global_map.robots == (1, 2)
    rng = np.random.default_rng(3)
    scrambled = with_means(pair.map_other, pair.map_other.means
                           + rng.normal(0.0, 80.0, pair.map_other.means.shape))
    bad = lead.receive(pair.map_self, scrambled, None)
    assert not bad.accepted and not bad.merged
    assert "taken out of the global map" in bad.contribution
    assert 2 in lead.out
    # the global map is the leader's alone: none of the refused landmarks is in it
    assert bad.global_map == alone(pair.map_self, None)
    # the accepted transform is kept as the pair's earlier one
    np.testing.assert_array_equal(bad.T, first.T)
    # a later map that supports the old transform but whose own transform is refused stays out
    again = lead.receive(pair.map_self, pair.map_other, vague_lie())
    assert not again.accepted and not again.merged and again.global_map.robots == (1,)
    # an accepted transform brings the follower back, with its newest map
    back = lead.receive(pair.map_self, pair.map_other, rendezvous())
    assert back.accepted and back.merged and 2 not in lead.out
    assert back.global_map == alone(pair.map_self, pair.map_other, back.T, back.cov)


def test_a_refused_map_that_supports_the_accepted_transform_goes_in_under_it(pair) -> None:
    lead = leader("inter_robot")
    first = lead.receive(pair.map_self, pair.map_other, rendezvous())
    assert first.accepted
    # a newer map (one landmark more, as a robot's map grows) with a wrong robot-robot pose:
    # its inter-robot transform is refused, yet its shared landmarks verify the accepted one
    m = pair.map_other
    grown = LandmarkMap(ids=np.append(m.ids, 999), means=np.vstack([m.means, [[4.0, 4.0]]]),
                        covs=np.concatenate([m.covs, m.covs[:1]]),
                        signatures=np.vstack([m.signatures, m.signatures[:1]]),
                        counts=np.append(m.counts, 1), robot_id=2)
    arr = lead.receive(pair.map_self, grown, vague_lie())
    assert not arr.accepted and arr.merged
    assert "supports the accepted transform" in arr.contribution
    assert arr.global_map == alone(pair.map_self, grown, first.T, first.cov)


def test_a_refused_map_with_too_little_shared_is_not_merged(pair) -> None:
    lead = leader()
    first = lead.receive(pair.map_self, pair.map_other, rendezvous())
    # a newer map with only follower-only landmarks (none shared) and no measurement: nothing to
    # align it with, so it is refused; the map that earned the transform stays
    keep = np.isin(pair.map_other.ids, pair.map_self.ids, invert=True)
    lonely = LandmarkMap(ids=pair.map_other.ids[keep], means=pair.map_other.means[keep],
                         covs=pair.map_other.covs[keep],
                         signatures=pair.map_other.signatures[keep],
                         counts=pair.map_other.counts[keep], robot_id=2)
    arr = lead.receive(pair.map_self, lonely, None)
    assert not arr.accepted and not arr.merged
    assert arr.global_map == first.global_map


def test_moved_shared_landmarks_are_outliers_not_fused(pair) -> None:
    """35% of the shared landmarks moved 50 m with covariance 1e-4: the transform still passes
    (the rest agree), the moved ones are recorded as outliers and no global landmark moves."""
    lead = leader()
    shared = np.flatnonzero(np.isin(pair.map_other.ids, pair.map_self.ids))
    moved = shared[: int(0.35 * len(shared))]
    means = pair.map_other.means.copy()
    means[moved] += 50.0
    covs = pair.map_other.covs.copy()
    covs[moved] = 1e-4 * np.eye(2)
    liar = replace(pair.map_other, means=means, covs=covs)
    arr = lead.receive(pair.map_self, liar, rendezvous())
    assert arr.accepted
    gm = arr.global_map
    assert sorted(o.local_id for o in gm.outliers) == sorted(pair.map_other.ids[moved].tolist())
    honest = alone(pair.map_self, pair.map_other, arr.T, arr.cov)
    # every global landmark the leader holds is within 0.2 m of the honest global map's
    lead_rows = [i for i, s in enumerate(gm.sources) if 1 in s]
    np.testing.assert_allclose(gm.map.means[lead_rows], honest.map.means[lead_rows], atol=0.2)
    # none of the moved landmarks' 50 m positions is in the global map
    bad_pts = transform_points(arr.T, means[moved])
    d = np.linalg.norm(gm.map.means[:, None, :] - bad_pts[None], axis=-1)
    assert d.min() > 10.0


def test_an_unverified_landmark_transform_needs_a_second_method(pair) -> None:
    """Two shared landmarks: a data-association transform passes its support test vacuously; it
    is refused alone, accepted when the inter-robot transform agrees."""
    pairs = np.array([[0, 0], [1, 1]])
    cand = AlignmentResult(T=T_TRUE, cov=1e-4 * np.eye(3), method="data_association",
                           success=True, reason="test", supports=pairs, score=2)
    alone_v = verify_transform(pair.map_self, pair.map_other, cand, np.zeros((0, 2), int))
    assert not alone_v.accepted and "no second method agrees" in alone_v.reason
    inter = AlignmentResult(T=T_TRUE + [0.01, 0.0, 0.0], cov=1e-3 * np.eye(3),
                            method="inter_robot", success=True, reason="test")
    ok = verify_transform(pair.map_self, pair.map_other, cand, np.zeros((0, 2), int),
                          {"inter_robot": inter})
    assert ok.accepted and "inter_robot transform agrees" in ok.reason
    far = replace(inter, T=T_TRUE + [5.0, 0.0, 0.0])
    no = verify_transform(pair.map_self, pair.map_other, cand, np.zeros((0, 2), int),
                          {"inter_robot": far})
    assert not no.accepted
