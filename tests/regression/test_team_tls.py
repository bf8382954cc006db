"""Zenoh's own security on loopback: mutual TLS with the team's certificates and the leader's
access control, under a whole networked mission."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest

from mrslam.io.scenario import load_scenario
from mrslam.net.nodes import LeaderNode, run_follower
from mrslam.net.tls import make_team_tls
from mrslam.net.transport import ZenohTransport, map_key, robots_key
from mrslam.sim.scenario import simulate
from mrslam.team import run_mission

pytest.importorskip("zenoh")

KEY = b"team-key-for-tls-tests-0123456789"
CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tls/127.0.0.1:{s.getsockname()[1]}"


def test_mutual_tls_and_access_control(tmp_path):
    team = make_team_tls(tmp_path / "team", robots=[2, 3])
    other = make_team_tls(tmp_path / "other", robots=[2])  # another CA's robot 2
    ep = _endpoint()
    leader = ZenohTransport(listen=[ep], config_file=str(team["leader"]))
    got: set[tuple[str, bytes]] = set()
    leader.subscribe(robots_key("team"), lambda k, raw: got.add((k, raw)))
    r2 = ZenohTransport(connect=[ep], config_file=str(team["robot-2"]))
    r3 = ZenohTransport(connect=[ep], config_file=str(team["robot-3"]))
    stranger = ZenohTransport(connect=[ep], config_file=str(other["robot-2"]))
    try:
        deadline = time.monotonic() + 15
        want = {(map_key("team", 2), b"a"), (map_key("team", 3), b"b")}
        while not want <= got and time.monotonic() < deadline:
            r2.publish(map_key("team", 2), b"a")
            r2.publish(map_key("team", 3), b"forged by robot 2")  # ACL: not its key space
            r3.publish(map_key("team", 3), b"b")
            stranger.publish(map_key("team", 2), b"evil")  # TLS: not of the team's CA
            time.sleep(0.1)
        time.sleep(0.3)
    finally:
        for tr in (stranger, r3, r2, leader):
            tr.close()
    assert got == want


def test_a_mission_over_mutual_tls(tmp_path):
    scn = load_scenario(CONFIGS / "two_robots.toml", {"filter": {"particles": 30}})
    sim = simulate(scn)
    ref = run_mission(scn, sim)
    cfg = make_team_tls(tmp_path / "tls", robots=[2])
    ep = _endpoint()
    leader_tr = ZenohTransport(listen=[ep], config_file=str(cfg["leader"]))
    robot_tr = ZenohTransport(connect=[ep], config_file=str(cfg["robot-2"]))
    try:
        node = LeaderNode(scn, KEY, leader_tr, sim=sim)
        stats: dict[str, int] = {}
        t = threading.Thread(target=lambda: stats.update(run_follower(
            scn, 2, KEY, robot_tr, sim=sim, linger_s=30, resend_s=0.2)))
        t.start()
        node.run(wait_s=30)
        t.join(60)
    finally:
        robot_tr.close()
        leader_tr.close()
    assert node.missing == [] and stats == {"sent": 2, "acked": 2}
    assert node.result.global_map == ref.global_map
