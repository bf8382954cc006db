"""The networked team: a leader node and follower nodes exchanging authenticated messages.

Every process simulates the same scenario with the same seeds (so each knows when its
rendezvous happen) but runs only its own robot's FastSLAM 2.0. A follower publishes a map
message at each of its rendezvous and resends every message the leader has not acknowledged.
The leader takes a snapshot of its own side at each rendezvous (its map, pose and measurement of
the follower) and aligns a follower's message against the snapshot of that rendezvous whenever
it arrives, so late, reordered or resent messages give the same global map as prompt ones.

The leader writes its state (merged follower entries, sequence numbers, records) and the global
map atomically after every merge; restarted with the same state folder it re-runs its own filter
(deterministic) and resumes without losing or double-counting anything.
"""

from __future__ import annotations

import base64
import binascii
import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mrslam.errors import MrSlamError, NetworkError
from mrslam.io.folders import global_map_to_dict, write_global_map
from mrslam.io.results import map_from_dict, map_to_dict, write_json
from mrslam.maps import LandmarkMap
from mrslam.merge import MapMerger
from mrslam.net.schema import (
    AckMessage,
    BadMessage,
    MapMessage,
    PoseMessage,
    compute_tag,
    decode,
    encode,
)
from mrslam.net.transport import (
    Transport,
    global_map_key,
    map_key,
    pose_key,
    robots_key,
)
from mrslam.sim.scenario import Scenario, SimulationLog, rng_for, simulate
from mrslam.slam import RobotRunner, make_filter
from mrslam.team.mission import (
    FollowerMessage,
    LeaderSnapshot,
    MissionResult,
    follower_message,
    leader_snapshot,
    merge_config,
    process_rendezvous,
    rendezvous_events,
    selection_config,
)

log = logging.getLogger(__name__)


def ack_key(team: str, robot_id: int) -> str:
    return f"mrslam/{team}/ack/{robot_id}"


def _seq(step: int, kind: int) -> int:
    """Sequence numbers from the simulation clock: monotonic, and identical when a restarted
    robot replays, so replays are recognised as such."""
    return 4 * step + kind


def _one_robot_result(scenario: Scenario, sim: SimulationLog, robot_id: int) -> MissionResult:
    cfg = scenario.config
    rc = scenario.robot(robot_id)
    slam = make_filter(cfg.filter, cfg.vehicle_for(rc), cfg.sensor_for(rc),
                       rng_for(cfg.seed, "filter", robot_id))
    runner = RobotRunner(sim.robots[robot_id], slam)
    return MissionResult(scenario=scenario, sim=sim, leader_id=cfg.team.leader_id,
                         runners={robot_id: runner}, filters={robot_id: slam})


class LeaderNode:
    """The leader's process: its own filter, incoming maps, the global map."""

    def __init__(self, scenario: Scenario, key: bytes, transport: Transport, team: str = "team",
                 state_dir: Path | None = None, sim: SimulationLog | None = None):
        self.scenario = scenario
        self.sim = simulate(scenario) if sim is None else sim
        cfg = scenario.config
        self.leader = cfg.team.leader_id
        if self.leader not in self.sim.robots:
            raise MrSlamError(f"team.leader_id: robot {self.leader} is not in the scenario")
        self.followers = set(self.sim.robots) - {self.leader}
        self.key = key
        self.team = team
        self.transport = transport
        self.result = _one_robot_result(scenario, self.sim, self.leader)
        self.runner = self.result.runners[self.leader]
        self.events = rendezvous_events(self.sim, self.leader, cfg.team.rendezvous_gap_s)
        self.expected_keys = {(f, k) for f, k in self._all_keys()}
        self.snapshots: dict[tuple[int, int], LeaderSnapshot] = {}
        self.pending: dict[tuple[int, int], MapMessage] = {}
        self._pending_raw: dict[tuple[int, int], bytes] = {}
        self.done: set[tuple[int, int]] = set()
        self.last_seq: dict[int, int] = {}
        self.poses: dict[int, PoseMessage] = {}
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.merger: MapMerger | None = None
        self.restored_records: list[dict[str, Any]] = []
        self.sel_cfg = selection_config(cfg)
        self.state_dir = state_dir
        self._inbox: queue.Queue[bytes] = queue.Queue(maxsize=10_000)
        self._lock = threading.RLock()
        self._ack_seq = 0
        self.clock = 0
        if state_dir is not None and (state_dir / "leader_state.json").is_file():
            self._load_state()
        transport.subscribe(robots_key(team), self._on_raw)
        transport.serve(global_map_key(team), self._serve_map)

    def _all_keys(self) -> list[tuple[int, int]]:
        counts: Counter[int] = Counter()
        out = []
        for step in sorted(self.events):
            for f, _ in self.events[step]:
                out.append((f, counts[f]))
                counts[f] += 1
        return out

    # ------------------------------------------------------------ messages in
    def _on_raw(self, key: str, raw: bytes) -> None:
        if key.endswith("/pose") or key.endswith("/map"):
            try:
                self._inbox.put_nowait(raw)
            except queue.Full:
                self.rejected["inbox_full"] += 1

    def drain(self) -> None:
        """Handle every message received so far (in the caller's thread)."""
        while True:
            try:
                raw = self._inbox.get_nowait()
            except queue.Empty:
                return
            self.receive(raw)

    def _reject(self, reason: str, why: str) -> bool:
        self.rejected[reason] += 1
        # a resent or duplicated message is normal traffic; anything else deserves a warning
        level = logging.INFO if reason in ("replayed", "already_merged") else logging.WARNING
        log.log(level, "rejected message: %s (%s)", reason, why)
        return False

    def receive(self, raw: bytes) -> bool:
        """Validate one message and act on it; a rejected message changes nothing but the
        rejection counters."""
        with self._lock:
            try:
                msg = decode(raw, self.key)
            except BadMessage as exc:
                return self._reject(exc.reason, str(exc))
            if isinstance(msg, AckMessage):
                return self._reject("unexpected_type", "acks are for followers")
            if msg.sender not in self.followers:
                return self._reject("unknown_sender", f"robot {msg.sender} is not a follower")
            if msg.seq <= self.last_seq.get(msg.sender, -1):
                if isinstance(msg, MapMessage) and (msg.sender, msg.rendezvous) in self.done:
                    self._ack(msg.sender)  # the follower missed our ack: tell it again
                return self._reject("replayed", f"robot {msg.sender} seq {msg.seq} is not newer "
                                    f"than {self.last_seq[msg.sender]}")
            if isinstance(msg, MapMessage):
                k = (msg.sender, msg.rendezvous)
                if k not in self.expected_keys:
                    return self._reject("unexpected_rendezvous",
                                        f"robot {msg.sender} has no rendezvous {msg.rendezvous}")
                if k in self.done:
                    self.last_seq[msg.sender] = msg.seq
                    self._ack(msg.sender)
                    return self._reject("already_merged", f"rendezvous {k} is merged")
                self.pending[k] = msg
                self._pending_raw[k] = bytes(raw)
            else:
                self.poses[msg.sender] = msg
            self.last_seq[msg.sender] = msg.seq
            self.accepted += 1
            if isinstance(msg, MapMessage):
                self._persist()  # a received map survives a crash before it is merged
            self._process_ready()
            return True

    def _process_ready(self) -> None:
        for k in sorted(k for k in self.pending if k in self.snapshots):
            msg = self.pending.pop(k)
            self._pending_raw.pop(k, None)
            fm = FollowerMessage(robot_id=msg.sender, time_s=msg.time_s, map=msg.map,
                                 pose=msg.pose, pose_cov=msg.pose_cov,
                                 z_other_self=msg.z_other_self, rendezvous=msg.rendezvous)
            try:
                self.merger = process_rendezvous(self.result, self.merger, self.snapshots[k], fm,
                                                 self.sel_cfg)
            except MrSlamError as exc:
                self._reject("merge_failed", str(exc))
                continue
            self.done.add(k)
            self._persist()
            self._ack(msg.sender)

    def _ack(self, robot: int) -> None:
        self._ack_seq += 1
        done = tuple(sorted(k for f, k in self.done if f == robot))
        ack = AckMessage(self.leader, self._ack_seq, self.clock * self.sim.robots[
            self.leader].dt_s, robot, done)
        self.transport.publish(ack_key(self.team, robot), encode(ack, self.key))

    # ------------------------------------------------------------ state
    def _state(self) -> dict[str, Any]:
        entries = {}
        if self.merger is not None:
            for rid, e in self.merger.followers.items():
                entries[str(rid)] = {
                    "rendezvous": self.result._entry_rendezvous.get(rid, 0),
                    "map": map_to_dict(e.map), "T": np.asarray(e.T_leader_follower).tolist(),
                    "cov_T": None if e.cov_T is None else np.asarray(e.cov_T).tolist()}
        return {"schema": "mrslam.leader_state/1", "leader_id": self.leader,
                "last_seq": {str(k): v for k, v in self.last_seq.items()},
                "done": sorted([list(k) for k in self.done]),
                "entries": entries, "records": self.records(),
                "pending": [base64.b64encode(r).decode() for _, r in
                            sorted(self._pending_raw.items())],
                "rejected": dict(self.rejected), "accepted": self.accepted}

    def records(self) -> list[dict[str, Any]]:
        return self.restored_records + [rv.to_dict() for rv in self.result.rendezvous]

    def _persist(self) -> None:
        if self.state_dir is None:
            return
        write_json(self.state_dir / "leader_state.json", self._state())
        if self.merger is not None:
            write_global_map(self.state_dir / "global_map", self.merger.global_map)

    def _load_state(self) -> None:
        import json

        assert self.state_dir is not None
        path = self.state_dir / "leader_state.json"
        try:
            st = json.loads(path.read_text())
            self.last_seq = {int(k): int(v) for k, v in st["last_seq"].items()}
            self.done = {(int(a), int(b)) for a, b in st["done"]}
            self.restored_records = list(st["records"])
            self.accepted = int(st.get("accepted", 0))
            self.rejected.update({str(k): int(v) for k, v in st.get("rejected", {}).items()})
            merger = MapMerger(LandmarkMap.empty(self.leader),
                               merge_config(self.scenario.config.team))
            for rid, e in sorted(st["entries"].items(), key=lambda kv: int(kv[0])):
                m = map_from_dict(e["map"], str(path))
                merger.update_follower(m, e["T"], e["cov_T"])
                self.result.transforms[int(rid)] = np.asarray(e["T"], dtype=float)
                self.result._entry_rendezvous[int(rid)] = int(e["rendezvous"])
            self.merger = merger if st["entries"] else None
            for b64 in st.get("pending", []):
                raw = base64.b64decode(b64)
                msg = decode(raw, self.key)
                if isinstance(msg, MapMessage):
                    k = (msg.sender, msg.rendezvous)
                    self.pending[k] = msg
                    self._pending_raw[k] = raw
        except (OSError, KeyError, TypeError, ValueError, binascii.Error, MrSlamError) as exc:
            raise NetworkError(f"{path}: cannot resume from the leader state ({exc})") from None
        log.info("resumed: %d rendezvous already merged", len(self.done))

    # ------------------------------------------------------------ map out
    def global_map_payload(self) -> bytes | None:
        import json

        with self._lock:
            gm = None if self.merger is None else self.merger.global_map
            if gm is None:
                return None
            payload = json.dumps(global_map_to_dict(gm)).encode()
        import msgpack

        seq = int(time.time() * 1000)
        env = {"v": 1, "sender": self.leader, "seq": seq, "payload": payload,
               "tag": compute_tag(self.key, self.leader, seq, payload)}
        out: bytes = msgpack.packb(env, use_bin_type=True)
        return out

    def _serve_map(self, key: str) -> bytes | None:
        return self.global_map_payload()

    # ------------------------------------------------------------ main loop
    def step(self) -> None:
        """One control step of the mission clock (the leader's filter stops at its route's end
        but rendezvous can still happen: robots that have finished stay where they are)."""
        self.clock += 1
        if not self.runner.done:
            self.runner.step()
        step = self.clock
        for f, ev in self.events.get(step, []):
            k = sum(1 for (ff, _) in self.snapshots if ff == f)
            self.snapshots[(f, k)] = leader_snapshot(self.result, f, ev, step, k)
        with self._lock:
            self._process_ready()

    def run(self, wait_s: float = 30.0, progress: Callable[[int], None] | None = None) -> None:
        """Run the leader's own filter to its end, then wait up to ``wait_s`` for missing maps."""
        end = max([self.sim.robots[self.leader].n_steps, *self.events])
        while self.clock < end:
            self.step()
            self.drain()
            if progress is not None and self.clock % 500 == 0:
                progress(500)
        deadline = time.monotonic() + wait_s
        while self.done != self.expected_keys and time.monotonic() < deadline:
            try:
                raw = self._inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            self.receive(raw)
        missing = sorted(self.expected_keys - self.done)
        if missing:
            log.warning("no map for rendezvous %s (follower, k) after waiting %.0f s",
                        missing, wait_s)
        self.finish()

    def finish(self) -> None:
        final = self.result.robot_map(self.leader)
        with self._lock:
            if self.merger is None:
                self.merger = MapMerger(final, merge_config(self.scenario.config.team))
            self.result.global_map = self.merger.update_leader(final)
            self._persist()

    @property
    def missing(self) -> list[tuple[int, int]]:
        return sorted(self.expected_keys - self.done)


def run_follower(scenario: Scenario, robot_id: int, key: bytes, transport: Transport,
                 team: str = "team", sim: SimulationLog | None = None, linger_s: float = 30.0,
                 resend_s: float = 0.5, heartbeat_s: float = 2.0,
                 stop: threading.Event | None = None) -> dict[str, int]:
    """A follower's process: its own filter; a map message at each of its rendezvous,
    resent until the leader acknowledges it (or ``linger_s`` after the robot's end)."""
    sim = simulate(scenario) if sim is None else sim
    cfg = scenario.config
    leader = cfg.team.leader_id
    if robot_id not in sim.robots or robot_id == leader:
        raise MrSlamError(f"--id: robot {robot_id} is not a follower of this scenario "
                          f"(followers: {sorted(set(sim.robots) - {leader})})")
    result = _one_robot_result(scenario, sim, robot_id)
    runner = result.runners[robot_id]
    mine = {step: ev for step, lst in rendezvous_events(sim, leader, cfg.team.rendezvous_gap_s
                                                          ).items()
            for f, ev in lst if f == robot_id}
    unacked: dict[int, bytes] = {}
    acked: set[int] = set()
    lock = threading.Lock()

    def on_ack(_key: str, raw: bytes) -> None:
        try:
            msg = decode(raw, key)
        except BadMessage:
            return
        if isinstance(msg, AckMessage) and msg.sender == leader and msg.robot == robot_id:
            with lock:
                acked.update(msg.done)
                for k in msg.done:
                    unacked.pop(k, None)

    transport.subscribe(ack_key(team, robot_id), on_ack)
    dt = sim.robots[robot_id].dt_s
    every_hb = max(1, round(heartbeat_s / dt))
    sent = 0
    last_resend = time.monotonic()
    k = 0
    # a robot that has finished its route stays put and can still meet the leader
    last_step = max([sim.robots[robot_id].n_steps, *mine])
    for step in range(1, last_step + 1):
        if stop is not None and stop.is_set():
            return {"sent": sent, "acked": len(acked)}
        if not runner.done:
            runner.step()
        if step in mine:
            fm = follower_message(result, robot_id, mine[step], step, k)
            msg = MapMessage(robot_id, _seq(step, 1), fm.time_s, k, fm.map, fm.pose, fm.pose_cov,
                             fm.z_other_self)
            raw = encode(msg, key)
            with lock:
                if k not in acked:
                    unacked[k] = raw
            transport.publish(map_key(team, robot_id), raw)
            sent += 1
            k += 1
        elif step % every_hb == 0:
            pose, cov = result.filters[robot_id].pose_estimate()
            transport.publish(pose_key(team, robot_id), encode(
                PoseMessage(robot_id, _seq(step, 0), step * dt, pose, cov), key))
        if time.monotonic() - last_resend > resend_s:
            last_resend = time.monotonic()
            with lock:
                again = list(unacked.values())
            for raw in again:
                transport.publish(map_key(team, robot_id), raw)
    deadline = time.monotonic() + linger_s
    while time.monotonic() < deadline:
        with lock:
            again = list(unacked.values())
        if not again or (stop is not None and stop.is_set()):
            break
        for raw in again:
            transport.publish(map_key(team, robot_id), raw)
        time.sleep(resend_s)
    return {"sent": sent, "acked": len(acked)}


def verify_map_reply(reply: bytes, key: bytes) -> bytes:
    """The JSON payload of the leader's global-map reply, after checking its tag."""
    import msgpack

    try:
        env = msgpack.unpackb(reply, raw=False)
        sender, seq, payload, tag = env["sender"], env["seq"], env["payload"], env["tag"]
    except Exception:
        raise NetworkError("the global-map reply is not a valid envelope") from None
    if not isinstance(payload, bytes) or not isinstance(tag, bytes) or not isinstance(
            sender, int) or not isinstance(seq, int):
        raise NetworkError("the global-map reply is malformed")
    import hmac as _hmac

    if not _hmac.compare_digest(tag, compute_tag(key, sender, seq, payload)):
        raise NetworkError("the global-map reply failed authentication (wrong team key?)")
    return payload
