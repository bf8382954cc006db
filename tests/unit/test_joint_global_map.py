"""``team.global_map = "joint"`` for in-process missions: the final global map as one factor graph
of the leader's and every merged follower's smoother, each follower's graph only up to the
keyframe of the map it handed off at its last merged rendezvous."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mrslam.errors import ConfigError, MrSlamError
from mrslam.io.scenario import load_scenario
from mrslam.slam.smoother import Smoother, joint_landmark_map
from mrslam.team import run_mission
from mrslam.team.mission import MissionResult
from mrslam.team.share import SimShare


@pytest.fixture(scope="module")
def runs(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, MissionResult]:
    """The small two-robot scenario with the smoother, global map by Kalman fusion and joint."""
    from conftest import small_scenario_toml

    path = tmp_path_factory.mktemp("joint") / "small.toml"
    path.write_text(small_scenario_toml(20, two_robots=True))
    out = {}
    for fusion in ("kalman", "joint"):
        sc = load_scenario(path, {"filter": {"estimator": "smoother"},
                                  "team": {"global_map": fusion}})
        out[fusion] = run_mission(sc)
    return out


def _by_id(result: MissionResult, robot: int) -> dict[int, tuple[Any, Any]]:
    m = result.robot_map(robot)
    return {int(i): (m.means[k], m.covs[k]) for k, i in enumerate(m.ids)}


def test_the_joint_map_holds_what_the_kalman_map_holds(runs: dict[str, MissionResult]) -> None:
    kalman, joint = runs["kalman"].global_map, runs["joint"].global_map
    assert kalman is not None and joint is not None
    assert joint.robots == kalman.robots == (1, 2)
    assert joint.map.meta.get("map") == "joint"
    # the same landmarks from the same robots (each landmark's sources: the robots whose
    # handed-off evidence holds it; the follower's after its last merged rendezvous does not)
    assert len(joint.map) == len(kalman.map)
    assert [dict(s) for s in joint.sources] == [dict(s) for s in kalman.sources]
    assert runs["joint"].horizons.keys() == {2}
    covs = joint.map.covs
    assert np.all(np.isfinite(joint.map.means)) and np.all(np.linalg.eigvalsh(covs) > 0)


def test_a_follower_adds_information_to_the_landmarks_it_shares(
        runs: dict[str, MissionResult]) -> None:
    """Every landmark both robots measured is at least as certain in the joint map as in the
    leader's own (its covariance's trace; the follower's factors only add information)."""
    r = runs["joint"]
    gm = r.global_map
    assert gm is not None
    own = _by_id(r, 1)
    shared = [k for k, s in enumerate(gm.sources) if set(s) == {1, 2}]
    assert len(shared) >= 3
    for k in shared:
        lid = int(dict(gm.sources[k])[1])
        assert np.trace(gm.map.covs[k]) <= np.trace(own[lid][1]) * (1 + 1e-6)
    # strictly more certain somewhere (in the leader's frame its own pose uncertainty, common
    # to every landmark, dominates: the follower's evidence takes off fractions of a percent)
    assert min(np.trace(gm.map.covs[k]) / np.trace(own[int(dict(gm.sources[k])[1])][1])
               for k in shared) < 0.999


def test_a_follower_with_nothing_before_its_horizon_changes_nothing(
        runs: dict[str, MissionResult]) -> None:
    """Horizon 0 leaves the follower its start pose only: the joint map is then the leader's
    graph alone (solved the same way), and the follower's later evidence is not in it."""
    r = runs["joint"]
    lead, follower = r.filters[1], r.filters[2]
    assert isinstance(lead, Smoother) and isinstance(follower, Smoother)
    assert follower.landmarks_until(0) == set()
    assert follower.landmarks_until(follower.keyframe_index) == set(
        r.robot_map(2).ids.tolist())
    m = joint_landmark_map(r.filters, dict(r.transforms), 1, horizons={2: 0})
    alone = joint_landmark_map({1: lead}, {}, 1)
    np.testing.assert_array_equal(m.ids, alone.ids)
    np.testing.assert_allclose(m.means, alone.means, atol=1e-9)
    np.testing.assert_allclose(m.covs, alone.covs, rtol=1e-6, atol=1e-12)
    # the leader's own iSAM2 map, to its relinearisation threshold
    own = _by_id(r, 1)
    assert sorted(own) == m.ids.tolist()
    assert max(float(np.abs(m.means[k] - own[i][0]).max())
               for k, i in enumerate(m.ids.tolist())) < 5e-3
    full = joint_landmark_map(r.filters, dict(r.transforms), 1)
    assert full.covs.shape == m.covs.shape
    assert not np.allclose(full.covs, m.covs)  # the horizon did leave evidence out


def test_joint_needs_the_smoother_with_known_ids(data_dir: Path, tmp_path: Path) -> None:
    from conftest import small_scenario_toml

    path = tmp_path / "small.toml"
    path.write_text(small_scenario_toml(20, two_robots=True))
    with pytest.raises(ConfigError, match=r"team.global_map = 'joint' needs filter.estimator"):
        load_scenario(path, {"filter": {"estimator": "fastslam"}, "team": {"global_map": "joint"}})


def test_a_networked_leader_refuses_joint(runs: dict[str, MissionResult]) -> None:
    from mrslam.net.nodes import LeaderNode

    with pytest.raises(MrSlamError, match="networked leader receives the followers' maps"):
        LeaderNode(runs["joint"].scenario, b"k" * 32, transport=None)  # type: ignore[arg-type]


def test_unset_the_map_is_joint_in_process_for_the_smoother_and_kalman_otherwise(
        data_dir: Path, tmp_path: Path, runs: dict[str, MissionResult]) -> None:
    from conftest import small_scenario_toml
    from mrslam.team.mission import final_global_map

    path = tmp_path / "small.toml"
    path.write_text(small_scenario_toml(20, two_robots=True))

    def cfg(**filt: str) -> Any:
        return load_scenario(path, {"filter": filt}).config

    assert cfg(estimator="smoother").team.global_map is None
    assert cfg(estimator="smoother").map_fusion == "joint"
    assert cfg(estimator="smoother", association="unknown").map_fusion == "kalman"
    assert cfg(estimator="fastslam").map_fusion == "kalman"
    assert SimShare(load_scenario(path, {"filter": {"estimator": "smoother"}}), (1,)
                    ).networked_fusion == "kalman"
    # the in-process default is the joint graph (a networked leader builds the Kalman fusion of
    # the maps it receives: tests/regression/test_team_net.py)
    sc = load_scenario(path, {"filter": {"estimator": "smoother"}})
    default = run_mission(sc)
    assert default.global_map == runs["joint"].global_map
    assert default.global_map != runs["kalman"].global_map
    assert final_global_map(default, "kalman") == runs["kalman"].global_map
