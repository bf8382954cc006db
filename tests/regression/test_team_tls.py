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
    cfg = make_team_tls(tmp_path / "tls", robots=[2])
    _two_robot_mission_over_tls(cfg["leader"], cfg["robot-2"], KEY, KEY)


def _two_robot_mission_over_tls(leader_cfg, robot_cfg, leader_keys, robot_keys) -> None:
    """two_robots (30 particles) with the leader and robot 2 over mutual TLS on 127.0.0.1, each
    with its Zenoh config and keys: both maps acknowledged, the in-process global map."""
    # the networked leader's global map: Kalman fusion of the maps it receives
    scn = load_scenario(CONFIGS / "two_robots.toml", {"filter": {"particles": 30},
                                                      "team": {"global_map": "kalman"}})
    sim = simulate(scn)
    ref = run_mission(scn, sim)
    ep = _endpoint()
    leader_tr = ZenohTransport(listen=[ep], config_file=str(leader_cfg))
    robot_tr = ZenohTransport(connect=[ep], config_file=str(robot_cfg))
    try:
        node = LeaderNode(scn, leader_keys, leader_tr, sim=sim)
        stats: dict[str, int] = {}
        t = threading.Thread(target=lambda: stats.update(run_follower(
            scn, 2, robot_keys, robot_tr, sim=sim, linger_s=30, resend_s=0.2)))
        t.start()
        node.run(wait_s=30)
        t.join(60)
    finally:
        robot_tr.close()
        leader_tr.close()
    assert node.missing == [] and stats == {"sent": 2, "acked": 2}
    assert node.result.global_map == ref.global_map


def test_team_init_gives_each_member_its_own_files_and_they_run_a_mission(tmp_path):
    """``mrslam team init``: the leader's secret and each robot's own key (mode 600; a robot's
    key signs as that robot only), certificates naming the given host, and a mission over
    mutual TLS with exactly those files gives the in-process global map."""
    import json
    import stat

    from typer.testing import CliRunner

    from mrslam.cli import app
    from mrslam.net.keys import RobotKey, TeamSecret, load_keys

    runner = CliRunner()
    d = tmp_path / "team"
    res = runner.invoke(app, ["team", "init", str(d), "--robots", "2", "--host", "leader.local"])
    assert res.exit_code == 0, res.output
    assert "--key-file " + str(d / "keys" / "robot-2.key") in res.output
    secret, robot2 = load_keys(d / "team.key"), load_keys(d / "keys" / "robot-2.key")
    assert isinstance(secret, TeamSecret) and isinstance(robot2, RobotKey)
    assert robot2.robot_id == 2 and robot2.link_key(2) == secret.link_key(2)
    assert robot2.link_key(3) is None and robot2.link_key(0) is None
    for f in (d / "team.key", d / "keys" / "robot-2.key", d / "keys" / "operator.key",
              d / "tls" / "ca.key", d / "tls" / "robot-2.key"):
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    from cryptography import x509

    cert = x509.load_pem_x509_certificate((d / "tls" / "leader.pem").read_bytes())
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "leader.local" in names.get_values_for_type(x509.DNSName)
    assert json.loads((d / "tls" / "leader.json5").read_text())["access_control"]["enabled"]
    again = runner.invoke(app, ["team", "init", str(d), "--robots", "2"])
    assert again.exit_code == 1 and "already set up" in again.output
    assert load_keys(d / "team.key") == secret  # refused: nothing replaced
    bad = runner.invoke(app, ["team", "init", str(tmp_path / "x"), "--robots", "2",
                              "--host", "a b"])
    assert bad.exit_code == 1 and "--host" in bad.output and not (tmp_path / "x").exists()

    _two_robot_mission_over_tls(d / "tls" / "leader.json5", d / "tls" / "robot-2.json5", secret,
                                robot2)
