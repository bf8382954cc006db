"""``team.low_overlap``: below the overlap threshold the inter-robot transform is checked against a
RANSAC hypothesis the shared landmarks verify, and refused, replaced or fused; and
``team.transform_covariance``: a landmark-fitted transform merged with the leader map's common
error (both beyond the paper; ``mrslam reproduce`` keeps the paper's behaviour)."""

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
from mrslam.geometry import compose, transform_error, transform_points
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
    from mrslam.experiments.reproduce_run import spec_scenario
    from mrslam.experiments.reproduce_specs import RunSpec
    from mrslam.io.scenario import load_scenario

    for name in ("two_robots", "four_robots"):
        cfg = REPO / "configs" / f"{name}.toml"
        team = load_scenario(cfg).config.team
        assert (team.low_overlap, team.transform_covariance) == ("data_association",
                                                                 "relative")
        scn, _, _ = spec_scenario(RunSpec(experiment=name, config=str(cfg), seed=1))
        assert scn.config.team.low_overlap == "inter_robot"
        assert scn.config.team.transform_covariance == "relative"
        assert scn.config.filter.estimator == "fastslam"


# ----------------------------------------------------------------- team.transform_covariance


def test_common_mode_covariance_adds_the_self_maps_error_there() -> None:
    from mrslam.align.refine import common_mode_covariance

    T = np.array([4.0, -3.0, 0.2])
    cov_T = np.diag([0.01, 0.02, 1e-4])
    pts = np.array([[10.0, 0.0], [12.0, 2.0], [8.0, 4.0]])
    S = np.array([[0.3, 0.1], [0.1, 0.5]])
    covs = np.broadcast_to(S, (3, 2, 2))
    out = common_mode_covariance(T, cov_T, pts, covs)
    np.testing.assert_allclose(out[:2, :2], cov_T[:2, :2] + S)
    np.testing.assert_allclose(out[2], cov_T[2])
    # a rotation of the self map about the landmarks' centroid c moves d by a J (d - c)
    c = pts.mean(axis=0)
    a = 1e-6
    d_rot = c + np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ (T[:2] - c)
    g = np.append((d_rot - T[:2]) / a, 1.0)
    out_h = common_mode_covariance(T, cov_T, pts, covs, heading_var=4e-4)
    np.testing.assert_allclose(out_h - out, 4e-4 * np.outer(g, g), rtol=1e-5, atol=1e-12)


def test_leader_frame_covariance_keeps_the_merged_map_honest() -> None:
    """The leader's map is off by a common 0.6 m (drift) that its covariances state; the
    follower's map is precise. Aligned to the leader's map, the follower's landmarks carry that
    error in the leader's true frame: the fit's own covariance claims centimetres, the
    leader-frame one covers it."""
    p = make_map_pair(np.random.default_rng(11), 15, 5, 10, T_TRUE)
    offset = np.array([0.5, -0.35])
    drifted = replace(p.map_self, means=p.map_self.means + offset,
                      covs=np.broadcast_to(0.36 * np.eye(2), (len(p.map_self), 2, 2)).copy())
    # the follower's estimates under the true transform: the only error left is the transform's
    truth = {}
    for i, xy in zip(p.map_other.ids, transform_points(T_TRUE, p.map_other.means), strict=True):
        truth[int(i)] = xy
    nees = {}
    for mode in ("relative", "leader_frame"):
        lead = Leader(SelectionConfig(overlap_threshold=10), MergeConfig(match_ids=True),
                      known_ids=True, transform_covariance=mode)
        arr = lead.receive(drifted, p.map_other, None)
        assert arr.accepted and arr.method == "data_association"
        gm = arr.global_map
        only = [k for k, src in enumerate(gm.sources) if set(src) == {2}]
        assert len(only) == 10
        d = np.array([gm.map.means[k] - truth[int(gm.sources[k][2])] for k in only])
        e = np.einsum("ni,ni->n", d, np.linalg.solve(gm.map.covs[only], d[..., None])[..., 0])
        nees[mode] = float(np.mean(e))
        if mode == "leader_frame":
            assert np.all(np.linalg.eigvalsh(arr.cov - arr.result.cov) >= -1e-12)
    # the mean of 10 chi-square(2) values stays below chi2_20(0.999) / 10 (4.53) when honest
    from scipy.stats import chi2

    bound = float(chi2.ppf(0.999, 20)) / 10
    assert nees["relative"] > bound  # the fit's own covariance: overconfident
    assert nees["leader_frame"] < bound
