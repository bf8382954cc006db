"""``team.low_overlap``: below the overlap threshold the inter-robot transform is checked against a
RANSAC hypothesis the shared landmarks verify, and refused, replaced or fused (beyond the paper);
``mrslam reproduce`` keeps the paper's Fig. 3 choice."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from mrslam.align import Rendezvous, SelectionConfig, observe_rendezvous
from mrslam.align.synthetic import make_map_pair
from mrslam.config import TeamConfig
from mrslam.geometry import compose, transform_error
from mrslam.merge import MergeConfig
from mrslam.team.leader import Leader

REPO = Path(__file__).resolve().parents[2]
T_TRUE = np.array([10.0, -5.0, 0.5])
POSE_SELF = np.array([1.0, 2.0, 0.3])
POSE_OTHER = np.array([-2.0, 1.0, -0.4])


@pytest.fixture(scope="module")
def pair():
    # 7 shared landmarks: below Fig. 3's threshold of 10, enough for a verified RANSAC hypothesis
    return make_map_pair(np.random.default_rng(3), 7, 10, 10, T_TRUE)


def leader(low_overlap: str) -> Leader:
    return Leader(SelectionConfig(overlap_threshold=10), MergeConfig(match_ids=True),
                  known_ids=True, low_overlap=low_overlap)


def rendezvous(bearing_error_deg: float = 0.0) -> Rendezvous:
    """Exact mutual measurements, the other robot's bearing of self off by ``bearing_error_deg``
    (both ranges still agree, so the robot-robot gate passes it)."""
    obs = observe_rendezvous(POSE_SELF, compose(T_TRUE, POSE_OTHER))
    obs = replace(obs, bearing_other_self_rad=obs.bearing_other_self_rad
                  + math.radians(bearing_error_deg))
    cov = np.diag([0.01, 0.01, 1e-4])
    return Rendezvous(POSE_SELF, POSE_OTHER, obs, cov, cov)


def test_the_paper_uses_the_wrong_inter_robot_measurement(pair) -> None:
    arr = leader("inter_robot").receive(pair.map_self, pair.map_other, rendezvous(8.0))
    assert arr.overlap < 10 and arr.decision == "inter_robot"
    assert arr.method == "inter_robot"
    assert transform_error(arr.result.T, T_TRUE)[2] == pytest.approx(math.radians(8.0), 1e-6)


@pytest.mark.parametrize("mode", ["check", "fuse", "data_association"])
def test_a_wrong_inter_robot_measurement_is_refused_for_the_verified_ransac(pair, mode) -> None:
    arr = leader(mode).receive(pair.map_self, pair.map_other, rendezvous(8.0))
    assert arr.decision == "inter_robot" and arr.method == "data_association"
    assert "inter-robot transform refused" in arr.reason and "RANSAC verified" in arr.reason
    assert arr.accepted
    # the landmarks' transform, not the 8 degree one: the known transform recovered
    err = transform_error(arr.T, T_TRUE)
    assert err[:2].max() < 0.1 and err[2] < math.radians(0.5)
    wrong = transform_error(arr.methods["inter_robot"].T, T_TRUE)  # type: ignore[union-attr]
    assert wrong[2] > math.radians(7.0)


def test_an_agreeing_measurement_is_kept_fused_or_replaced(pair) -> None:
    kept = leader("check").receive(pair.map_self, pair.map_other, rendezvous())
    assert kept.method == "inter_robot" and "agrees with RANSAC verified" in kept.reason
    fused = leader("fuse").receive(pair.map_self, pair.map_other, rendezvous())
    assert fused.method == "fused" and "fused both" in fused.reason
    da = leader("data_association").receive(pair.map_self, pair.map_other, rendezvous())
    assert da.method == "data_association" and "used instead" in da.reason
    for arr in (kept, fused, da):
        assert arr.accepted
        assert transform_error(arr.T, T_TRUE).max() < 0.05


def test_an_unverified_ransac_hypothesis_leaves_the_inter_robot_transform() -> None:
    # 3 shared landmarks: RANSAC may find them, but 3 supports are too few to verify
    small = make_map_pair(np.random.default_rng(5), 3, 10, 10, T_TRUE)
    arr = leader("data_association").receive(small.map_self, small.map_other, rendezvous())
    assert arr.method == "inter_robot"
    if arr.methods["data_association"] is not None and arr.methods["data_association"].success:
        assert "kept the inter-robot transform" in arr.reason


def test_low_overlap_is_validated() -> None:
    with pytest.raises(ValidationError, match="low_overlap"):
        TeamConfig(low_overlap="always")  # type: ignore[arg-type]


def test_missions_check_and_reproduce_keeps_the_paper() -> None:
    from mrslam.experiments.reproduce import RunSpec, spec_scenario
    from mrslam.io.scenario import load_scenario

    for name in ("two_robots", "four_robots"):
        cfg = REPO / "configs" / f"{name}.toml"
        assert load_scenario(cfg).config.team.low_overlap == "data_association"
        scn, _, _ = spec_scenario(RunSpec(experiment=name, config=str(cfg), seed=1))
        assert scn.config.team.low_overlap == "inter_robot"
        assert scn.config.filter.estimator == "fastslam"
