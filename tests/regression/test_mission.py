"""The leader/follower mission: rendezvous, selection, merging, against the truth."""

from __future__ import annotations

import numpy as np
import pytest

from mrslam.geometry import transform_error
from mrslam.io.scenario import load_scenario
from mrslam.merge import MapMerger
from mrslam.sim.scenario import InterRobotObservation, simulate
from mrslam.team import merge_config, rendezvous_events, run_mission


@pytest.fixture(scope="module")
def two_robots(configs_dir_module):
    return run_mission(load_scenario(configs_dir_module / "two_robots.toml"))


@pytest.fixture(scope="module")
def configs_dir_module():
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / "configs"


def test_two_rendezvous_small_then_large_overlap(two_robots):
    r = two_robots
    assert len(r.rendezvous) == 2
    first, second = r.rendezvous
    assert first.follower_id == 2 and second.follower_id == 2
    assert first.overlap < 10 <= second.overlap
    assert first.method == "inter_robot" and second.method == "data_association"
    # the signature overlap tracks the true number of shared landmarks
    assert abs(first.overlap - first.overlap_true) <= 2
    np.testing.assert_allclose(first.T_true, [40.0, -40.0, 0.0], atol=1e-9)
    for rv in r.rendezvous:
        assert rv.success
        e = transform_error(rv.T, rv.T_true)
        # a transform is no better than the maps it aligns: the leader's path is ~2 m off
        assert e[0] < 2.5 and e[1] < 2.5 and e[2] < 0.05


def test_global_map_bookkeeping(two_robots):
    r = two_robots
    gm = r.global_map
    leader_map = r.robot_map(1)
    # every leader landmark appears exactly once among the sources
    leader_ids = sorted(s[1] for s in gm.sources if 1 in s)
    assert leader_ids == sorted(leader_map.ids.tolist())
    kinds = gm.kinds()
    assert kinds.count("leader_only") + kinds.count("fused") == len(leader_map)
    assert kinds.count("fused") > 0 and kinds.count("follower_only") > 0
    err = r.global_map_error()
    assert err["duplicates"] == 0  # known ids: same-id landmarks are always fused
    assert err["landmark_rmse_m"] < 6.0
    # the last rendezvous' global map, rebuilt from its evidence, is the same with the
    # follower's message merged once or twice: nothing is counted twice
    last = r.rendezvous[-1]
    m = MapMerger(last.leader_map, merge_config(r.scenario.config.team,
                                             r.scenario.config.filter.association == "known"))
    once = m.update_follower(last.message.map, last.T, last.cov)
    twice = m.update_follower(last.message.map, last.T, last.cov)
    assert once == twice == last.global_map
    # the message carries what section III.B lists
    msg = last.message
    assert msg.robot_id == 2 and msg.pose.shape == (3,) and msg.pose_cov.shape == (3, 3)
    assert np.all(np.linalg.eigvalsh(msg.pose_cov) > 0)
    assert msg.z_other_self.shape == (2,) and 0 < msg.z_other_self[0] <= 20.5


def test_rendezvous_needs_a_gap_between_meetings(configs_dir_module):
    scn = load_scenario(configs_dir_module / "two_robots.toml")
    sim = simulate(scn)
    z = np.array([10.0, 0.0])
    fake = [InterRobotObservation(s, 1, 2, z, z) for s in (8, 16, 24, 24 + 8 * 60, 24 + 8 * 61)]
    from dataclasses import replace

    ev = rendezvous_events(replace(sim, inter_robot=tuple(fake)), 1, gap_s=10.0)
    assert sorted(ev) == [8, 24 + 8 * 60]  # 12 s apart is a new meeting; 0.2 s is not
    assert all(f == 2 for lst in ev.values() for f, _ in lst)


@pytest.mark.slow
def test_selector_over_20_seeds(configs_dir_module):
    """Section VI.A over 20 seeds: inter-robot at the first rendezvous, data association at
    the second; the selector's errors are those of the method it picked."""
    picks = []
    for seed in range(20):
        r = run_mission(load_scenario(configs_dir_module / "two_robots.toml", {"seed": seed}))
        assert len(r.rendezvous) == 2, f"seed {seed}"
        picks.append(tuple(rv.method for rv in r.rendezvous))
        for rv in r.rendezvous:
            alt = rv.alternatives[rv.method]
            np.testing.assert_allclose(alt["error_abs"], rv.error, atol=1e-9)
    assert picks.count(("inter_robot", "data_association")) >= 19, picks


def test_four_robots_meet_the_leader_in_turn(configs_dir_module):
    r = run_mission(load_scenario(configs_dir_module / "four_robots.toml", {"seed": 2}))
    # robot 4 (the paper's T_1_4, about (40.8, -40.5, 0)) meets first, robot 2 last
    assert [rv.follower_id for rv in r.rendezvous] == [4, 3, 2]
    np.testing.assert_allclose(r.rendezvous[0].T_true, (40.8, -40.5, 0.0), atol=1e-9)
    assert [rv.decision for rv in r.rendezvous] == ["data_association", "inter_robot",
                                                     "data_association"]
    # robot 3 (overlap 9 < thr 10): Fig. 3 picks its one inter-robot observation, metres off at
    # the far end of its map; the verified RANSAC hypothesis replaces it (team.low_overlap)
    rv3 = r.rendezvous[1]
    assert rv3.method == "data_association" and "RANSAC verified" in rv3.reason
    inter = np.asarray(rv3.alternatives["inter_robot"]["error_abs"])
    assert inter[1] > 3.0
    assert rv3.accepted and rv3.error[:2].max() < 0.5
    np.testing.assert_allclose(r.transforms[3], rv3.T)
    assert set(r.transforms) == {2, 3, 4}
    assert {s for src in r.global_map.sources for s in src} == {1, 2, 3, 4}
