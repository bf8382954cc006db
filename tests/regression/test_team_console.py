"""What the networked leader and robots tell the operator, and their exit codes (loopback)."""

from __future__ import annotations

import logging
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from mrslam.io.scenario import load_scenario
from mrslam.net.nodes import LeaderNode, run_follower
from mrslam.net.transport import InProcessTransport
from mrslam.sim.scenario import simulate

KEY = b"team-key-for-tests-0123456789abc"
CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def small(tmp_path) -> str:
    """two_robots with 20 particles: the same traffic, less work per process."""
    text = (CONFIGS / "two_robots.toml").read_text()
    assert "particles = 100" in text
    path = tmp_path / "two_small.toml"
    path.write_text(text.replace("particles = 100", "particles = 20"))
    return str(path)


def _cli(*args: str, **kw) -> subprocess.Popen[str]:
    env = dict(os.environ, MRSLAM_TEAM_KEY=KEY.decode())
    return subprocess.Popen([sys.executable, "-m", "mrslam.cli", *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, **kw)


def _outputs(*waits: tuple[subprocess.Popen[str], float]) -> list[str]:
    """Each process's output, waiting for it at most its timeout [s]; none outlives the test."""
    procs = [p for p, _ in waits]
    try:
        return [p.communicate(timeout=t)[0] for p, t in waits]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()


def test_the_leader_says_where_it_listens_and_what_it_accepts(tmp_path, small):
    """Without --verbose: the endpoint at start, each accepted map and merge, a status line;
    both exit 0."""
    ep = f"tcp/127.0.0.1:{_free_port()}"
    scn = small
    leader = _cli("leader", scn, "--listen", ep, "--out", str(tmp_path / "l"), "--wait", "60")
    robot = _cli("robot", scn, "--id", "2", "--connect", ep, "--linger", "60")
    lout, rout = _outputs((leader, 120), (robot, 60))
    assert leader.returncode == 0, lout
    assert robot.returncode == 0, rout
    assert f"listening on {ep}" in lout and "mrslam/team/robot/**" in lout
    assert lout.count("INFO mrslam.net.nodes: accepted the map of robot 2") == 2
    assert "merged rendezvous 0 of robot 2" in lout and "merged rendezvous 1 of robot 2" in lout
    assert "mission time 108/108 s; merged 2/2 rendezvous" in lout  # the status line
    assert "missing none" in lout
    assert "acknowledged the map of rendezvous" in rout and "2 acknowledged" in rout


def test_no_acknowledgement_and_a_missing_map_exit_non_zero(tmp_path, small):
    """A robot nobody acknowledges and a leader that never gets a follower's map: exit 1 each,
    with one error line saying why."""
    scn = small
    lonely_robot = _cli("robot", scn, "--id", "2", "--connect",
                        f"tcp/127.0.0.1:{_free_port()}", "--linger", "1")
    lonely_leader = _cli("leader", scn, "--listen", f"tcp/127.0.0.1:{_free_port()}", "--out",
                         str(tmp_path / "l"), "--wait", "1")
    rout, lout = _outputs((lonely_robot, 120), (lonely_leader, 120))
    assert lonely_robot.returncode == 1, rout
    assert "error: robot 2: 2 map(s) never acknowledged" in rout
    assert lonely_leader.returncode == 1, lout
    assert "error: the leader ends without the map of rendezvous [(2, 0), (2, 1)]" in lout


@pytest.fixture(scope="module")
def two():
    scn = load_scenario(CONFIGS / "two_robots.toml", {"filter": {"particles": 20}})
    return scn, simulate(scn)


def test_rejections_are_logged_once_per_kind_and_summarised(two, caplog):
    """10,000 garbage messages and every message of a previous mission: a handful of INFO
    lines (the first of each kind), then the status line with the counts since the last one."""
    scn, sim = two
    old = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    captured: list[bytes] = []

    class Tap(InProcessTransport):
        def publish(self, key: str, payload: bytes) -> None:
            captured.append(payload)

    run_follower(scn, 2, KEY, Tap(old.transport.bus), sim=sim, linger_s=0)  # type: ignore
    assert captured
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    with caplog.at_level(logging.INFO, logger="mrslam.net"):
        caplog.clear()
        for i in range(10_000):
            node.receive(bytes([i % 256]) * 5)
        for raw in captured * 10:
            node.receive(raw)
        node.log_summary(force=True)
    lines = [r.getMessage() for r in caplog.records]
    firsts = [m for m in lines if m.startswith("rejected a message")]
    assert len(firsts) <= 3 and any("wrong_mission" in m for m in firsts)
    assert sum(node.rejected.values()) == 10_000 + 10 * len(captured)
    status = lines[-1]
    assert f"rejected {10_000 + 10 * len(captured)}" in status
    assert "wrong_mission" in status and "bad_encoding" in status
    assert len(lines) <= 5


@pytest.mark.parametrize("args, message", [
    (["robot", "{scn}", "--id", "2", "--linger", "nan"], "--linger: expected a number of seconds"),
    (["leader", "{scn}", "--wait", "inf", "--out", "{tmp}"], "--wait: expected a number"),
    (["leader", "{scn}", "--serve", "-1", "--out", "{tmp}"], "--serve: expected a number"),
    (["leader", "{scn}", "--listen", "tcp/127.0.0.1:99999", "--out", "{tmp}"],
     "--listen: endpoint must look like tcp/127.0.0.1:7447 (a port in 1..65535)"),
    (["robot", "{scn}", "--id", "2", "--connect", "127.0.0.1"], "--connect: endpoint must"),
    (["team", "{scn}", "--processes", "--timeout", "nan", "--out", "{tmp}"],
     "--timeout: expected a number of seconds > 0"),
    (["map", "get", "tcp/127.0.0.1:7447", "--out", "{tmp}/m.json", "--timeout", "0"],
     "--timeout: expected a number of seconds > 0"),
])
def test_bad_network_options_give_one_line_naming_the_option(args, message, tmp_path,
                                                              monkeypatch):
    from typer.testing import CliRunner

    from mrslam.cli import app

    monkeypatch.setenv("MRSLAM_TEAM_KEY", KEY.decode())
    argv = [a.format(scn=CONFIGS / "two_robots.toml", tmp=tmp_path) for a in args]
    res = CliRunner().invoke(app, argv)
    assert res.exit_code == 1, res.output
    errors = [line for line in res.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and message in errors[0], res.output
    assert "Traceback" not in res.output

