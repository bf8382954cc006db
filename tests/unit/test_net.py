"""Team messages: exact round trips, rejection of bad input, and a fuzzed running leader."""

from __future__ import annotations

import math
import random
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrslam.errors import NetworkError
from mrslam.maps import LandmarkMap
from mrslam.net.keys import RobotKey, derive_robot_key, load_keys, write_robot_key
from mrslam.net.schema import (
    FRESHNESS_S,
    AckMessage,
    BadMessage,
    MapMessage,
    PoseMessage,
    compute_tag,
    decode,
    encode,
    team_key,
)

KEY = b"0123456789abcdef0123456789abcdef"


def _map(n: int, rng: np.random.Generator, robot: int = 2) -> LandmarkMap:
    A = rng.normal(size=(n, 2, 2))
    covs = A @ np.swapaxes(A, 1, 2) + 0.01 * np.eye(2)
    return LandmarkMap(ids=rng.permutation(10 * n + 1)[:n], means=rng.normal(size=(n, 2)) * 50,
                       covs=covs, signatures=rng.uniform(0, 3, (n, 2)),
                       counts=rng.integers(1, 50, n), robot_id=robot)


def _msg(n: int = 5, seed: int = 0, sender: int = 2, seq: int = 11, k: int = 0) -> MapMessage:
    rng = np.random.default_rng(seed)
    return MapMessage(sender, seq, 12.5, k, _map(n, rng, sender), rng.normal(size=3),
                      np.eye(3) * 0.01, np.array([12.0, 0.3]))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 300), st.integers(0, 2**31), st.integers(1, 50), st.integers(0, 2**40))
def test_map_message_round_trips_exactly(n, seed, sender, seq):
    m = _msg(n, seed, sender, seq)
    assert decode(encode(m, KEY), KEY) == m


def test_pose_and_ack_round_trip():
    p = PoseMessage(3, 7, 1.5, np.array([1.0, 2.0, 0.1]), np.eye(3))
    assert decode(encode(p, KEY), KEY) == p
    a = AckMessage(1, 2, 3.0, 4, (0, 1, 2))
    assert decode(encode(a, KEY), KEY) == a


def _env(raw: bytes) -> dict:
    return msgpack.unpackb(raw, raw=False)


def _resign(body: dict, sender: int = 2, seq: int = 11, v: int = 2, mission: bytes = b"",
            kind: str | None = None, sent_at: float = 1.0) -> bytes:
    kind = "map" if kind is None else kind
    payload = msgpack.packb(body, use_bin_type=True)
    k = derive_robot_key(KEY, sender)
    return msgpack.packb({"v": v, "kind": kind, "sender": sender, "link": sender,
                          "mission": mission, "seq": seq, "sent_at": sent_at, "payload": payload,
                          "tag": compute_tag(k, kind, sender, sender, mission, seq, sent_at,
                                             payload)}, use_bin_type=True)


def _body(m: MapMessage) -> dict:
    return msgpack.unpackb(_env(encode(m, KEY))["payload"], raw=False)


def _nan_means(b):
    a = np.frombuffer(b["map"]["means"]["data"]).copy()
    a[0] = math.nan
    b["map"]["means"]["data"] = a.tobytes()


def _bad_cov(b):
    a = np.frombuffer(b["map"]["covs"]["data"]).copy().reshape(-1, 2, 2)
    a[0] = [[1.0, 2.0], [2.0, 1.0]]  # symmetric, not positive definite
    b["map"]["covs"]["data"] = a.tobytes()


@pytest.mark.parametrize("mutate, reason", [
    (lambda b: b["map"]["means"].update(shape=[5, 3]), "bad_shape"),
    (lambda b: b["map"]["means"].update(dtype="<f4"), "bad_dtype"),
    (lambda b: b["map"].update(ids={"dtype": "<i8", "shape": [5], "data": b"x"}), "bad_shape"),
    (_nan_means, "not_finite"),
    (_bad_cov, "not_pd"),
    (lambda b: b.update(type="pose"), "bad_type"),
    (lambda b: b.update(time_s=float("inf")), "bad_field"),
    (lambda b: b.update(rendezvous=-1), "bad_field"),
    (lambda b: b.pop("pose"), "bad_payload"),
    (lambda b: b.update(robot_id=9), "bad_field"),
])
def test_bad_content_is_rejected_with_a_reason(mutate, reason):
    b = _body(_msg())
    mutate(b)
    with pytest.raises(BadMessage) as ei:
        decode(_resign(b), KEY)
    assert ei.value.reason == reason


def test_envelope_checks():
    raw = encode(_msg(), KEY)
    env = _env(raw)
    with pytest.raises(BadMessage, match="bad_version"):
        decode(msgpack.packb({**env, "v": 1}), KEY)
    with pytest.raises(BadMessage, match="bad_tag"):
        decode(msgpack.packb({**env, "seq": env["seq"] + 1}), KEY)  # tag covers the seq
    with pytest.raises(BadMessage, match="bad_tag"):
        decode(raw, b"another key, 32 bytes long......")
    with pytest.raises(BadMessage, match="bad_encoding"):
        decode(b"\xc1garbage", KEY)
    with pytest.raises(BadMessage, match="oversized"):
        decode(b"\x00" * (17 * 2**20), KEY)
    with pytest.raises(BadMessage, match="bad_envelope"):
        decode(msgpack.packb({"v": 2}), KEY)


def test_sizes_that_would_exhaust_memory_are_refused_first():
    """Each guard gives its reason before the work it guards: message size before decoding,
    landmark count before any array, string/array/nesting limits inside MessagePack, a shape
    whose product is huge before allocating, and ack lists."""
    from mrslam.net.schema import MAX_LANDMARKS

    b = _body(_msg())
    n = MAX_LANDMARKS + 1
    b["map"]["ids"] = {"dtype": "<i8", "shape": [n], "data": b"\0" * (8 * n)}
    with pytest.raises(BadMessage, match=r"oversized: map\.ids: 100001 landmarks"):
        decode(_resign(b), KEY)
    b = _body(_msg())
    b["map"]["means"]["shape"] = [2**40, 2]  # 8 TB claimed, 80 bytes sent
    with pytest.raises(BadMessage, match="bad_shape"):
        decode(_resign(b), KEY)
    env = _env(encode(_msg(), KEY))
    for bad in (msgpack.packb({**env, "kind": "m" * 100}),  # an envelope string > 64
                b"\x91" * 100_000 + b"\xc0",  # nested 100,000 deep
                msgpack.packb({**env, "tag": [0] * 100})):  # an envelope array > 16
        with pytest.raises(BadMessage) as ei:
            decode(bad, KEY)
        assert ei.value.reason in ("bad_encoding", "bad_envelope")
    ack = {"type": "ack", "time_s": 1.0, "robot": 2, "done": list(range(20_000))}
    with pytest.raises(BadMessage, match="bad_encoding"):  # a payload array > 10,000
        decode(_resign(ack, kind="ack"), KEY)
    with pytest.raises(BadMessage, match="oversized"):
        decode(b"\x00" * (16 * 2**20 + 1), KEY)


def test_key_and_state_files_are_read_with_a_bound(tmp_path, monkeypatch):
    import mrslam.net.state as state
    from mrslam.net.keys import MAX_KEY_BYTES, TeamSecret

    with pytest.raises(NetworkError, match="longer than 4096 bytes") as ei:
        load_keys("/dev/zero")  # endless: read with a bound, not whole
    assert "\n" not in str(ei.value)
    big = tmp_path / "big.key"
    big.write_bytes(b"k" * (MAX_KEY_BYTES + 1))
    with pytest.raises(NetworkError, match="longer than"):
        load_keys(big)
    monkeypatch.setenv("MRSLAM_TEAM_KEY", "k" * (MAX_KEY_BYTES + 1))
    with pytest.raises(NetworkError, match="MRSLAM_TEAM_KEY: longer than"):
        load_keys()
    sk = TeamSecret(KEY).state_key()
    path = tmp_path / state.STATE_FILE
    doc = {"leader_id": 1, "scenario": "cd" * 32, "team": "team", "robots": [1, 2],
           "mission": "ab" * 16, "last_seq": {}, "done": [], "digests": [],
           "entries": {}, "records": [{"pad": "x" * 5000}], "pending": [], "rejected": {},
           "accepted": 0, "quarantined": []}
    state.write_state(path, doc, sk)
    assert state.read_state(path, sk).leader_id == 1
    monkeypatch.setattr(state, "MAX_STATE_BYTES", 4096)
    with pytest.raises(NetworkError, match="larger than the limit of 4096 bytes"):
        state.read_state(path, sk)
    with pytest.raises(NetworkError, match="larger than the limit"):
        state.read_state(Path("/dev/zero"), sk)


def test_a_robot_cannot_speak_for_another():
    """Per-robot link keys: robot 3's key signs robot 3's messages only; claiming to be
    robot 2 (as sender or as link) fails, and so does a push of robot 2's seq to 2^62 - 1."""
    k3 = RobotKey(3, derive_robot_key(KEY, 3))
    m3 = _msg(sender=3)
    assert decode(encode(m3, k3), KEY) == m3
    with pytest.raises(NetworkError, match="cannot sign for robot 2"):
        encode(_msg(sender=2), k3)
    forged = _env(encode(_msg(sender=3, seq=2**62 - 1), k3))
    for fake in ({"sender": 2}, {"sender": 2, "link": 2}):
        with pytest.raises(BadMessage) as ei:
            decode(msgpack.packb({**forged, **fake}), KEY)
        assert ei.value.reason in ("forged_sender", "bad_tag")
    with pytest.raises(BadMessage, match="bad_field"):
        decode(encode(_msg(seq=2**62), KEY), KEY)  # out of range even when signed
    assert derive_robot_key(KEY, 2) != derive_robot_key(KEY, 3)


def test_mission_and_freshness_are_checked():
    a, b = b"A" * 16, b"B" * 16
    raw = encode(_msg(), KEY, mission=a, sent_at=1000.0)
    assert decode(raw, KEY, a, now=1010.0) == _msg()
    with pytest.raises(BadMessage, match="wrong_mission"):
        decode(raw, KEY, b, now=1010.0)
    with pytest.raises(BadMessage, match="stale"):
        decode(raw, KEY, a, now=1000.0 + 10 * FRESHNESS_S)
    env = _env(raw)
    with pytest.raises(BadMessage, match="bad_tag"):  # the tag covers mission and time
        decode(msgpack.packb({**env, "mission": b}), KEY, b)
    with pytest.raises(BadMessage, match="bad_tag"):
        decode(msgpack.packb({**env, "sent_at": 1500.0}), KEY, a, now=1500.0)


def test_robot_key_files(tmp_path, monkeypatch):
    f = tmp_path / "r2.key"
    write_robot_key(f, KEY, 2)
    assert (f.stat().st_mode & 0o777) == 0o600
    k = load_keys(f)
    assert isinstance(k, RobotKey) and k.robot_id == 2 and k.key == derive_robot_key(KEY, 2)
    assert "hidden" in repr(k) and KEY.hex() not in repr(k)
    f.write_text("mrslam-robot-key/1 2 abc\n")
    with pytest.raises(NetworkError, match="64 hex"):
        load_keys(f)


def test_team_key_sources(tmp_path, monkeypatch):
    monkeypatch.delenv("MRSLAM_TEAM_KEY", raising=False)
    with pytest.raises(NetworkError, match="MRSLAM_TEAM_KEY"):
        team_key()
    monkeypatch.setenv("MRSLAM_TEAM_KEY", "short")
    with pytest.raises(NetworkError, match="16 bytes"):
        team_key()
    f = tmp_path / "key"
    f.write_text("a-long-enough-team-key\n")
    assert team_key(str(f)) == b"a-long-enough-team-key"


# ------------------------------------------------------------------- a running leader
@pytest.fixture(scope="module")
def leader_with_state(configs_dir_mod):
    """A leader of four_robots that has merged every follower, in-process."""
    from mrslam.io.scenario import load_scenario
    from mrslam.net.nodes import LeaderNode, run_follower
    from mrslam.net.transport import InProcessTransport
    from mrslam.sim.scenario import simulate

    scn = load_scenario(configs_dir_mod / "four_robots.toml", {"filter": {"particles": 20}})
    sim = simulate(scn)
    tr = InProcessTransport()
    node = LeaderNode(scn, KEY, tr, sim=sim)
    for r in (2, 3, 4):
        run_follower(scn, r, KEY, tr, sim=sim, linger_s=0)
    node.run(wait_s=0.5)
    assert node.missing == []
    return node


@pytest.fixture(scope="module")
def configs_dir_mod():
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / "configs"


def _snapshot(node):
    gm = node.merger.global_map
    return (gm.map.means.copy(), gm.map.covs.copy(), [dict(s) for s in gm.sources],
            dict(node.last_seq), set(node.done))


def _malformed(rng: random.Random, good: list[bytes]) -> bytes:
    kind = rng.randrange(7)
    base = rng.choice(good)
    if kind == 0:  # random bytes
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
    if kind == 1:  # bit flips in a valid message
        b = bytearray(base)
        for _ in range(rng.randrange(1, 8)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        return bytes(b)
    if kind == 2:  # truncated
        return base[: rng.randrange(len(base))]
    env = _env(base)
    body = msgpack.unpackb(env["payload"], raw=False)
    m = env["mission"]
    if kind == 3:  # a validly signed replay of an old message
        return base
    if kind == 4:  # validly signed, unknown sender
        return _resign(body | {"robot_id": 42}, sender=42, seq=10**9, mission=m)
    if kind == 5:  # validly signed, newer seq, corrupted arrays
        if body.get("type") == "map":
            body["map"]["covs"]["data"] = b"\x00" * len(body["map"]["covs"]["data"])
        else:
            body["pose"]["data"] = b"\xff" * 24
        return _resign(body, sender=env["sender"], seq=10**12 + rng.randrange(10**6),
                       mission=m, sent_at=time.time())
    # validly signed, newer seq, a rendezvous that never happens
    if body.get("type") == "map":
        body["rendezvous"] = 99
    else:
        body["type"] = "map"
    return _resign(body, sender=env["sender"], seq=10**12 + rng.randrange(10**6), mission=m,
                   sent_at=time.time())


@settings(max_examples=5, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 2**32))
def test_fuzzed_leader_rejects_everything_and_keeps_its_map(leader_with_state, seed):
    node = leader_with_state
    rng = random.Random(seed)
    good = [encode(_msg(rng.randrange(1, 30), rng.randrange(1000), sender=s, seq=1,
                        k=0), KEY, node.mission) for s in (2, 3, 4)]
    before = _snapshot(node)
    rejected_before = sum(node.rejected.values())
    n = 800  # 5 examples x 800 = 4,000 malformed messages
    for _ in range(n):
        assert node.receive(_malformed(rng, good)) is False
    after = _snapshot(node)
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])
    assert before[2:] == after[2:]
    assert sum(node.rejected.values()) - rejected_before == n


@pytest.mark.parametrize("command", [["robot", "--id", "2"], ["leader"], ["team", "--processes"]])
def test_node_commands_refuse_a_bad_log_in_one_line(command, configs_dir_mod, tmp_path,
                                                    monkeypatch):
    """``--log DIR`` (as ``mrslam run --log``): an unreadable log stops the robot, the leader
    and the team before they touch the network or start a process, with one line naming the
    file, row and column."""
    from typer.testing import CliRunner

    from mrslam.cli import app

    monkeypatch.setenv("MRSLAM_TEAM_KEY", KEY.decode())
    log = tmp_path / "log"
    log.mkdir()
    (log / "meta.csv").write_text("key,value\nformat,mrslam-log-1\ndt_s,0.05\n")
    (log / "odometry.csv").write_text("t_s,robot_id,v_mps,steer_rad\n0,1,fast,0\n")
    (log / "landmarks.csv").write_text("t_s,robot_id,range_m,bearing_rad,landmark_id,width_m,"
                                       "height_m\n")
    out = tmp_path / "out"
    scn = str(configs_dir_mod / "two_robots.toml")
    res = CliRunner().invoke(app, [command[0], scn, *command[1:], "--log", str(log),
                                   *(["--out", str(out)] if command[0] != "robot" else [])])
    assert res.exit_code == 1, res.output
    err = res.output.strip()
    assert "\n" not in err and "odometry.csv: row 2, column v_mps" in err, err
    assert not out.exists()  # nothing was written: no state, no logs/, no processes
