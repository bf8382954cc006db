"""A real-data mission run as a networked team (a leader node and one follower node per robot,
each reading the source itself and running only its own robot) gives the in-process mission's
global map: MRCLAM 6's first two minutes (encounters and maps sent on a timer, which carry no
measurement of the leader) and Victoria Park's first 400 s cut into two robots and its first
800 s into four, robots that only map alignment can merge (data-gated: skips without
``$MRSLAM_DATA``, fails under CI)."""

from __future__ import annotations

import random
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

from mrslam.config import MissionFileConfig, RealDataConfig
from mrslam.errors import InputError, MrSlamError, NetworkError
from mrslam.events import EventLog
from mrslam.experiments.sources import open_source
from mrslam.net.nodes import LeaderNode, run_follower
from mrslam.net.transport import InProcessTransport
from mrslam.scoring.truth import SourceTruth
from mrslam.team.event_mission import StreamShare, run_stream
from mrslam.team.result import MissionRun

KEY = b"team-key-for-tests-0123456789abc"
REPO = Path(__file__).resolve().parents[2]


class Recorder(InProcessTransport):
    """Captures the followers' messages (queries still reach the leader on the same bus)."""

    def __init__(self, node: LeaderNode) -> None:
        super().__init__(node.transport.bus)  # type: ignore[attr-defined]
        self.sent: list[bytes] = []

    def publish(self, key: str, payload: bytes) -> None:
        if key.endswith("/map"):
            self.sent.append(payload)


def _networked(stream: EventLog, truth: SourceTruth, cfg: RealDataConfig,
               shuffle: int | None = None) -> LeaderNode:
    node = LeaderNode(StreamShare(stream, truth, cfg, (cfg.leader_id,)), KEY,
                      InProcessTransport())
    rec = Recorder(node)
    for r in stream.robot_ids:
        if r != cfg.leader_id:
            stats = run_follower(StreamShare(stream, truth, cfg, (r,)), r, KEY, rec, linger_s=0)
            assert stats["sent"] > 0
    traffic = rec.sent
    if shuffle is not None:  # late, duplicated and reordered
        rng = random.Random(shuffle)
        traffic = traffic + rng.sample(traffic, k=len(traffic) // 2)
        rng.shuffle(traffic)
    node.run(wait_s=0.0)  # the leader runs first: every map arrives late
    for raw in traffic:
        node.receive(raw)
    node.finish()
    return node


def _in_process(stream: EventLog, truth: SourceTruth, cfg: RealDataConfig) -> MissionRun:
    fusion = StreamShare(stream, truth, cfg, ()).networked_fusion
    return run_stream(stream, truth, cfg.with_(global_map=fusion))


@pytest.fixture(scope="module")
def mrclam6(data_dir: Path) -> tuple[EventLog, SourceTruth, RealDataConfig]:
    folder = data_dir / "mrclam" / "MRCLAM_Dataset6"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    cfg = RealDataConfig(robots=(1, 2, 3), until_s=120.0, particles=20, estimator="fastslam")
    stream, truth = open_source("mrclam", folder, cfg)
    return stream, truth, cfg


def test_mrclam_over_the_network_gives_the_in_process_global_map(mrclam6) -> None:
    stream, truth, cfg = mrclam6
    ref = _in_process(stream, truth, cfg)
    kinds = {rv.kind for rv in ref.arrivals}
    assert kinds == {"encounter", "periodic"}  # both kinds of arrival cross the wire
    node = _networked(stream, truth, cfg, shuffle=5)
    assert node.missing == [] and not node.quarantined
    assert len(node.records()) == len(ref.arrivals)
    assert node.result.global_map == ref.global_map
    assert set(node.result.transforms) == set(ref.transforms) == {2, 3}
    assert node.rejected["replayed"] > 0  # the copies were recognised, not merged twice


def test_a_restarted_real_data_leader_resumes_its_own_mission_only(mrclam6, tmp_path: Path
                                                                  ) -> None:
    stream, truth, cfg = mrclam6
    ref = _in_process(stream, truth, cfg)
    first = LeaderNode(StreamShare(stream, truth, cfg, (1,)), KEY, InProcessTransport(),
                       state_dir=tmp_path)
    rec = Recorder(first)
    for r in (2, 3):
        run_follower(StreamShare(stream, truth, cfg, (r,)), r, KEY, rec, linger_s=0)
    first.run(wait_s=0.0)
    for raw in rec.sent:
        first.receive(raw)
    first.finish()
    # restarted on the same state: every merged rendezvous is known, the map is the same
    again = LeaderNode(StreamShare(stream, truth, cfg, (1,)), KEY, InProcessTransport(),
                       state_dir=tmp_path)
    assert again.done == first.done == again.expected_keys
    again.run(wait_s=0.0)
    assert again.missing == [] and again.result.global_map == ref.global_map
    # the same settings on another source's data, or other settings, are another mission
    other = replace(stream, source=stream.source + "-copy")
    for share in (StreamShare(other, truth, cfg, (1,)),
                  StreamShare(stream, truth, cfg.with_(seed=cfg.seed + 1), (1,))):
        with pytest.raises(NetworkError, match="refusing to resume another mission's state"):
            LeaderNode(share, KEY, InProcessTransport(), state_dir=tmp_path)


def test_a_share_runs_its_own_robot_only(mrclam6) -> None:
    stream, truth, cfg = mrclam6
    share = StreamShare(stream, truth, cfg, (2,))
    with pytest.raises(InputError, match="does not run the leader's robot 1"):
        LeaderNode(share, KEY, InProcessTransport())
    with pytest.raises(InputError, match="not robot 3"):
        run_follower(share, 3, KEY, InProcessTransport(), linger_s=0)
    with pytest.raises(MrSlamError, match="robot 1 is not a follower"):
        run_follower(StreamShare(stream, truth, cfg, (1,)), 1, KEY, InProcessTransport())
    with pytest.raises(InputError, match=r"robot\(s\) \[7\] not in"):
        StreamShare(stream, truth, cfg, (7,))
    joint = cfg.with_(estimator="smoother", global_map="joint")
    with pytest.raises(NetworkError, match="networked leader receives the followers' maps"):
        LeaderNode(StreamShare(stream, truth, joint, (1,)), KEY, InProcessTransport())


@pytest.mark.slow
@pytest.mark.parametrize(("k", "until_s"), [(2, 400.0), (4, 800.0)])
def test_victoria_park_cut_into_robots_over_the_network_gives_the_in_process_map(
        vp_dir: Path, k: int, until_s: float) -> None:
    file = MissionFileConfig.model_validate(
        tomllib.loads((REPO / "configs" / "victoria_park.toml").read_text()))
    cfg = file.mission.with_(robots=tuple(range(1, k + 1)), until_s=until_s)
    stream, truth = open_source("victoria_park", vp_dir, cfg)
    ref = _in_process(stream, truth, cfg)
    merged = {rv.follower_id for rv in ref.arrivals if rv.accepted}
    assert merged  # followers merged by map alignment alone (no robot ever sees another)
    node = _networked(stream, truth, cfg)
    assert node.missing == [] and node.result.global_map == ref.global_map
    assert merged <= set(node.result.global_map.robots)


@pytest.mark.slow
def test_team_processes_on_a_mission_file_equal_the_in_process_run(mrclam6, data_dir: Path,
                                                                    tmp_path: Path) -> None:
    """`mrslam team FILE --processes` with a real-data mission file: the leader and each robot
    process read the source themselves; the leader's folder is a mission folder."""
    import json
    import subprocess
    import sys

    from mrslam.io.folders import global_map_from_dict
    from mrslam.io.scenario import load_mission_file

    folder = data_dir / "mrclam" / "MRCLAM_Dataset6"
    file = tmp_path / "mrclam6_short.toml"
    file.write_text(f'name = "mrclam6_short"\n[source]\nkind = "mrclam"\npath = "{folder}"\n'
                    '[mission]\nrobots = [1, 2, 3]\nestimator = "fastslam"\nparticles = 20\n'
                    'until_s = 120.0\n')
    stream, truth, cfg = mrclam6
    assert load_mission_file(file)[0].mission == cfg
    ref = _in_process(stream, truth, cfg)
    out = tmp_path / "team"
    p = subprocess.run([sys.executable, "-m", "mrslam.cli", "team", str(file), "--processes",
                        "--out", str(out), "--timeout", "240"], capture_output=True, timeout=300)
    assert p.returncode == 0, p.stdout.decode() + p.stderr.decode()
    gm = global_map_from_dict(json.loads((out / "global_map.json").read_text()))
    assert gm == ref.global_map
    assert json.loads((out / "network.json").read_text())["missing_rendezvous"] == []
    assert len(json.loads((out / "rendezvous.json").read_text())) == len(ref.arrivals)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["global_map"]["landmark_rmse_aligned_m"] < 0.5
    for name in ("robot_1/trajectory_est.tum", "global_map.png", "config.json"):
        assert (out / name).is_file(), name
