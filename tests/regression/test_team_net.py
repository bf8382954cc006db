"""The networked team gives the in-process mission's global map, through reordering,
duplication, crashes and restarts, in one process and as five processes on 127.0.0.1."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mrslam.io.folders import global_map_from_dict
from mrslam.io.scenario import load_scenario
from mrslam.net.keys import TeamSecret
from mrslam.net.nodes import LeaderNode, run_follower
from mrslam.net.state import STATE_FILE, read_state
from mrslam.net.transport import InProcessTransport
from mrslam.sim.scenario import simulate
from mrslam.team import run_mission

KEY = b"team-key-for-tests-0123456789abc"
CONFIGS = Path(__file__).resolve().parents[2] / "configs"
#: the global map a networked leader builds (from the followers' maps; in process the smoother's
#: missions default to the joint graph)
KALMAN = {"team": {"global_map": "kalman"}}


@pytest.fixture(scope="module")
def four():
    scn = load_scenario(CONFIGS / "four_robots.toml", KALMAN)
    return scn, simulate(scn), run_mission(scn)


class Recorder(InProcessTransport):
    """Captures the followers' messages instead of delivering them (queries, such as the one
    for the leader's mission, still reach the leader on the same bus)."""

    def __init__(self, node: LeaderNode) -> None:
        super().__init__(node.transport.bus)  # type: ignore[attr-defined]
        self.sent: list[tuple[str, bytes]] = []

    def publish(self, key: str, payload: bytes) -> None:
        self.sent.append((key, payload))


def _follower_traffic(scn, sim, node) -> list[tuple[str, bytes]]:
    rec = Recorder(node)
    for r in (2, 3, 4):
        run_follower(scn, r, KEY, rec, sim=sim, linger_s=0)
    return rec.sent


def _follower_traffic_of_keys(scn, sim, node, robot) -> list[tuple[str, bytes]]:
    rec = Recorder(node)
    run_follower(scn, robot, KEY, rec, sim=sim, linger_s=0)
    return rec.sent


def _follower_traffic_of(scn, sim, node, robots) -> list[bytes]:
    rec = Recorder(node)
    for r in robots:
        run_follower(scn, r, KEY, rec, sim=sim, linger_s=0)
    return [raw for _key, raw in rec.sent]


def test_late_reordered_duplicated_messages_give_the_same_map(four, tmp_path):
    scn, sim, ref = four
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    traffic = _follower_traffic(scn, sim, node)
    rng = random.Random(3)
    shuffled = traffic + rng.sample(traffic, k=len(traffic) // 2)  # duplicates
    rng.shuffle(shuffled)  # reordered
    node.run(wait_s=0.0)  # the leader runs first: every map arrives late
    for _key, raw in shuffled:
        node.receive(raw)
    node.finish()
    assert node.missing == []
    assert node.result.global_map == ref.global_map
    assert node.rejected["replayed"] > 0  # duplicates were recognised, not merged twice


@pytest.fixture(scope="module")
def two():
    scn = load_scenario(CONFIGS / "two_robots.toml", {"filter": {"particles": 30}, **KALMAN})
    return scn, simulate(scn), run_mission(scn)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_shuffled_two_robot_traffic_loses_no_rendezvous(two, seed):
    """Two rendezvous from one follower, heartbeats in between: a map resent after a newer
    heartbeat was accepted is still merged (maps and heartbeats have separate windows)."""
    scn, sim, ref = two
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    rec = Recorder(node)
    run_follower(scn, 2, KEY, rec, sim=sim, linger_s=0)
    traffic = rec.sent
    rng = random.Random(seed)
    shuffled = traffic + rng.sample(traffic, k=len(traffic) // 2)
    rng.shuffle(shuffled)
    node.run(wait_s=0.0)
    for _key, raw in shuffled:
        node.receive(raw)
    node.finish()
    assert len(node.expected_keys) == 2 and node.missing == []
    assert node.result.global_map == ref.global_map
    # duplicates were recognised, not merged twice: an exact copy is refused as "replayed"
    # before any work, a resent map (new sequence number) as already merged or a duplicate
    assert node.kinds["map"] == 2
    assert (node.rejected["replayed"] + node.rejected["already_merged"]
            + node.rejected["duplicate"]) > 0


def test_a_robot_started_before_the_leader_loses_no_map(two):
    """The follower runs its whole route (and resends) before the leader exists."""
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


class _HeadStartClock:
    """A follower's clock: simulated (sleeping is instant) for the first ``head_s`` seconds,
    then stopped until the leader exists, real after that: a robot lingers 30 s before the
    leader starts in no time at all."""

    def __init__(self, leader_up: threading.Event, head_s: float) -> None:
        self.t = 0.0
        self.leader_up, self.head_s = leader_up, head_s

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        if self.t + dt >= self.head_s:
            self.leader_up.wait(120)
        if self.leader_up.is_set():
            time.sleep(dt)
        self.t += dt


def test_robots_started_30_s_before_the_leader_lose_no_map(four):
    """Every follower runs its route and lingers 30 s (simulated) with no leader on the bus;
    then the leader starts: every map is merged, every map acknowledged."""
    scn, sim, ref = four
    tr = InProcessTransport()
    leader_up = threading.Event()
    clocks = {r: _HeadStartClock(leader_up, 30.0) for r in (2, 3, 4)}
    stats: dict[int, dict[str, int]] = {}

    def follower(r: int) -> None:
        stats[r] = run_follower(scn, r, KEY, tr, sim=sim, linger_s=90, resend_s=0.25,
                                clock=clocks[r].now, sleep=clocks[r].sleep)

    threads = [threading.Thread(target=follower, args=(r,)) for r in clocks]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 120
    while min(c.t for c in clocks.values()) < 29.5 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert min(c.t for c in clocks.values()) >= 29.5 and not stats  # all waiting for a leader
    node = LeaderNode(scn, KEY, tr, sim=sim)
    leader_up.set()
    node.run(wait_s=20)
    for t in threads:
        t.join(60)
    assert node.missing == []
    assert node.result.global_map == ref.global_map
    assert stats == {r: {"sent": 1, "acked": 1} for r in (2, 3, 4)}


def test_a_leader_killed_after_any_state_write_resumes_the_same_map(two, monkeypatch,
                                                                     tmp_path):
    """A restarted leader re-runs its own filter from the start, so where it was killed matters
    only through the state file it left: restart from every state file the mission ever wrote
    (and from none), with every follower message resent, and get the undisturbed map."""
    import mrslam.net.nodes as nodes

    scn, sim, ref = two
    states: list[bytes] = []
    real_write = nodes.write_state

    def recording_write(path, state, key):
        real_write(path, state, key)
        states.append(path.read_bytes())

    monkeypatch.setattr(nodes, "write_state", recording_write)
    first = LeaderNode(scn, KEY, InProcessTransport(), state_dir=tmp_path / "s0", sim=sim)
    traffic = _follower_traffic_of(scn, sim, first, (2,))
    first.run(wait_s=0.0)
    for raw in traffic:
        first.receive(raw)
    first.finish()
    assert first.missing == [] and first.result.global_map == ref.global_map
    monkeypatch.setattr(nodes, "write_state", real_write)
    kill_points = [None, *dict.fromkeys(states)]  # distinct files, in the order written
    assert len(kill_points) >= 5  # accepted and merged, per rendezvous, and the final map
    for i, data in enumerate(kill_points):
        state = tmp_path / f"k{i}"
        state.mkdir()
        if data is not None:
            (state / STATE_FILE).write_bytes(data)
        again = LeaderNode(scn, KEY, InProcessTransport(), state_dir=state, sim=sim)
        if data is not None:
            assert again.mission == first.mission
        # a new mission (killed before its first write) needs the robot's maps re-signed
        resent = traffic if data is not None else _follower_traffic_of(scn, sim, again, (2,))
        again.run(wait_s=0.0)
        for raw in resent:
            again.receive(raw)
        again.finish()
        assert again.missing == [], f"kill point {i}"
        assert again.result.global_map == ref.global_map, f"kill point {i}"
        assert len(again.records()) == 2, f"kill point {i}"  # nothing merged twice


def test_leader_crash_and_restart_loses_nothing(four, tmp_path):
    scn, sim, ref = four
    state = tmp_path / "state"
    first = LeaderNode(scn, KEY, InProcessTransport(), state_dir=state, sim=sim)
    traffic = [raw for key, raw in _follower_traffic(scn, sim, first) if key.endswith("/map")]
    for _ in range(3500):  # past the first rendezvous (74 s), before the second (97 s)
        first.step()
    for raw in traffic:
        first.receive(raw)
    assert len(first.done) == 1
    merged = read_state(state / STATE_FILE, TeamSecret(KEY).state_key())
    first_mission = first.mission
    del first  # the leader process dies here
    second = LeaderNode(scn, KEY, InProcessTransport(), state_dir=state, sim=sim)
    assert second.mission == first_mission  # a restarted leader continues its mission
    assert len(second.done) == 1 and second.last_seq == {
        int(k): v for k, v in merged.last_seq.items()}
    second.run(wait_s=0.0)
    for raw in traffic:  # the followers resend what was not acknowledged
        second.receive(raw)
    second.finish()
    assert second.missing == []
    assert second.result.global_map == ref.global_map
    assert len(second.records()) == 3


def test_a_tampered_or_malformed_state_file_is_refused(four, tmp_path):
    """The state is sealed: it holds no readable map, every changed byte (sampled evenly over
    the whole file), a truncation or another team's key fails the AEAD tag; a validly sealed
    state with a wrong shape fails the strict validation; each with one line naming the
    problem, and the untouched file still resumes."""
    from mrslam.errors import NetworkError
    from mrslam.net.state import write_state

    scn, sim, _ = four
    state = tmp_path / "state"
    first = LeaderNode(scn, KEY, InProcessTransport(), state_dir=state, sim=sim)
    for _ in range(3500):
        first.step()
    for key, raw in _follower_traffic(scn, sim, first):
        if key.endswith("/map"):
            first.receive(raw)
    assert len(first.done) == 1
    path = state / STATE_FILE
    good = path.read_bytes()
    sk = TeamSecret(KEY).state_key()
    doc = read_state(path, sk).model_dump()
    x = doc["entries"][next(iter(doc["entries"]))]["map"]["means_m"][0][0]
    for plain in (b"means_m", json.dumps(x).encode(), first.mission.hex().encode()):
        assert plain not in good  # the map (and the mission) are unreadable without the key
    assert sorted(p.name for p in state.iterdir()) == [STATE_FILE]  # no plain global map

    def refused(data: bytes, match: str = "refusing to resume", node: bool = True) -> None:
        path.write_bytes(data)
        with pytest.raises(NetworkError, match=match) as ei:
            if node:
                LeaderNode(scn, KEY, InProcessTransport(), state_dir=state, sim=sim)
            else:
                read_state(path, sk)  # what a restarted leader reads first
        assert "\n" not in str(ei.value)

    positions = sorted({*range(0, len(good), max(1, len(good) // 300)), len(good) - 1})
    for i in positions:  # 100% of these one-byte edits are refused
        b = bytearray(good)
        b[i] ^= 0x08  # like 145.4 -> 945.4 in the plain text
        refused(bytes(b), node=i % 50 == 0)
    refused(good[:-1], "does not decrypt")
    refused(good[:30], "truncated")
    refused(b'{"schema": "mrslam.leader_state/2"}', "not a sealed leader state")
    path.write_bytes(good)
    with pytest.raises(NetworkError, match="does not decrypt with this team key"):
        LeaderNode(scn, b"another-team-secret-0123456789ab", InProcessTransport(),
                   state_dir=state, sim=sim)
    for change, field in (({"last_seq": []}, "state.last_seq"),
                          ({"mission": "zz"}, "state.mission"),
                          ({"done": [[2, -1]]}, "state.done.0.1"),
                          ({"accepted": True}, "state.accepted")):
        write_state(path, {**doc, **change}, sk)
        with pytest.raises(NetworkError, match=f"field '{field}'"):
            LeaderNode(scn, KEY, InProcessTransport(), state_dir=state, sim=sim)
    path.write_bytes(good)
    assert LeaderNode(scn, KEY, InProcessTransport(), state_dir=state, sim=sim).done == first.done


def test_a_silent_follower_does_not_stop_the_leader(four):
    scn, sim, ref = four
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    traffic = _follower_traffic(scn, sim, node)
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


def _done(state: Path) -> list[tuple[int, int]] | None:
    """The merged rendezvous in a leader's state file (None: no state yet)."""
    try:
        return read_state(state, TeamSecret(KEY).state_key()).done
    except Exception:  # not there yet
        return None


@pytest.mark.slow
def test_killed_processes_restart_and_the_map_is_the_same(four, tmp_path):
    """kill -9 of the leader at three points (at once, at its first state write, after its
    second merge) and of a robot before its rendezvous; all restarted: the same map, exit 0."""
    _, _, ref = four
    env = dict(os.environ, MRSLAM_TEAM_KEY=KEY.decode())
    ep = f"tcp/127.0.0.1:{_free_port()}"
    out = tmp_path / "leader"
    state = out / STATE_FILE
    scn = str(CONFIGS / "four_robots.toml")

    def start_leader() -> subprocess.Popen[bytes]:
        return _cli("leader", scn, "--listen", ep, "--out", str(out), "--wait", "60", env=env)

    def kill_when(p: subprocess.Popen[bytes], ready, what: str) -> None:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and p.poll() is None and not ready():
            time.sleep(0.01)
        assert p.poll() is None, f"the leader ended before {what}"
        assert ready(), f"the leader never reached {what}"
        p.kill()
        p.wait(10)

    leader = start_leader()
    robots = {r: _cli("robot", scn, "--id", str(r), "--connect", ep, "--linger", "120",
                      env=env) for r in (2, 3, 4)}
    seen: list[list[tuple[int, int]]] = []
    try:
        robots[3].kill()  # robot 3 dies at once: it has not met the leader yet
        robots[3].wait(10)
        time.sleep(0.5)
        leader.kill()  # kill point 1: during start-up, before any state
        leader.wait(10)
        leader = start_leader()
        kill_when(leader, lambda: _done(state) is not None, "its first state write")
        seen.append(_done(state) or [])
        robots[3] = _cli("robot", scn, "--id", "3", "--connect", ep, "--linger", "120",
                         env=env)
        leader = start_leader()
        kill_when(leader, lambda: len(_done(state) or []) >= 2, "its second merge")
        seen.append(_done(state) or [])
        leader = start_leader()
        out_text, _ = leader.communicate(timeout=240)
        assert leader.returncode == 0, out_text.decode()
        codes = {r: p.wait(180) for r, p in robots.items()}
    finally:
        for p in [leader, *robots.values()]:
            if p.poll() is None:
                p.kill()
    assert codes == {2: 0, 3: 0, 4: 0}  # every robot's maps were acknowledged
    final = _done(state)
    assert final is not None and all(set(s) <= set(final) for s in seen)  # nothing lost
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
        # a wrong key gets no answer at all (the map is unreadable without a key)
        assert bad.returncode == 1 and "does not know this key" in bad.stderr
    finally:
        for p in [leader, *robots]:
            if p.poll() is None:
                p.kill()


def test_a_previous_missions_capture_is_rejected(two):
    """Messages captured in one mission and replayed into the next are refused, and the real
    robot of the new mission is not locked out (all its maps merge)."""
    scn, sim, ref = two
    old = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    rec_old = Recorder(old)
    run_follower(scn, 2, KEY, rec_old, sim=sim, linger_s=0)
    new = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    assert new.mission != old.mission
    for _key, raw in rec_old.sent:
        assert new.receive(raw) is False
    assert new.accepted == 0 and new.rejected["wrong_mission"] == len(rec_old.sent)
    rec_new = Recorder(new)
    run_follower(scn, 2, KEY, rec_new, sim=sim, linger_s=0)
    new.run(wait_s=0.0)
    for _key, raw in rec_old.sent + rec_new.sent:
        new.receive(raw)
    new.finish()
    assert new.missing == [] and new.result.global_map == ref.global_map


def test_forged_identities_and_huge_seqs_lock_nobody_out(four):
    """Robot 3's own key cannot speak for robot 2, nor push robot 2's heartbeat window ahead."""
    from mrslam.net.keys import RobotKey, derive_robot_key
    from mrslam.net.schema import PoseMessage, encode

    scn, sim, _ = four
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    k3 = RobotKey(3, derive_robot_key(KEY, 3))
    hb = PoseMessage(3, 2**62 - 1, 1.0, np.zeros(3), np.eye(3))
    raw3 = encode(hb, k3, node.mission)
    import msgpack

    env = msgpack.unpackb(raw3, raw=False)
    for fake in ({"sender": 2}, {"sender": 2, "link": 2}):
        assert node.receive(msgpack.packb({**env, **fake})) is False
    assert node.rejected["forged_sender"] == 1 and node.rejected["bad_tag"] == 1
    assert 2 not in node.last_seq
    assert node.receive(raw3) is True  # robot 3 may push its own window...
    real2 = PoseMessage(2, 5, 1.0, np.zeros(3), np.eye(3))
    assert node.receive(encode(real2, KEY, node.mission)) is True  # ...not robot 2's


def test_every_forged_identity_is_refused(four):
    """Each follower's own key, and the right robot ids under another team's secret, speaking
    for every other robot (as sender, as link, or both), with a map and a heartbeat: 100%
    refused, and nothing in the leader changes."""
    import msgpack

    from mrslam.net.keys import RobotKey, derive_robot_key
    from mrslam.net.schema import MapMessage, PoseMessage, decode, encode

    scn, sim, _ = four
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    traffic = {int(k.split("/")[3]): raw for k, raw in _follower_traffic(scn, sim, node)
               if k.endswith("/map")}
    maps = {r: decode(raw, KEY) for r, raw in traffic.items()}
    other_team = b"another-team-secret-0123456789ab"
    forged = []
    for a in (2, 3, 4):
        ka = RobotKey(a, derive_robot_key(KEY, a))
        for b in (2, 3, 4, 1, 0, 99):
            if b == a:
                continue
            m = maps[a]
            as_b = MapMessage(b, m.seq, m.time_s, m.rendezvous, m.map, m.pose, m.pose_cov,
                              m.z_other_self)
            for msg in (m, PoseMessage(a, 10**12, 1.0, np.zeros(3), np.eye(3))):
                env = msgpack.unpackb(encode(msg, ka, node.mission), raw=False)
                for fake in ({"sender": b}, {"link": b}, {"sender": b, "link": b}):
                    forged.append(msgpack.packb({**env, **fake}))
            if b > 0:  # the impostor's robot id is right, its team secret is not
                forged.append(encode(as_b, RobotKey(b, derive_robot_key(other_team, b)),
                                     node.mission))
    before = (dict(node.last_seq), set(node.digests), set(node.done), node.accepted)
    assert all(node.receive(raw) is False for raw in forged)
    assert sum(node.rejected.values()) == len(forged) >= 100
    assert set(node.rejected) <= {"bad_tag", "forged_sender", "unknown_sender", "bad_field"}
    assert (dict(node.last_seq), set(node.digests), set(node.done), node.accepted) == before


def test_map_queries_are_authenticated_sealed_and_bound_to_the_nonce(two):
    from mrslam.errors import NetworkError
    from mrslam.net.keys import RobotKey, derive_robot_key
    from mrslam.net.nodes import request
    from mrslam.net.transport import global_map_key

    scn, sim, ref = two
    tr = InProcessTransport()
    node = LeaderNode(scn, KEY, tr, sim=sim)
    run_follower(scn, 2, KEY, tr, sim=sim, linger_s=0)
    node.run(wait_s=0.5)
    gm = global_map_from_dict(json.loads(request(tr, KEY, 0, "team", "global_map")))
    assert gm == node.result.global_map == ref.global_map
    k2 = RobotKey(2, derive_robot_key(KEY, 2))
    assert global_map_from_dict(json.loads(request(tr, k2, 2, "team", "global_map"))) == gm
    # no key, garbage, or another team's key: no answer at all
    assert tr.query(global_map_key("team"), b"") is None
    assert tr.query(global_map_key("team"), b"\x93\x01\x02\x03") is None
    with pytest.raises(NetworkError, match="no global map"):
        request(tr, b"another-team-secret-0123456789ab", 0, "team", "global_map", 0.1)

    class Replayer(InProcessTransport):
        """A fake endpoint serving one captured (genuine, signed) reply to every query."""

        def __init__(self, reply: bytes):
            super().__init__()
            self.reply = reply

        def query(self, key: str, payload: bytes = b"", timeout_s: float = 5.0) -> bytes:
            return self.reply

    captured: list[bytes] = []

    class Tap(InProcessTransport):
        def query(self, key: str, payload: bytes = b"", timeout_s: float = 5.0):
            out = super().query(key, payload, timeout_s)
            captured.append(out)
            return out

    request(Tap(tr.bus), KEY, 0, "team", "global_map")
    for plain in (b"mrslam.global_map/1", b"means_m", b"sources"):
        assert plain not in captured[0]  # a tap on the network sees ciphertext only
    with pytest.raises(NetworkError, match="replayed"):
        request(Replayer(captured[0]), KEY, 0, "team", "global_map")
    with pytest.raises(NetworkError, match="failed authentication"):
        request(Replayer(captured[0]), k2, 2, "team", "global_map")


def test_a_replay_flood_of_a_captured_map_does_not_starve_the_robot(two):
    """20,000 copies of robot 2's first map (captured in this mission, so tag, mission and
    freshness all pass) right before its second map: the copies are refused as copies without
    spending robot 2's rate budget, and the second map is merged."""
    scn, sim, ref = two
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim)
    traffic = [raw for key, raw in _follower_traffic_of_keys(scn, sim, node, 2)
               if key.endswith("/map")]
    node.run(wait_s=0.0)
    first, *rest = traffic
    assert node.receive(first) is True and len(node.done) == 1
    n = 20_000
    t0 = time.monotonic()
    assert not any(node.receive(first) for _ in range(n))
    assert time.monotonic() - t0 < 60  # cheap: tag, mission, one set lookup
    assert node.rejected["replayed"] == n and node.rejected["rate_limited"] == 0
    for raw in rest:
        node.receive(raw)
    node.finish()
    assert node.missing == [] and node.result.global_map == ref.global_map


def test_an_unauthenticated_flood_loses_no_map(two, caplog):
    """200k five-byte messages on the follower's keys over Zenoh on loopback while the real
    follower talks to the leader: every map arrives, the flood is counted, not logged per line."""
    import logging
    import threading

    from mrslam.net.transport import ZenohTransport, map_key, pose_key

    scn, sim, ref = two
    ep = f"tcp/127.0.0.1:{_free_port()}"
    leader_tr = ZenohTransport(listen=[ep])
    robot_tr = ZenohTransport(connect=[ep])
    attacker = ZenohTransport(connect=[ep])
    n_flood = 200_000
    try:
        node = LeaderNode(scn, KEY, leader_tr, sim=sim)
        stats: dict[str, int] = {}
        follower = threading.Thread(target=lambda: stats.update(run_follower(
            scn, 2, KEY, robot_tr, sim=sim, linger_s=30, resend_s=0.2)))

        def flood() -> None:
            junk = b"\x00" * 5
            keys = (map_key("team", 2), pose_key("team", 2))
            for i in range(n_flood):
                attacker.publish(keys[i & 1], junk)

        flooder = threading.Thread(target=flood)
        with caplog.at_level(logging.INFO, logger="mrslam.net"):
            follower.start()
            flooder.start()
            node.run(wait_s=30)
            flooder.join(60)
            follower.join(60)
    finally:
        for tr in (attacker, robot_tr, leader_tr):
            tr.close()
    assert node.missing == []
    assert node.result.global_map == ref.global_map
    assert stats == {"sent": 2, "acked": 2}
    assert node.rejected["bad_encoding"] > n_flood // 10  # the flood did reach the leader
    assert node.rejected["inbox_full"] == 0
    assert sum(r.levelno >= logging.WARNING for r in caplog.records) < 5
    assert any("rejected" in r.getMessage() for r in caplog.records)  # the summary line


def _team_on(scn, events) -> LeaderNode:
    """The networked team (leader and its followers on one in-process bus) on a stream."""
    node = LeaderNode(scn, KEY, InProcessTransport(), events=events)
    rec = Recorder(node)
    for r in sorted(node.followers):
        run_follower(scn, r, KEY, rec, events=events, linger_s=0)
    node.run(wait_s=0.0)
    for _key, raw in rec.sent:
        node.receive(raw)
    node.finish()
    assert node.missing == []
    return node


def test_a_team_run_from_a_csv_log_gives_the_in_process_map(two, tmp_path):
    """The leader and the follower read a CSV log written from the simulator's events: the
    networked global map equals the in-process mission's on the simulator; and it is the log
    they run on: a log of another seed's simulation gives the in-process map of that log."""
    from mrslam.io.csvlog import read_log, write_log
    from mrslam.sim.events import simulation_events

    scn, sim, ref = two
    log = read_log(write_log(tmp_path / "log", simulation_events(sim)))
    node = _team_on(scn, log)
    assert len(node.expected_keys) == 2 and all(rv.accepted for rv in node.result.rendezvous)
    assert node.result.global_map == ref.global_map
    other_scn = load_scenario(CONFIGS / "two_robots.toml",
                              {"filter": {"particles": 30}, "seed": 7})
    other = read_log(write_log(tmp_path / "other", simulation_events(simulate(other_scn))))
    got = _team_on(scn, other).result.global_map
    assert got == run_mission(scn, events=other).global_map
    assert got != ref.global_map


@pytest.mark.slow
def test_team_processes_on_a_csv_log_equal_the_in_process_run(tmp_path):
    """`mrslam team --processes --log DIR`: the leader and the robot processes read the log and
    give the global map of the in-process mission on it."""
    from mrslam.io.csvlog import read_log, write_log
    from mrslam.sim.events import simulation_events

    scn = load_scenario(CONFIGS / "two_robots.toml", KALMAN)
    log = write_log(tmp_path / "log", simulation_events(simulate(scn)))
    ref = run_mission(scn, events=read_log(log))
    out = tmp_path / "team"
    p = _cli("team", str(CONFIGS / "two_robots.toml"), "--processes", "--log", str(log),
             "--out", str(out), "--timeout", "240")
    stdout, _ = p.communicate(timeout=300)
    assert p.returncode == 0, stdout.decode()
    gm = global_map_from_dict(json.loads((out / "global_map.json").read_text()))
    assert gm == ref.global_map
