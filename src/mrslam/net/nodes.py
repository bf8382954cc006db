"""The networked team: a leader node and follower nodes exchanging authenticated messages.

Every process takes in the same event stream as the in-process mission, through its share of
the mission (:class:`mrslam.team.share.MissionShare`: the scenario simulated with the same seeds
or a recorded CSV log, :class:`~mrslam.team.share.SimShare`; or a real-data source such as
MRCLAM or Victoria Park, :class:`~mrslam.team.event_mission.StreamShare`), so each knows when
its rendezvous happen, and runs it through the same mission engine
(:class:`mrslam.team.engine.Engine`) with only its own robot's estimator. A follower
publishes a map message at each of its rendezvous and resends every message the leader has not
acknowledged.
The leader takes a snapshot of its own side at each rendezvous (its map, pose and measurement of
the follower) and aligns a follower's message against the snapshot of that rendezvous whenever
it arrives, so late, reordered or resent messages give the same global map as prompt ones.

The leader writes its state (merged follower entries, received maps, sequence numbers, records)
atomically after every accepted map and every merge, encrypted with a key derived from the team
secret (:mod:`mrslam.net.state`); restarted with the same state folder it re-runs its own filter
(deterministic) and resumes without losing or double-counting anything.
"""

from __future__ import annotations

import base64
import binascii
import json
import logging
import math
import os
import queue
import threading
import time
from collections import Counter, OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mrslam.errors import InputError, MrSlamError, NetworkError
from mrslam.events import EventLog
from mrslam.io.folders import global_map_to_dict
from mrslam.io.results import map_from_dict, map_to_dict
from mrslam.maps import LandmarkMap
from mrslam.merge import MapMerger
from mrslam.net.keys import OPERATOR_ID, Keys, TeamSecret, as_keyring, seal, unseal
from mrslam.net.schema import (
    FRESHNESS_S,
    MISSION_BYTES,
    NONCE_BYTES,
    AckMessage,
    BadMessage,
    Envelope,
    MapMessage,
    PoseMessage,
    QueryMessage,
    ReplyMessage,
    authenticate,
    decode,
    encode,
    map_digest,
    open_envelope,
)
from mrslam.net.state import STATE_FILE, read_state, scenario_digest, write_state
from mrslam.net.transport import (
    Transport,
    ack_key,
    global_map_key,
    map_key,
    mission_key,
    pose_key,
    robots_key,
)
from mrslam.sim.scenario import Scenario, SimulationLog
from mrslam.team.engine import MapArrival
from mrslam.team.mission import mission_source
from mrslam.team.rendezvous import FollowerMessage, LeaderSnapshot
from mrslam.team.share import MissionShare, SimShare

log = logging.getLogger(__name__)


#: tags of the latest admitted messages remembered to refuse exact copies (a robot re-signs
#: every resend, so only a replay repeats a tag)
RECENT_TAGS = 65_536


def _seq(step: int, kind: int) -> int:
    """Sequence numbers from the simulation clock: monotonic, and identical when a restarted
    robot replays, so replays are recognised as such."""
    return 4 * step + kind


class RateLimiter:
    """A token bucket per sender: ``rate_per_s`` sustained, ``burst`` at once."""

    def __init__(self, rate_per_s: float = 200.0, burst: float = 400.0,
                 clock: Callable[[], float] = time.monotonic):
        self.rate, self.burst, self.clock = rate_per_s, burst, clock
        self._buckets: dict[int, tuple[float, float]] = {}

    def allow(self, sender: int) -> bool:
        now = self.clock()
        tokens, last = self._buckets.get(sender, (self.burst, now))
        tokens = min(self.burst, tokens + (now - last) * self.rate)
        ok = tokens >= 1.0
        self._buckets[sender] = (tokens - 1.0 if ok else tokens, now)
        return ok


class LeaderNode:
    """The leader's process: its own filter, incoming maps, the global map.

    ``mission`` is the leader's share of the mission (:class:`~mrslam.team.share.MissionShare`,
    running the leader's robot), or a scenario: then the input is the in-process mission's
    (:class:`~mrslam.team.share.SimShare`): ``events`` (a recorded stream,
    :func:`mrslam.io.csvlog.read_log`), else ``sim`` (default: simulate the scenario). ``key`` is
    the team secret (every follower's link key is derived from it). The
    leader picks a random mission id (kept in its state, so a restarted leader continues the
    same mission) and answers ``mission`` queries with it; every message of another mission is
    refused.
    """

    def __init__(self, mission: Scenario | MissionShare, key: bytes | Keys, transport: Transport,
                 team: str = "team", state_dir: Path | None = None,
                 sim: SimulationLog | None = None, now: Callable[[], float] = time.time,
                 freshness_s: float = FRESHNESS_S, inbox_size: int = 10_000,
                 events: EventLog | None = None, revoked: frozenset[int] = frozenset()):
        if not isinstance(mission, Scenario) and (sim is not None or events is not None):
            raise InputError("a mission share brings its own source: no sim or events with it")
        share: MissionShare = (SimShare(mission, (mission.config.team.leader_id,), sim, events)
                               if isinstance(mission, Scenario) else mission)
        #: the leader's share of the mission (its result: the records, the global map)
        self.result = self.share = share
        #: robots whose keys are revoked: every message signed with their link key is refused
        self.revoked = frozenset(int(r) for r in revoked)
        try:
            #: the final global map's fusion (a networked leader has the followers' maps only)
            self.fusion = share.networked_fusion
        except InputError as exc:
            raise NetworkError(str(exc)) from None
        self.leader = share.leader_id
        self.followers = set(share.robot_ids) - {self.leader}
        keys = as_keyring(key)
        if not isinstance(keys, TeamSecret):
            raise NetworkError("the leader needs the team secret, not one robot's key")
        self.keys = keys
        self.team = team
        self.transport = transport
        self.now = now
        self.freshness_s = freshness_s
        if self.leader not in share.running:
            raise InputError(f"the leader's share does not run the leader's robot {self.leader}")
        self._dt = share.tick_s
        #: the mission clock's last step (the leader's route, the last rendezvous)
        self.end = math.ceil((share.end_s - share.start_s) / self._dt - 1e-9)
        # the mission engine on the leader's own robot; a rendezvous takes its snapshot
        self.engine = share.engine(self._snapshot)
        self.expected_keys = {(f, k) for f, k in self._all_keys()}
        self.snapshots: dict[tuple[int, int], LeaderSnapshot] = {}
        self.pending: dict[tuple[int, int], MapMessage] = {}
        self._pending_raw: dict[tuple[int, int], bytes] = {}
        self.done: set[tuple[int, int]] = set()
        #: maps whose merge raised, by (follower, rendezvous), with the reason: never replayed
        self.quarantined: dict[tuple[int, int], str] = {}
        self.last_seq: dict[int, int] = {}  # per follower, heartbeats only
        self.digests: dict[tuple[int, int], str] = {}  # (follower, rendezvous) -> map digest
        self.poses: dict[int, PoseMessage] = {}
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.restored_records: list[dict[str, Any]] = []
        self.state_dir = state_dir
        self.scenario_digest = scenario_digest(share.config, share.source)
        # only authenticated messages enter the inbox: a flood of forgeries cannot fill it
        self._inbox: queue.Queue[tuple[Envelope, bytes]] = queue.Queue(maxsize=inbox_size)
        self._limiter = RateLimiter()
        self._recent: OrderedDict[bytes, None] = OrderedDict()  # tags of admitted messages
        self._lock = threading.RLock()
        self._count_lock = threading.Lock()
        self._seq = time.time_ns() // 1000  # acks and replies: increasing across restarts
        self.kinds: Counter[str] = Counter()  # accepted messages by kind, this process
        self.status_every_s = 5.0
        self._last_summary = time.monotonic()
        self._summarised: Counter[str] = Counter()
        self._told: set[tuple[str, int | None]] = set()  # (event, robot) logged at INFO once
        self.clock = 0
        self.mission = os.urandom(MISSION_BYTES)
        if state_dir is not None and (state_dir / STATE_FILE).is_file():
            self._load_state()
        elif state_dir is not None and (state_dir / "leader_state.json").is_file():
            log.warning("%s: a plain leader state of an older mrslam, not resumed (a new "
                        "mission starts; its state is sealed in %s)",
                        state_dir / "leader_state.json", STATE_FILE)
        log.info("leader %d: mission %s, %d follower(s), %d rendezvous expected", self.leader,
                 self.mission.hex(), len(self.followers), len(self.expected_keys))
        transport.subscribe(robots_key(team), self._on_raw)
        transport.serve(global_map_key(team), self._serve_query)
        transport.serve(mission_key(team), self._serve_query)

    @property
    def mission_id(self) -> str:
        return self.mission.hex()

    def _all_keys(self) -> list[tuple[int, int]]:
        counts: Counter[int] = Counter()
        out = []
        for a in self.share.arrivals:
            out.append((a.follower_id, counts[a.follower_id]))
            counts[a.follower_id] += 1
        return out

    def _time(self, step: int) -> float:
        """The mission clock at ``step`` [s, the source's clock]."""
        return self.share.start_s + step * self._dt

    def _next_seq(self) -> int:
        self._seq = max(self._seq + 1, time.time_ns() // 1000)
        return self._seq

    # ------------------------------------------------------------ messages in
    def _admit(self, raw: bytes, kinds: tuple[str, ...] = ("map", "pose")) -> Envelope | None:
        """The cheap checks, in the transport's thread: tag first, then mission, freshness,
        sender, rate. No payload is parsed here."""
        try:
            env = authenticate(raw, self.keys, None, self.now(), self.freshness_s)
        except BadMessage as exc:
            self._reject(exc.reason, str(exc))
            return None
        if env.link in self.revoked:
            self._reject("revoked", f"robot {env.link}'s key is revoked", env.link)
            return None
        if env.kind not in kinds:
            self._reject("unexpected_type", f"a {env.kind!r} message from robot {env.sender}",
                         env.link if env.link in self.followers else None)
            return None
        if env.link not in self.followers and not (env.kind == "query"
                                                    and env.link == OPERATOR_ID):
            self._reject("unknown_sender", f"robot {env.link} is not a follower")
            return None
        if env.mission != self.mission and not (env.kind == "query" and env.mission == b""):
            self._reject("wrong_mission", f"robot {env.link}: mission "
                         f"{env.mission.hex() or '(none)'}, not {self.mission.hex()}", env.link)
            return None
        with self._count_lock:
            # an exact copy (same tag) of a message already admitted carries nothing new: it is
            # refused before it can spend the real robot's rate budget (a replay flood of a
            # captured message must not starve the robot's next map)
            copy = env.tag in self._recent
            if not copy:
                self._recent[env.tag] = None
                if len(self._recent) > RECENT_TAGS:
                    self._recent.popitem(last=False)
            allowed = copy or self._limiter.allow(env.link)
        if copy:
            self._reject("replayed", f"robot {env.link}: an exact copy of a message already "
                         "received", env.link)
            return None
        if not allowed:
            self._reject("rate_limited", f"robot {env.link} sends too fast", env.link)
            return None
        return env

    def _on_raw(self, key: str, raw: bytes) -> None:
        if not (key.endswith("/pose") or key.endswith("/map")):
            return
        env = self._admit(raw)
        if env is None:
            return
        try:
            self._inbox.put_nowait((env, raw))
        except queue.Full:
            self._reject("inbox_full", f"robot {env.sender}: inbox full", env.link)

    def drain(self) -> None:
        """Handle every message received so far (in the caller's thread)."""
        while True:
            try:
                env, raw = self._inbox.get_nowait()
            except queue.Empty:
                return
            self._handle(env, raw)

    def _first(self, event: str, robot: int | None) -> bool:
        """True the first time ``event`` happens for ``robot`` (None: any sender), so that
        repeated events are logged once at INFO and then only counted."""
        with self._count_lock:
            if (event, robot) in self._told:
                return False
            self._told.add((event, robot))
            return True

    def _reject(self, reason: str, why: str, robot: int | None = None) -> bool:
        """Count a rejected message; the first of each reason (per authenticated robot, or
        for unauthenticated senders as a whole) is logged at INFO, the rest go into the
        periodic status line only: a flood must not flood the log too."""
        with self._count_lock:
            self.rejected[reason] += 1
        if self._first("rejected " + reason, robot):
            log.info("rejected a message: %s (%s); more of these are counted in the status "
                     "line", reason, why)
        else:
            log.debug("rejected a message: %s (%s)", reason, why)
        return False

    def log_summary(self, force: bool = False) -> None:
        """A status line at INFO every ``status_every_s`` while the mission runs (and at the
        end): mission time, merged rendezvous, accepted and rejected messages (with the
        rejections since the previous line, by reason)."""
        now = time.monotonic()
        if not force and now - self._last_summary < self.status_every_s:
            return
        with self._count_lock:
            rejected = Counter(self.rejected)
        new = rejected - self._summarised
        self._last_summary, self._summarised = now, rejected
        dt, end = self._dt, self.end
        missing = self.missing
        log.info("leader %d: mission time %.0f/%.0f s; merged %d/%d rendezvous%s; accepted %d "
                 "maps, %d heartbeats, %d queries; rejected %d%s", self.leader,
                 self.clock * dt, end * dt, len(self.done), len(self.expected_keys),
                 f" (waiting for {missing})" if missing and self.clock >= end else "",
                 self.kinds["map"], self.kinds["pose"], self.kinds["query"],
                 sum(rejected.values()),
                 f" (+{sum(new.values())} since the last line: {dict(sorted(new.items()))})"
                 if new else "")

    def receive(self, raw: bytes) -> bool:
        """Validate one message and act on it; a rejected message changes nothing but the
        rejection counters."""
        env = self._admit(raw)
        return False if env is None else self._handle(env, raw)

    def _handle(self, env: Envelope, raw: bytes) -> bool:
        with self._lock:
            try:
                msg = open_envelope(env)
            except BadMessage as exc:
                return self._reject(exc.reason, str(exc), env.link)
            if isinstance(msg, PoseMessage):
                # heartbeats have their own replay window: a map never shadows a heartbeat
                last = self.last_seq.get(msg.sender, -1)
                if msg.seq <= last:
                    return self._reject("replayed", f"robot {msg.sender} heartbeat seq {msg.seq} "
                                        f"is not newer than {last}", msg.sender)
                self.last_seq[msg.sender] = msg.seq
                self.poses[msg.sender] = msg
                self.accepted += 1
                self.kinds["pose"] += 1
                (log.info if self._first("pose", msg.sender) else log.debug)(
                    "accepted a heartbeat of robot %d at %.1f s (pose %.1f, %.1f m; later "
                    "heartbeats are counted in the status line)", msg.sender, msg.time_s,
                    msg.pose[0], msg.pose[1])
                return True
            if not isinstance(msg, MapMessage):
                return self._reject("unexpected_type", f"a {env.kind!r} message", msg.sender)
            # a map is identified by (robot, rendezvous) and deduplicated by its digest, so a
            # resend is recognised whatever its sequence number or arrival order
            k = (msg.sender, msg.rendezvous)
            if k not in self.expected_keys:
                return self._reject("unexpected_rendezvous",
                                    f"robot {msg.sender} has no rendezvous {msg.rendezvous}",
                                    msg.sender)
            digest = map_digest(msg)
            known = self.digests.get(k)
            if known is not None and known != digest:
                return self._reject("conflicting_map", f"robot {msg.sender} sent a different map "
                                    f"for rendezvous {msg.rendezvous}", msg.sender)
            if k in self.quarantined:
                return self._reject("quarantined", f"robot {msg.sender}, rendezvous "
                                    f"{msg.rendezvous}: quarantined ({self.quarantined[k]})",
                                    msg.sender)
            if k in self.done:
                self._ack(msg.sender)  # the follower missed our ack: tell it again
                return self._reject("already_merged", f"a resent map of robot {msg.sender}: "
                                    f"rendezvous {k} is merged (acknowledged again)", msg.sender)
            if k in self.pending:
                return self._reject("duplicate", f"a resent map of robot {msg.sender}: "
                                    f"rendezvous {k} is already waiting", msg.sender)
            self.digests[k] = digest
            self.pending[k] = msg
            self._pending_raw[k] = bytes(raw)
            self.accepted += 1
            self.kinds["map"] += 1
            log.info("accepted the map of robot %d, rendezvous %d (%d landmarks, digest %s)%s",
                     msg.sender, msg.rendezvous, len(msg.map), digest[:12],
                     "" if k in self.snapshots else ": merged when the leader reaches it")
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
                self.result.desk.receive(self.snapshots[k], fm)
            except Exception as exc:
                # contained: the map is quarantined with its reason (kept in the state, so a
                # restarted leader does not replay it), the global map is as it was
                why = (str(exc) if isinstance(exc, MrSlamError)
                       else f"{type(exc).__name__}: {exc}")[:500]
                self.quarantined[k] = why
                log.warning("rendezvous %s (follower, k) quarantined, not merged: %s", k, why)
                self._reject("quarantined", why, k[0])
                self._persist()
                continue
            self.done.add(k)
            rv = self.result.rendezvous[-1] if self.result.rendezvous else None
            log.info("merged rendezvous %d of robot %d%s; %d/%d rendezvous merged", k[1], k[0],
                     "" if rv is None else f" ({rv.method}, overlap {rv.overlap})",
                     len(self.done), len(self.expected_keys))
            self._persist()
            self._ack(msg.sender)

    def _ack(self, robot: int) -> None:
        done = tuple(sorted(k for f, k in self.done if f == robot))
        ack = AckMessage(self.leader, self._next_seq(), self._time(self.clock), robot, done)
        self.transport.publish(ack_key(self.team, robot),
                               encode(ack, self.keys, self.mission, link=robot))

    # ------------------------------------------------------------ queries
    def _serve_query(self, key: str, payload: bytes) -> bytes | None:
        """Answer an authenticated query with a reply sealed for the querier and bound to its
        nonce; anything else gets no answer at all."""
        env = self._admit(payload, ("query",))
        if env is None:
            return None
        try:
            q = open_envelope(env)
        except BadMessage as exc:
            self._reject(exc.reason, str(exc), env.link)
            return None
        assert isinstance(q, QueryMessage)
        if key != (mission_key(self.team) if q.what == "mission" else global_map_key(self.team)):
            self._reject("bad_query", f"{q.what!r} asked on {key}", env.link)
            return None
        if q.what == "mission":
            body = self.mission
        else:
            with self._lock:
                gm = None if self.merger is None else self.merger.global_map
                if gm is None:
                    return None
                body = json.dumps(global_map_to_dict(gm)).encode()
        link_key = self.keys.link_key(env.link)
        assert link_key is not None
        reply = ReplyMessage(self.leader, self._next_seq(), 0.0, env.link, q.what, q.nonce,
                             seal(link_key, body, q.nonce))
        with self._count_lock:
            self.kinds["query"] += 1
        (log.info if q.what == "global_map" or self._first("mission query", env.link)
         else log.debug)("answered a %s query of %s", q.what.replace("_", " "),
                         "the operator" if env.link == OPERATOR_ID else f"robot {env.link}")
        return encode(reply, self.keys, self.mission, link=env.link)

    # ------------------------------------------------------------ state
    def _state(self) -> dict[str, Any]:
        entries = {}
        if self.merger is not None:
            for rid, e in self.merger.followers.items():
                entries[str(rid)] = {
                    "rendezvous": self.result.desk.entry_rendezvous.get(rid, 0),
                    "map": map_to_dict(e.map), "T": np.asarray(e.T_leader_follower).tolist(),
                    "cov_T": None if e.cov_T is None else np.asarray(e.cov_T).tolist()}
        return {"leader_id": self.leader,
                "scenario": self.scenario_digest, "team": self.team,
                "robots": sorted(self.share.robot_ids),
                "mission": self.mission.hex(),
                "last_seq": {str(k): v for k, v in self.last_seq.items()},
                "done": sorted([list(k) for k in self.done]),
                "digests": [[f, k, d] for (f, k), d in sorted(self.digests.items())],
                "entries": entries, "records": self.records(),
                "pending": [base64.b64encode(r).decode() for _, r in
                            sorted(self._pending_raw.items())],
                "rejected": dict(self.rejected), "accepted": self.accepted,
                "quarantined": [[f, k, why] for (f, k), why in sorted(self.quarantined.items())]}

    def records(self) -> list[dict[str, Any]]:
        return self.restored_records + [rv.to_dict() for rv in self.result.rendezvous]

    def _persist(self) -> None:
        if self.state_dir is None:
            return
        # sealed: the follower maps (hence the global map) are unreadable without the team key
        write_state(self.state_dir / STATE_FILE, self._state(), self.keys.state_key())

    def _load_state(self) -> None:
        assert self.state_dir is not None
        path = self.state_dir / STATE_FILE
        st = read_state(path, self.keys.state_key())  # authenticated and strictly validated
        if st.leader_id != self.leader:
            raise NetworkError(f"{path}: the state of leader {st.leader_id}, not {self.leader}")
        mine = (self.scenario_digest, self.team, sorted(self.share.robot_ids))
        if (st.scenario, st.team, list(st.robots)) != mine:
            raise NetworkError(
                f"{path}: refusing to resume another mission's state: it belongs to scenario "
                f"{st.scenario[:12]} (team {st.team!r}, robots {list(st.robots)}), this leader "
                f"runs scenario {mine[0][:12]} (team {mine[1]!r}, robots {mine[2]}) (remove the "
                "file or run with --no-resume to start a new mission)")
        try:
            self.mission = bytes.fromhex(st.mission)
            self.last_seq = {int(k): v for k, v in st.last_seq.items()}
            self.done = set(st.done)
            self.digests = {(f, k): d for f, k, d in st.digests}
            self.restored_records = list(st.records)
            self.accepted = st.accepted
            self.rejected.update(st.rejected)
            self.quarantined = {(f, k): why for f, k, why in st.quarantined}
            merger = self.share.new_merger(LandmarkMap.empty(self.leader))
            for rid, e in sorted(st.entries.items(), key=lambda kv: int(kv[0])):
                m = map_from_dict(e.map, f"{path}: entries.{rid}.map")
                merger.update_follower(m, list(e.T), None if e.cov_T is None
                                       else [list(r) for r in e.cov_T])
                self.result.transforms[int(rid)] = np.asarray(e.T, dtype=float)
                self.result.desk.entry_rendezvous[int(rid)] = e.rendezvous
            if st.entries:
                self.result.leader.merger = merger
            for b64 in st.pending:
                raw = base64.b64decode(b64, validate=True)
                msg = decode(raw, self.keys, self.mission)  # no freshness: it was fresh then
                if isinstance(msg, MapMessage) and (msg.sender, msg.rendezvous) not in \
                        self.quarantined:
                    k = (msg.sender, msg.rendezvous)
                    self.pending[k] = msg
                    self._pending_raw[k] = raw
        except (binascii.Error, MrSlamError) as exc:
            raise NetworkError(f"{path}: cannot resume from the leader state ({exc})") from None
        log.info("resumed mission %s: %d rendezvous already merged", self.mission.hex(),
                 len(self.done))

    # ------------------------------------------------------------ main loop
    def step(self) -> None:
        """One control step of the mission clock (the leader's filter stops at its route's end
        but rendezvous can still happen: robots that have finished stay where they are)."""
        self.clock += 1
        self.engine.advance_to(self._time(self.clock))
        if self.clock >= self.end:
            self.engine.finish()  # the arrivals after the stream's last instant
        with self._lock:
            self._process_ready()

    def _snapshot(self, a: MapArrival) -> None:
        """A rendezvous: the leader's side of it, kept until the follower's map arrives."""
        f = a.follower_id
        k = sum(1 for (ff, _) in self.snapshots if ff == f)
        self.snapshots[(f, k)] = self.share.snapshot(a, k)

    def run(self, wait_s: float = 30.0, progress: Callable[[int], None] | None = None) -> None:
        """Run the leader's own filter to its end, then wait up to ``wait_s`` for missing maps."""
        while self.clock < self.end:
            self.step()
            self.drain()
            self.log_summary()
            if progress is not None and self.clock % 500 == 0:
                progress(500)
        if self.missing and wait_s > 0:
            log.info("leader %d: own route done; waiting up to %.0f s for the maps of "
                     "rendezvous %s (follower, k)", self.leader, wait_s, self.missing)
        deadline = time.monotonic() + wait_s
        while self.done != self.expected_keys and time.monotonic() < deadline:
            try:
                env, raw = self._inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            self._handle(env, raw)
            self.log_summary()
        missing = sorted(self.expected_keys - self.done)
        if missing:
            log.warning("no map for rendezvous %s (follower, k) after waiting %.0f s",
                        missing, wait_s)
        self.finish()
        self.log_summary(force=True)

    def finish(self) -> None:
        with self._lock:
            self.share.finish(self.fusion)
            self._persist()

    @property
    def merger(self) -> MapMerger | None:
        """The leader's merger (its global map; None before the first map)."""
        return self.result.leader.merger

    @property
    def missing(self) -> list[tuple[int, int]]:
        return sorted(self.expected_keys - self.done)


def request(transport: Transport, key: bytes | Keys, client_id: int, team: str, what: str,
            timeout_s: float = 5.0, leader_id: int | None = None) -> bytes:
    """Ask the leader for ``what`` (``"mission"`` or ``"global_map"``) as ``client_id``; the
    reply must be signed for us, answer this request's nonce and decrypt with our link key."""
    keys = as_keyring(key)
    link_key = keys.link_key(client_id)
    if link_key is None:
        raise NetworkError(f"this key does not belong to robot {client_id}")
    nonce = os.urandom(NONCE_BYTES)
    q = QueryMessage(client_id, time.time_ns() // 1000, 0.0, what, nonce)
    where = mission_key(team) if what == "mission" else global_map_key(team)
    reply = transport.query(where, encode(q, keys), timeout_s)
    if reply is None:
        raise NetworkError(f"no {what.replace('_', ' ')} from the leader within {timeout_s:g} s "
                           "(none there yet, or it does not know this key: the leader answers "
                           "authenticated queries only)")
    try:
        msg = decode(reply, keys, None, time.time())
    except BadMessage as exc:
        raise NetworkError(f"the {what.replace('_', ' ')} reply failed authentication "
                           f"(wrong team key?): {exc}") from None
    if not isinstance(msg, ReplyMessage) or msg.robot != client_id or msg.what != what:
        raise NetworkError(f"the leader's reply is not a {what} reply for robot {client_id}")
    if msg.nonce != nonce:
        raise NetworkError("the reply answers another request (a replayed reply?)")
    if leader_id is not None and msg.sender != leader_id:
        raise NetworkError(f"the reply comes from robot {msg.sender}, not the leader {leader_id}")
    return unseal(link_key, msg.body, nonce)


def run_follower(mission: Scenario | MissionShare, robot_id: int, key: bytes | Keys,
                 transport: Transport, team: str = "team", sim: SimulationLog | None = None,
                 linger_s: float = 30.0, resend_s: float = 0.5, heartbeat_s: float = 2.0,
                 stop: threading.Event | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 events: EventLog | None = None) -> dict[str, int]:
    """A follower's process: its own filter; a map message at each of its rendezvous,
    resent until the leader acknowledges it (or ``linger_s`` after the robot's end).

    Nothing is sent before the leader has told us its mission (asked again at every resend
    while maps are unacknowledged, so a restarted leader with a new mission gets every map
    again); messages wait in the robot until then. ``clock`` and ``sleep`` time the resends
    and the lingering (a test may pass a simulated clock). ``mission`` is this robot's share
    of the mission (running ``robot_id``), or a scenario, as for :class:`LeaderNode`
    (``events``, else ``sim``)."""
    keys = as_keyring(key)
    if keys.link_key(robot_id) is None:
        raise NetworkError(f"--id {robot_id}: the key file holds another robot's key")
    if isinstance(mission, Scenario):
        _, sim = mission_source(mission, sim, events)
        robots, leader = tuple(sim.robots), mission.config.team.leader_id
    else:
        if sim is not None or events is not None:
            raise InputError("a mission share brings its own source: no sim or events with it")
        robots, leader = mission.robot_ids, mission.leader_id
    if robot_id not in robots or robot_id == leader:
        raise MrSlamError(f"--id: robot {robot_id} is not a follower of this mission "
                          f"(followers: {sorted(set(robots) - {leader})})")
    # (the simulation made once: a recorded stream is read again, cheaply)
    share: MissionShare = (SimShare(mission, (robot_id,), None if events is not None else sim,
                                    events) if isinstance(mission, Scenario) else mission)
    if robot_id not in share.running:
        raise InputError(f"this share runs robots {list(share.running)}, not robot {robot_id}")
    node = _FollowerLink(robot_id, leader, keys, transport, team, share, resend_s)
    transport.subscribe(ack_key(team, robot_id), node.on_ack)
    node.ask_mission()
    if not _follow_mission(node, heartbeat_s, stop, clock):
        return node.stats()
    _linger(node, linger_s, stop, clock, sleep)
    with node.lock:
        return node.stats()


class _FollowerLink:
    """A follower's side of the link: the leader's mission (none until it answers), this robot's
    map messages by rendezvous and those the leader has acknowledged."""

    def __init__(self, robot_id: int, leader: int, keys: Keys, transport: Transport, team: str,
                 share: MissionShare, resend_s: float) -> None:
        self.robot_id, self.leader, self.keys = robot_id, leader, keys
        self.transport, self.team, self.share = transport, team, share
        self.dt, self.resend_s = share.tick_s, resend_s
        self.maps: dict[int, MapMessage] = {}
        self.acked: set[int] = set()
        self.lock = threading.Lock()
        self.mission: bytes | None = None  # None until the leader answers
        self.last_ack = -1

    def stats(self) -> dict[str, int]:
        return {"sent": len(self.maps), "acked": len(self.acked & set(self.maps))}

    def current(self) -> bytes | None:
        with self.lock:
            return self.mission

    def ask_mission(self) -> None:
        robot_id = self.robot_id
        try:
            m = request(self.transport, self.keys, robot_id, self.team, "mission",
                        min(self.resend_s, 1.0), self.leader)
        except NetworkError as exc:
            log.debug("robot %d: %s", robot_id, exc)
            return
        if len(m) != MISSION_BYTES:
            return
        with self.lock:
            if self.mission is not None and self.mission == m:
                return
            log.info("robot %d: leader's mission %s", robot_id, m.hex())
            self.mission = m
            self.acked.clear()  # a new mission: the leader has none of our maps
            self.last_ack = -1

    def on_ack(self, _key: str, raw: bytes) -> None:
        robot_id = self.robot_id
        m = self.current()
        if m is None:
            return
        try:
            msg = decode(raw, self.keys, m, time.time())
        except BadMessage as exc:
            log.debug("robot %d: ack rejected: %s", robot_id, exc)
            return
        if (isinstance(msg, AckMessage) and msg.sender == self.leader and msg.robot == robot_id
                and msg.seq > self.last_ack):
            with self.lock:
                self.last_ack = msg.seq
                new = sorted(set(msg.done) - self.acked)
                self.acked.update(msg.done)
            if new:
                log.info("robot %d: the leader acknowledged the map of rendezvous %s", robot_id,
                         new)

    def unacked(self) -> list[int]:
        with self.lock:
            return [k for k in self.maps if k not in self.acked]

    def send_map(self, k: int) -> None:
        m = self.current()
        if m is not None:
            self.transport.publish(map_key(self.team, self.robot_id),
                                   encode(self.maps[k], self.keys, m))

    def tick(self) -> None:
        """Resend what the leader has not acknowledged (asking for its mission first)."""
        todo = self.unacked()
        if self.current() is None or todo:
            self.ask_mission()
        for k in self.unacked():
            self.send_map(k)

    def rendezvous(self, a: MapArrival) -> None:
        """A rendezvous: this robot's map message for it, sent now and resent until acked."""
        step = round((a.time_s - self.share.start_s) / self.dt)
        k = len(self.maps)
        fm = self.share.message(a, k)
        self.maps[k] = MapMessage(self.robot_id, _seq(step, 1), fm.time_s, k, fm.map, fm.pose,
                                  fm.pose_cov, fm.z_other_self)
        self.send_map(k)


def _follow_mission(node: _FollowerLink, heartbeat_s: float, stop: threading.Event | None,
                    clock: Callable[[], float]) -> bool:
    """The mission engine on this robot alone, step by step: its map message at each of its
    rendezvous, its pose every ``heartbeat_s`` once the leader's mission is known, the resends
    every ``resend_s``; False when ``stop`` ends it early."""
    robot_id, dt, share = node.robot_id, node.dt, node.share
    every_hb = max(1, round(heartbeat_s / dt))
    last_resend = clock()
    # the mission engine on this robot alone; its rendezvous send its map
    engine = share.engine(node.rendezvous)
    # a robot that has finished its route stays put and can still meet the leader
    last_step = math.ceil((share.end_s - share.start_s) / dt - 1e-9)
    for step in range(1, last_step + 1):
        if stop is not None and stop.is_set():
            return False
        n_sent = len(node.maps)
        engine.advance_to(share.start_s + step * dt)
        if step == last_step:
            engine.finish()  # the arrivals after the stream's last instant
        if len(node.maps) == n_sent and step % every_hb == 0 and (m := node.current()) is not None:
            pose, cov = share.pose(robot_id)
            node.transport.publish(pose_key(node.team, robot_id), encode(
                PoseMessage(robot_id, _seq(step, 0), share.start_s + step * dt, pose, cov),
                node.keys, m))
        if clock() - last_resend > node.resend_s:
            last_resend = clock()
            node.tick()
    return True


def _linger(node: _FollowerLink, linger_s: float, stop: threading.Event | None,
            clock: Callable[[], float], sleep: Callable[[float], None]) -> None:
    """After the robot's end: resend until the leader has acknowledged every map, ``linger_s``
    at most."""
    deadline = clock() + linger_s
    while node.unacked() and clock() < deadline:
        if stop is not None and stop.is_set():
            break
        node.tick()
        sleep(node.resend_s)
