"""One robot with a valid key, buggy or compromised, cannot hurt the team (issue 26).

Four robots (``four_robots.toml``): robot 2 plays the compromised robot, robots 3 and 4 are
honest. Robot 2's genuine messages are recorded once, then rewritten and re-signed with its
key: values of 1e300, scrambled maps, 99,000 invented landmarks, shared landmarks moved 50 m
with a tiny covariance, a forged first map, a merge that raises, another mission's state. The
leader never crashes, and its global map is the one it makes without robot 2 (or, where robot
2's honest maps are accepted, the honest run's), to the bit where the maths is the same.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mrslam.errors import NetworkError
from mrslam.io.scenario import load_scenario
from mrslam.maps import LandmarkMap
from mrslam.net.nodes import LeaderNode, run_follower
from mrslam.net.schema import MapMessage, authenticate, decode, encode
from mrslam.net.transport import InProcessTransport
from mrslam.sim.scenario import simulate
from mrslam.team.rendezvous import MissionLeader

KEY = b"team-key-for-tests-0123456789abc"
MISSION = bytes(range(16))
CONFIGS = Path(__file__).resolve().parents[2] / "configs"
BAD = 2


class Recorder(InProcessTransport):
    """Captures the followers' messages instead of delivering them."""

    def __init__(self, node: LeaderNode) -> None:
        super().__init__(node.transport.bus)  # type: ignore[attr-defined]
        self.sent: list[tuple[str, bytes]] = []

    def publish(self, key: str, payload: bytes) -> None:
        self.sent.append((key, payload))


def new_leader(scn, sim, state_dir: Path | None = None) -> LeaderNode:
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim, state_dir=state_dir,
                      freshness_s=1e9)
    node.mission = MISSION  # one mission for every leader here: the recorded traffic fits all
    return node


def record(name: str) -> tuple:
    """The scenario, its simulation and every follower's recorded messages."""
    scn = load_scenario(CONFIGS / name)
    sim = simulate(scn)
    node = new_leader(scn, sim)
    traffic: dict[int, list[bytes]] = {}
    for r in sorted(node.followers):
        rec = Recorder(node)
        run_follower(scn, r, KEY, rec, sim=sim, linger_s=0)
        traffic[r] = [raw for _key, raw in rec.sent]
    return scn, sim, traffic


@pytest.fixture(scope="module")
def four():
    """Four robots, one rendezvous each."""
    return record("four_robots.toml")


@pytest.fixture(scope="module")
def two():
    """Two robots, two rendezvous of robot 2."""
    return record("two_robots.toml")


def run(world, robot2: list[bytes] | None, state_dir: Path | None = None) -> LeaderNode:
    """The leader with the honest robots' messages and ``robot2``'s (late, after its own run)."""
    scn, sim, traffic = world
    node = new_leader(scn, sim, state_dir)
    node.run(wait_s=0.0)
    for raw in [*(raw for r in sorted(traffic) if r != BAD for raw in traffic[r]),
                *(robot2 or [])]:
        node.receive(raw)
    node.finish()
    return node


def without_bad(world):
    return run(world, None).result.global_map


def with_honest(world):
    node = run(world, world[2][BAD])
    assert BAD in node.result.global_map.robots
    return node.result.global_map


@pytest.fixture(scope="module")
def without(four):
    return without_bad(four)


@pytest.fixture(scope="module")
def honest(four):
    return with_honest(four)


def rewrite(traffic: list[bytes], change, first_only: bool = False) -> list[bytes]:
    """Robot 2's messages with every map message's map changed by ``change(map, k)`` and
    re-signed with its key (the first rendezvous only with ``first_only``)."""
    out = []
    for raw in traffic:
        msg = decode(raw, KEY, MISSION)
        if isinstance(msg, MapMessage) and not (first_only and msg.rendezvous > 0):
            msg = replace(msg, map=change(msg.map, msg.rendezvous))
        out.append(encode(msg, KEY, MISSION))
    return out


def with_means(m: LandmarkMap, means: np.ndarray, covs: np.ndarray | None = None) -> LandmarkMap:
    return replace(m, means=np.asarray(means, float), covs=m.covs if covs is None else covs)


def scrambled(m: LandmarkMap, k: int) -> LandmarkMap:
    rng = np.random.default_rng(100 + k)
    return with_means(m, m.means + rng.normal(0.0, 80.0, m.means.shape))


def test_huge_values_are_refused_at_the_schema(four, without):
    traffic = four[2]

    def huge(m: LandmarkMap, k: int) -> LandmarkMap:
        means = m.means.copy()
        means[0] = 1e300
        return with_means(m, means)

    node = run(four, rewrite(traffic[BAD], huge))
    assert node.rejected["out_of_bounds"] >= 1
    assert not any(f == BAD for f, _ in node.done)
    assert node.result.global_map == without


def test_a_merge_that_raises_is_quarantined_and_never_replayed(four, without, tmp_path,
                                                               monkeypatch):
    """Whatever raises while robot 2's map is merged (here a ValueError, as scipy raised on
    1e300) is contained: the map is quarantined with its reason, the leader goes on, and a
    leader restarted from the state does not replay it."""
    traffic = four[2]
    real = MissionLeader.receive

    def fragile(desk, snap, fm, keyframe=None):
        if fm.robot_id == BAD:
            raise ValueError("array must not contain infs or NaNs")
        return real(desk, snap, fm, keyframe)

    monkeypatch.setattr(MissionLeader, "receive", fragile)
    node = run(four, traffic[2], tmp_path)
    assert node.quarantined and all(f == BAD for f, _ in node.quarantined)
    assert all("ValueError" in why for why in node.quarantined.values())
    assert node.result.global_map == without
    monkeypatch.setattr(MissionLeader, "receive", real)
    again = new_leader(four[0], four[1], tmp_path)  # resumes: nothing of robot 2 pending
    assert again.quarantined == node.quarantined
    assert not any(f == BAD for f, _ in again.pending)
    for raw in traffic[2]:  # robot 2 resends: refused as quarantined, not merged
        again.receive(raw)
    assert again.rejected["quarantined"] > 0
    again.run(wait_s=0.0)
    again.finish()
    assert again.result.global_map == without


def test_scrambled_maps_are_never_merged(four, without):
    traffic = four[2]
    node = run(four, rewrite(traffic[BAD], scrambled))
    assert node.result.global_map == without
    refused = [rv for rv in node.records() if rv["follower_id"] == BAD]
    assert refused and not any(rv["accepted"] for rv in refused)


def test_a_scrambled_later_map_takes_the_robot_out(two):
    """Robot 2's first map is honest and accepted, its second scrambled: it contradicts the
    accepted transform, so robot 2 leaves the global map (none of its landmarks stays under the
    old transform)."""
    node = run(two, rewrite(two[2][BAD], lambda m, k: m if k == 0 else scrambled(m, k)))
    assert node.result.leader is not None and BAD in node.result.leader.out
    assert node.result.global_map == without_bad(two)


@pytest.mark.slow
def test_99k_invented_landmarks_are_not_merged(four, without):
    """A first map of 99,000 invented landmarks (ids shared with the real ones, positions
    random): refused, none merged (slow: 40-100 s of the leader's time, most of it in two
    RANSAC runs over the 99,000 landmarks)."""
    traffic = four[2]
    n = 99_000
    rng = np.random.default_rng(5)

    def invented(m: LandmarkMap, k: int) -> LandmarkMap:
        return LandmarkMap(ids=np.arange(n, dtype=np.int64), means=rng.uniform(-300, 300, (n, 2)),
                           covs=np.broadcast_to(1e-2 * np.eye(2), (n, 2, 2)).copy(),
                           signatures=rng.uniform(0.2, 2.0, (n, 2)),
                           counts=np.ones(n, np.int64), robot_id=BAD)

    node = run(four, rewrite(traffic[BAD], invented, first_only=True))
    gm = node.result.global_map
    assert len(gm) < len(without) + 1000  # none of the 99,000 went in
    assert not any(rv["accepted"] for rv in node.records()
                   if rv["follower_id"] == BAD and rv["index"] == 0)


def test_moved_shared_landmarks_are_outliers(four, honest):
    """35% of the landmarks robot 2 shares with the leader moved 50 m with covariance 1e-4:
    they are recorded as outliers, not fused; no global landmark moves more than 1 m from
    the honest run's."""
    traffic = four[2]

    def moved(m: LandmarkMap, k: int) -> LandmarkMap:
        idx = np.arange(0, len(m), 3)  # every third landmark
        means, covs = m.means.copy(), m.covs.copy()
        means[idx] += 50.0
        covs[idx] = 1e-4 * np.eye(2)
        return with_means(m, means, covs)

    node = run(four, rewrite(traffic[BAD], moved))
    gm = node.result.global_map
    if BAD in gm.robots:
        assert gm.outliers and all(o.robot_id == BAD for o in gm.outliers)
    common = [i for i, s in enumerate(honest.sources) if BAD not in s or len(s) > 1]
    by_key = {tuple(sorted((r, v) for r, v in s.items() if r != BAD)): i
              for i, s in enumerate(gm.sources)}
    worst = 0.0
    for i in common:
        key = tuple(sorted((r, v) for r, v in honest.sources[i].items() if r != BAD))
        if key in by_key:
            worst = max(worst, float(np.linalg.norm(gm.map.means[by_key[key]]
                                                    - honest.map.means[i])))
    # the fused landmarks now lack robot 2's honest estimate of the moved ones: they move by
    # the fusion's share of the robots' disagreement, below the gate's 1 m floor
    assert worst < 1.0
    # none of the 50 m positions is in the global map: every robot-2-only landmark lies within
    # 5 m of where the honest run has it
    for i, s in enumerate(gm.sources):
        if set(s) == {BAD}:
            j = [jj for jj, hs in enumerate(honest.sources) if hs.get(BAD) == s[BAD]]
            assert j and np.linalg.norm(gm.map.means[i] - honest.map.means[j[0]]) < 5.0


def test_a_forged_first_map_does_not_stay(two):
    """Robot 2's first message is forged: a scrambled map and a pose 300 m and 2.58 rad off
    (the issue's bogus T = (323.6, -27.3, 2.58)); its honest second map replaces whatever the
    first did: the global map is the honest run's."""
    out = []
    for raw in two[2][BAD]:
        msg = decode(raw, KEY, MISSION)
        if isinstance(msg, MapMessage) and msg.rendezvous == 0:
            msg = replace(msg, map=scrambled(msg.map, 0),
                          pose=msg.pose + np.array([300.0, -27.0, 2.58]))
        out.append(encode(msg, KEY, MISSION))
    node = run(two, out)
    records = [rv for rv in node.records() if rv["follower_id"] == BAD]
    assert len(records) == 2 and records[1]["accepted"]
    assert node.result.global_map == with_honest(two)


def test_another_missions_state_is_refused_in_one_line(four, tmp_path):
    node = run(four, None, tmp_path)
    assert (tmp_path / "leader_state.bin").is_file()
    other = load_scenario(CONFIGS / "four_robots.toml", {"seed": 7})
    with pytest.raises(NetworkError, match="another mission's state") as ei:
        LeaderNode(other, KEY, InProcessTransport(), state_dir=tmp_path)
    msg = str(ei.value)
    assert "\n" not in msg
    assert node.scenario_digest[:12] in msg
    two = load_scenario(CONFIGS / "two_robots.toml")
    with pytest.raises(NetworkError, match=r"robots \[1, 2, 3, 4\].*robots \[1, 2\]"):
        LeaderNode(two, KEY, InProcessTransport(), state_dir=tmp_path)


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_over_zenoh_a_huge_and_a_scrambled_map_leave_the_map_as_without(four, without):
    """Over Zenoh on loopback: robots 3 and 4's maps and robot 2's, first with 1e300 values,
    then scrambled (both signed with its key), published from another session; the leader
    neither crashes nor merges robot 2, and its map is the one without it."""
    import time

    from mrslam.net.transport import ZenohTransport, map_key

    pytest.importorskip("zenoh")
    ep = f"tcp/127.0.0.1:{_free_port()}"
    scn, sim, traffic = four
    leader_tr = ZenohTransport(listen=[ep])
    robot_tr = ZenohTransport(connect=[ep])
    try:
        node = LeaderNode(scn, KEY, leader_tr, sim=sim, freshness_s=1e9)
        node.mission = MISSION
        time.sleep(1.0)  # the sessions connect

        def huge(m: LandmarkMap, k: int) -> LandmarkMap:
            means = m.means.copy()
            means[-1] = (1e300, -1e300)
            return with_means(m, means)

        sent = 0
        for r, msgs in ((3, traffic[3]), (4, traffic[4]), (BAD, rewrite(traffic[BAD], huge)),
                        (BAD, rewrite(traffic[BAD], scrambled))):
            for raw in msgs:
                if authenticate(raw, KEY).kind == "map":
                    robot_tr.publish(map_key("team", r), raw)
                    sent += 1
        deadline = time.monotonic() + 20.0
        while node.kinds["map"] + sum(node.rejected.values()) < 1 and time.monotonic() < deadline:
            node.drain()
            time.sleep(0.1)
        node.run(wait_s=3.0)
        node.finish()
    finally:
        robot_tr.close()
        leader_tr.close()
    assert sent >= 4
    assert node.rejected["out_of_bounds"] >= 1
    assert {3, 4} <= {f for f, _ in node.done}  # robot 2's scrambled map: processed, refused
    assert not any(rv["accepted"] for rv in node.records() if rv["follower_id"] == BAD)
    assert node.result.global_map == without


def test_a_revoked_robot_is_refused_and_the_map_is_as_without(four, without):
    scn, sim, traffic = four
    node = LeaderNode(scn, KEY, InProcessTransport(), sim=sim, freshness_s=1e9,
                      revoked=frozenset({BAD}))
    node.mission = MISSION
    node.run(wait_s=0.0)
    for raw in [*traffic[3], *traffic[4], *traffic[BAD]]:
        node.receive(raw)
    node.finish()
    assert node.rejected["revoked"] == len(traffic[BAD])
    assert node.result.global_map == without


@pytest.mark.parametrize("endpoint, config, insecure, ok", [
    ("tcp/127.0.0.1:7447", None, False, True),
    ("tcp/localhost:7447", None, False, True),
    ("tcp/[::1]:7447", None, False, True),
    ("tcp/10.1.2.3:7447", None, False, False),
    ("tcp/10.1.2.3:7447", None, True, True),
    ("tls/10.1.2.3:7447", None, False, False),
    ("tls/10.1.2.3:7447", "leader.json5", False, True),
])
def test_plain_tcp_off_loopback_needs_insecure(endpoint, config, insecure, ok):
    from mrslam.net.transport import check_secure

    if ok:
        check_secure([endpoint], config, insecure, "--listen")
    else:
        with pytest.raises(NetworkError, match="--listen") as ei:
            check_secure([endpoint], config, insecure, "--listen")
        assert "\n" not in str(ei.value)
