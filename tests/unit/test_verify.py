"""Outlier safety of the leader: robot-robot measurement gating, the transform check before a
merge, and a later, better transform rebuilding the global map."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mrslam.align import Rendezvous, SelectionConfig, observe_rendezvous
from mrslam.align.synthetic import make_map_pair
from mrslam.align.verify import VerifyConfig, gate_robot_measurement, support_check
from mrslam.errors import InputError
from mrslam.geometry import compose, transform_error
from mrslam.merge import MergeConfig
from mrslam.team.leader import Leader

T_TRUE = np.array([10.0, -5.0, 0.5])
POSE_SELF = np.array([1.0, 2.0, 0.3])     # self robot in its own frame
POSE_OTHER = np.array([-2.0, 1.0, -0.4])  # other robot in its own frame


@pytest.fixture()
def pair():
    return make_map_pair(np.random.default_rng(7), 12, 6, 6, T_TRUE)


def leader(strategy: str = "paper") -> Leader:
    return Leader(SelectionConfig(), MergeConfig(match_ids=True), known_ids=True,
                  strategy=strategy)


def rendezvous(pose_other: np.ndarray = POSE_OTHER, **changes: float) -> Rendezvous:
    """The exact mutual measurements of the two robots; ``pose_other`` is what the other robot
    reports (wrong if it differs from POSE_OTHER)."""
    obs = observe_rendezvous(POSE_SELF, compose(T_TRUE, POSE_OTHER))
    obs = replace(obs, **changes)
    cov = np.diag([0.01, 0.01, 1e-4])
    return Rendezvous(POSE_SELF, pose_other, obs, cov, cov)


def test_wrong_transform_refused_then_correct_one_merged(pair) -> None:
    lead = leader("inter_robot")
    lied = POSE_OTHER + np.array([3.0, -2.0, 0.2])  # the follower reports a wrong pose
    bad = lead.receive(pair.map_self, pair.map_other, rendezvous(lied))
    assert bad.success and not bad.accepted
    assert bad.verdict.reason.startswith("refused: support")
    assert bad.global_map.robots == (1,)
    assert np.all(np.isnan(bad.T))
    good = lead.receive(pair.map_self, pair.map_other, rendezvous())
    assert good.accepted
    assert transform_error(good.T, T_TRUE).max() < 1e-6
    gm = good.global_map
    assert gm.robots == (1, 2)
    assert len(gm) == 12 + 6 + 6  # same-id landmarks fused: no duplicates
    assert sum(k == "fused" for k in gm.kinds()) == 12


def test_later_better_transform_replaces_an_unverified_one(pair) -> None:
    """A wrong transform accepted while only two landmarks were shared (the test could not
    decide) is replaced when the follower's fuller map shows it wrong, and the global map is
    rebuilt under the new transform."""
    shared_other = pair.shared[:, 1]
    keep = np.zeros(len(pair.map_other), bool)
    keep[shared_other[:2]] = True
    early = pair.map_other.subset(keep)
    lead = leader("inter_robot")
    lied = POSE_OTHER + np.array([2.0, 1.0, 0.1])
    first = lead.receive(pair.map_self, early, rendezvous(lied))
    assert first.accepted and "unverified" in first.verdict.reason
    wrong_T = first.T.copy()
    assert transform_error(wrong_T, T_TRUE)[:2].max() > 1.0
    lead.strategy = "paper"
    second = lead.receive(pair.map_self, pair.map_other, None)
    assert second.accepted and "replaces the earlier transform" in second.verdict.reason
    assert transform_error(second.T, T_TRUE).max() < 0.05
    assert len(second.global_map) == 24
    # the rebuilt map places the follower's own landmarks where the truth puts them
    sc = support_check(pair.map_self, pair.map_other, second.T, pair.shared)
    assert sc.n_inliers == 12


def test_corrupted_robot_measurement_is_rejected(pair) -> None:
    lead = leader("inter_robot")
    assert lead.receive(pair.map_self, pair.map_other, rendezvous()).accepted
    # one range 3 m off: the two ranges of the mutual observation disagree
    rv = rendezvous(range_self_other_m=rendezvous().observation.range_self_other_m + 3.0)
    ok, why = gate_robot_measurement(rv)
    assert not ok and "ranges disagree" in why
    arr = lead.receive(pair.map_self, pair.map_other, rv)
    assert arr.methods["inter_robot"] is None and "ranges disagree" in arr.robot_gate
    # a bearing 20 degrees off: ranges agree, but not with the accepted transform
    b = rendezvous().observation.bearing_self_other_rad + math.radians(20)
    rv2 = rendezvous(bearing_self_other_rad=b)
    assert gate_robot_measurement(rv2)[0]
    ok, why = gate_robot_measurement(rv2, *lead.accepted[2])
    assert not ok and "inconsistent with the accepted transform" in why
    # the correct measurement passes against the accepted transform
    assert gate_robot_measurement(rendezvous(), *lead.accepted[2])[0]
    # the leader drops it and aligns by the landmarks instead
    arr2 = lead.receive(pair.map_self, pair.map_other, rv2)
    assert arr2.methods["inter_robot"] is None and arr2.accepted
    assert transform_error(arr2.T, T_TRUE).max() < 0.05


def test_verify_config_validation() -> None:
    with pytest.raises(InputError, match="min_inlier_fraction"):
        VerifyConfig(min_inlier_fraction=1.5)
    with pytest.raises(InputError, match="support_distance_m"):
        VerifyConfig(support_distance_m=0.0)
