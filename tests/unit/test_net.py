"""Team messages: exact round trips, rejection of bad input, and a fuzzed running leader."""

from __future__ import annotations

import math
import random

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrslam.errors import NetworkError
from mrslam.maps import LandmarkMap
from mrslam.net.schema import (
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


def _resign(body: dict, sender: int = 2, seq: int = 11, v: int = 1) -> bytes:
    payload = msgpack.packb(body, use_bin_type=True)
    return msgpack.packb({"v": v, "sender": sender, "seq": seq, "payload": payload,
                          "tag": compute_tag(KEY, sender, seq, payload)}, use_bin_type=True)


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
    (lambda b: b.update(type="teleport"), "bad_type"),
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
        decode(msgpack.packb({**env, "v": 2}), KEY)
    with pytest.raises(BadMessage, match="bad_tag"):
        decode(msgpack.packb({**env, "seq": env["seq"] + 1}), KEY)  # tag covers the seq
    with pytest.raises(BadMessage, match="bad_tag"):
        decode(raw, b"another key, 32 bytes long......")
    with pytest.raises(BadMessage, match="bad_encoding"):
        decode(b"\xc1garbage", KEY)
    with pytest.raises(BadMessage, match="oversized"):
        decode(b"\x00" * (17 * 2**20), KEY)
    with pytest.raises(BadMessage, match="bad_envelope"):
        decode(msgpack.packb({"v": 1}), KEY)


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
    if kind == 3:  # a validly signed replay of an old message
        return base
    if kind == 4:  # validly signed, unknown sender
        return _resign(body | {"robot_id": 42}, sender=42, seq=10**9)
    if kind == 5:  # validly signed, newer seq, corrupted arrays
        if body.get("type") == "map":
            body["map"]["covs"]["data"] = b"\x00" * len(body["map"]["covs"]["data"])
        else:
            body["pose"]["data"] = b"\xff" * 24
        return _resign(body, sender=env["sender"], seq=10**12 + rng.randrange(10**6))
    # validly signed, newer seq, a rendezvous that never happens
    if body.get("type") == "map":
        body["rendezvous"] = 99
    else:
        body["type"] = "map"
    return _resign(body, sender=env["sender"], seq=10**12 + rng.randrange(10**6))


@settings(max_examples=5, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 2**32))
def test_fuzzed_leader_rejects_everything_and_keeps_its_map(leader_with_state, seed):
    node = leader_with_state
    rng = random.Random(seed)
    good = [encode(_msg(rng.randrange(1, 30), rng.randrange(1000), sender=s, seq=1,
                        k=0), KEY) for s in (2, 3, 4)]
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
