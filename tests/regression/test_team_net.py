"""The networked team gives the in-process mission's global map, through reordering,
duplication, crashes and restarts, in one process and as five processes on 127.0.0.1."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mrslam.io.folders import global_map_from_dict
from mrslam.io.scenario import load_scenario
from mrslam.net.nodes import LeaderNode, run_follower
from mrslam.net.transport import InProcessTransport
from mrslam.sim.scenario import simulate
from mrslam.team import run_mission

KEY = b"team-key-for-tests-0123456789abc"
CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture(scope="module")
def four():
    scn = load_scenario(CONFIGS / "four_robots.toml")
    return scn, simulate(scn), run_mission(scn)


class Recorder(InProcessTransport):
    """Captures the followers' messages instead of delivering them."""

    def __init__(self) -> None:
        super().__init__()
        self.sent: list[tuple[str, bytes]] = []

    def publish(self, key: str, payload: bytes) -> None:
        self.sent.append((key, payload))


def _follower_traffic(scn, sim) -> list[tuple[str, bytes]]:
    rec = Recorder()
    for r in (2, 3, 4):
        run_follower(scn, r, KEY, rec, sim=sim, linger_s=0)
    return rec.sent


def test_late_reordered_duplicated_messages_give_the_same_map(four, tmp_path):
    scn, sim, ref = four
    traffic = _follower_traffic(scn, sim)
    rng = random.Random(3)
    shuffled = traffic + rng.sample(traffic, k=len(traffic) // 2)  # duplicates
    rng.shuffle(shuffled)  # reordered
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    node.run(wait_s=0.0)  # the leader runs first: every map arrives late
    for _key, raw in shuffled:
        node.receive(raw)
    node.finish()
    assert node.missing == []
    assert node.result.global_map == ref.global_map
    assert node.rejected["replayed"] > 0  # duplicates were recognised, not merged twice


@pytest.fixture(scope="module")
def two():
    scn = load_scenario(CONFIGS / "two_robots.toml", {"filter": {"particles": 30}})
    return scn, simulate(scn), run_mission(scn)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_shuffled_two_robot_traffic_loses_no_rendezvous(two, seed):
    """Two rendezvous from one follower, heartbeats in between: a map resent after a newer
    heartbeat was accepted is still merged (maps and heartbeats have separate windows)."""
    scn, sim, ref = two
    rec = Recorder()
    run_follower(scn, 2, KEY, rec, sim=sim, linger_s=0)
    traffic = rec.sent
    rng = random.Random(seed)
    shuffled = traffic + rng.sample(traffic, k=len(traffic) // 2)
    rng.shuffle(shuffled)
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    node.run(wait_s=0.0)
    for _key, raw in shuffled:
        node.receive(raw)
    node.finish()
    assert len(node.expected_keys) == 2 and node.missing == []
    assert node.result.global_map == ref.global_map
    assert node.rejected["already_merged"] + node.rejected["duplicate"] > 0


def test_a_robot_started_before_the_leader_loses_no_map(two):
    """The follower runs its whole route (and resends) before the leader exists."""
    import threading

    scn, sim, ref = two
    tr = InProcessTransport()
    stats: dict[str, int] = {}
    t = threading.Thread(target=lambda: stats.update(run_follower(
        scn, 2, KEY, tr, sim=sim, linger_s=20, resend_s=0.1)))
    t.start()
    time.sleep(2.0)  # scaled down from "30 s before the leader"
    node = LeaderNode(scn, KEY, tr, sim=sim)
    node.run(wait_s=15)
    t.join(30)
    assert node.missing == []
    assert node.result.global_map == ref.global_map
    assert stats == {"sent": 2, "acked": 2}


def test_leader_crash_and_restart_loses_nothing(four, tmp_path):
    scn, sim, ref = four
    traffic = [raw for key, raw in _follower_traffic(scn, sim) if key.endswith("/map")]
    state = tmp_path / "state"
    first = LeaderNode(scn, KEY, InProcessTransport(), state_dir=state, sim=sim)
    for _ in range(3500):  # past the first rendezvous (74 s), before the second (97 s)
        first.step()
    for raw in traffic:
        first.receive(raw)
    assert len(first.done) == 1
    merged = dict(json.loads((state / "leader_state.json").read_text()))
    del first  # the leader process dies here
    second = LeaderNode(scn, KEY, InProcessTransport(), state_dir=state, sim=sim)
    assert len(second.done) == 1 and second.last_seq == {
        int(k): v for k, v in merged["last_seq"].items()}
    second.run(wait_s=0.0)
    for raw in traffic:  # the followers resend what was not acknowledged
        second.receive(raw)
    second.finish()
    assert second.missing == []
    assert second.result.global_map == ref.global_map
    assert len(second.records()) == 3


def test_a_silent_follower_does_not_stop_the_leader(four):
    scn, sim, ref = four
    traffic = _follower_traffic(scn, sim)
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    for key, raw in traffic:
        if "/robot/3/" not in key:  # robot 3 crashed before its rendezvous
            node.receive(raw)
    node.run(wait_s=0.2)
    assert node.missing == [(3, 0)]
    assert set(node.result.transforms) == {2, 4}
    # it comes back: its next map is merged, and the map equals the undisturbed one
    for key, raw in traffic:
        if "/robot/3/" in key:
            node.receive(raw)
    node.finish()
    assert node.missing == [] and node.result.global_map == ref.global_map


def _cli(*args: str, env: dict[str, str] | None = None, **kw) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "mrslam.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, **kw)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_five_processes_on_loopback_equal_the_in_process_run(four, tmp_path):
    _, _, ref = four
    out = tmp_path / "team"
    p = _cli("team", str(CONFIGS / "four_robots.toml"), "--processes", "--out", str(out),
             "--timeout", "240")
    stdout, _ = p.communicate(timeout=300)
    assert p.returncode == 0, stdout.decode()
    gm = global_map_from_dict(json.loads((out / "global_map.json").read_text()))
    np.testing.assert_array_equal(gm.map.means, ref.global_map.map.means)
    assert gm == ref.global_map
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["missing_rendezvous"] == []


@pytest.mark.slow
def test_killed_processes_restart_and_the_map_is_the_same(four, tmp_path):
    _, _, ref = four
    env = dict(os.environ, MRSLAM_TEAM_KEY=KEY.decode())
    port = _free_port()
    ep = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "leader"
    scn = str(CONFIGS / "four_robots.toml")
    leader = _cli("leader", scn, "--listen", ep, "--out", str(out), "--wait", "60", env=env)
    robots = {r: _cli("robot", scn, "--id", str(r), "--connect", ep, "--linger", "60", env=env)
              for r in (2, 3, 4)}
    try:
        # kill robot 3 at once: it has not met the leader yet
        robots[3].kill()
        robots[3].wait(10)
        # kill the leader as soon as it has merged something
        deadline = time.monotonic() + 120
        state = out / "leader_state.json"
        merged: list = []
        while time.monotonic() < deadline and not merged:
            time.sleep(0.02)
            if state.exists():
                merged = json.loads(state.read_text())["done"]
        assert merged, "the leader never merged a map"
        leader.kill()
        leader.wait(10)
        merged = json.loads(state.read_text())["done"]
        # both come back
        robots[3] = _cli("robot", scn, "--id", "3", "--connect", ep, "--linger", "60", env=env)
        leader = _cli("leader", scn, "--listen", ep, "--out", str(out), "--wait", "60", env=env)
        out_text, _ = leader.communicate(timeout=180)
        assert leader.returncode == 0, out_text.decode()
    finally:
        for p in [leader, *robots.values()]:
            if p.poll() is None:
                p.kill()
    final = json.loads(state.read_text())
    assert all(k in final["done"] for k in merged)  # nothing already merged was lost
    gm = global_map_from_dict(json.loads((out / "global_map.json").read_text()))
    assert gm == ref.global_map


@pytest.mark.slow
def test_map_get_fetches_the_served_global_map(four, tmp_path):
    _, _, ref = four
    env = dict(os.environ, MRSLAM_TEAM_KEY=KEY.decode())
    ep = f"tcp/127.0.0.1:{_free_port()}"
    scn = str(CONFIGS / "four_robots.toml")
    out = tmp_path / "leader"
    leader = _cli("leader", scn, "--listen", ep, "--out", str(out), "--wait", "60",
                  "--serve", "30", env=env)
    robots = [_cli("robot", scn, "--id", str(r), "--connect", ep, "--linger", "60", env=env)
              for r in (2, 3, 4)]
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (out / "metrics.json").exists():
            time.sleep(0.1)
        fetched = tmp_path / "fetched.json"
        got = subprocess.run([sys.executable, "-m", "mrslam.cli", "map", "get", ep, "--out",
                              str(fetched)], env=env, capture_output=True, text=True, timeout=60)
        assert got.returncode == 0, got.stdout + got.stderr
        gm = global_map_from_dict(json.loads(fetched.read_text()))
        assert gm == ref.global_map
        bad = subprocess.run([sys.executable, "-m", "mrslam.cli", "map", "get", ep, "--out",
                              str(tmp_path / "x.json")], capture_output=True, text=True,
                             env=dict(env, MRSLAM_TEAM_KEY="a-wrong-team-key-of-32-bytes...."),
                             timeout=60)
        assert bad.returncode == 1 and "authentication" in bad.stderr
    finally:
        for p in [leader, *robots]:
            if p.poll() is None:
                p.kill()
