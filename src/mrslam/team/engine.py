"""The mission engine: the one loop every source's stream runs through.

A source (the simulator, a CSV log, an MRCLAM folder: :mod:`mrslam.events`) gives a
time-ordered stream of events. :func:`run_engine` walks it on one clock: at every instant each
robot that is due advances its estimator (FastSLAM 2.0 or the smoother) in its own motion model
(:class:`StepRobot`: fixed-rate bicycle controls, one estimate per control step;
:class:`UnicycleRobot`: variable-rate unicycle odometry integrated exactly between measurement
instants), then the follower maps due at that instant arrive at the leader (at encounters found
by :func:`find_encounters` from the robots' sightings of each other, and periodically:
:func:`arrival_schedule`), then the controls issued at that instant are taken in. What the
leader does with an arriving map (the Fig. 3 selector, the checks, the merge:
:class:`mrslam.team.leader.Leader`) and what is recorded is the caller's ``arrive``.
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.align import Rendezvous, RendezvousObservation
from mrslam.arrays import FloatArray
from mrslam.errors import DataError
from mrslam.events import EventLog, Odometry, Scan, Sighting
from mrslam.geometry import compose
from mrslam.merge import GlobalMap
from mrslam.motion.unicycle import unicycle_increment
from mrslam.slam import Estimator
from mrslam.slam.runner import RobotRunner
from mrslam.team.leader import matrix


# ---------------------------------------------------------------------- encounters
@dataclass(frozen=True)
class Encounter:
    """A leader/follower encounter: both measured each other within the pairing window.

    Attributes:
        time_s: when the leader processes it, the later of the two measurement times [s].
        follower_id: the follower.
        t_leader_s, t_follower_s: times of the leader's and the follower's measurement [s].
        z_leader_follower: ``(range [m], bearing [rad])`` of the follower measured by the leader.
        z_follower_leader: the leader measured by the follower.
    """

    time_s: float
    follower_id: int
    t_leader_s: float
    t_follower_s: float
    z_leader_follower: tuple[float, float]
    z_follower_leader: tuple[float, float]


def find_encounters(sightings: Iterable[Sighting], leader_id: int, window_s: float,
                    gap_s: float) -> list[Encounter]:
    """Encounters of the leader with every other robot, in time order.

    Each sighting of a follower by the leader is paired with the follower's sighting of the
    leader closest in time, if within ``window_s`` (0: at the same time). A pairing starts a new
    encounter when the previous pairing of that follower is more than ``gap_s`` earlier (or
    there was none); pairings in between belong to the running encounter.
    """
    by_pair: dict[tuple[int, int], list[tuple[float, float, float]]] = {}
    for s in sightings:
        if leader_id in (s.observer_id, s.observed_id) and s.observer_id != s.observed_id:
            by_pair.setdefault((s.observer_id, s.observed_id), []).append(
                (s.t_s, s.range_m, s.bearing_rad))
    out: list[Encounter] = []
    followers = sorted({j for i, j in by_pair if i == leader_id})
    for fid in followers:
        a = np.asarray(by_pair[(leader_id, fid)], dtype=float).reshape(-1, 3)
        b = np.asarray(by_pair.get((fid, leader_id), []), dtype=float).reshape(-1, 3)
        if a.shape[0] == 0 or b.shape[0] == 0:
            continue
        if b.shape[0] > 1:
            j = np.clip(np.searchsorted(b[:, 0], a[:, 0]), 1, b.shape[0] - 1)
            left = np.abs(b[j - 1, 0] - a[:, 0]) <= np.abs(b[j, 0] - a[:, 0])
            j = np.where(left, j - 1, j)
        else:
            j = np.zeros(a.shape[0], np.int64)
        close = np.abs(b[j, 0] - a[:, 0]) <= window_s
        last: float | None = None
        for i in np.flatnonzero(close):
            t = max(float(a[i, 0]), float(b[j[i], 0]))
            if last is None or t - last > gap_s:
                out.append(Encounter(t, fid, float(a[i, 0]), float(b[j[i], 0]),
                                     (float(a[i, 1]), float(a[i, 2])),
                                     (float(b[j[i], 1]), float(b[j[i], 2]))))
            last = t
    out.sort(key=lambda e: (e.time_s, e.follower_id))
    return out


def mutual_rendezvous(pose_leader: FloatArray, cov_leader: FloatArray, z_leader_follower: ArrayLike,
                      pose_follower: FloatArray, cov_follower: FloatArray,
                      z_follower_leader: ArrayLike, sigma_range_m: float,
                      sigma_bearing_rad: float) -> Rendezvous:
    """The inter-robot method's input: both robots' poses (with covariances) and their
    (range [m], bearing [rad]) measurements of each other, both with the same noise."""
    z_lf, z_fl = np.asarray(z_leader_follower), np.asarray(z_follower_leader)
    obs = RendezvousObservation(
        range_self_other_m=float(z_lf[0]), bearing_self_other_rad=float(z_lf[1]),
        range_other_self_m=float(z_fl[0]), bearing_other_self_rad=float(z_fl[1]),
        sigma_range_self_other_m=sigma_range_m, sigma_bearing_self_other_rad=sigma_bearing_rad,
        sigma_range_other_self_m=sigma_range_m, sigma_bearing_other_self_rad=sigma_bearing_rad)
    return Rendezvous(pose_self=pose_leader, pose_other=pose_follower, observation=obs,
                      pose_self_cov=cov_leader, pose_other_cov=cov_follower)


def encounter_rendezvous(enc: Encounter, pose_leader: FloatArray, cov_leader: FloatArray,
                         pose_follower: FloatArray, cov_follower: FloatArray,
                         sigma_range_m: float, sigma_bearing_rad: float) -> Rendezvous:
    """:func:`mutual_rendezvous` at an encounter (its measurements of each other)."""
    return mutual_rendezvous(pose_leader, cov_leader, enc.z_leader_follower, pose_follower,
                             cov_follower, enc.z_follower_leader, sigma_range_m,
                             sigma_bearing_rad)


@dataclass(frozen=True)
class MapArrival:
    """Follower ``follower_id``'s map arrives at the leader at ``time_s`` [s]: at ``encounter``
    (with the robots' mutual measurements) or, if None, periodically."""

    time_s: float
    follower_id: int
    encounter: Encounter | None = None


def arrival_schedule(encounters: Sequence[Encounter], spans: Mapping[int, tuple[float, float]],
                     period_s: float) -> list[MapArrival]:
    """Every follower map the leader gets: one at each encounter and, with ``period_s > 0``,
    one from each follower every ``period_s`` within its span ``(start, end)`` [s]. In time
    order; at one time encounters first."""
    out = [(e.time_s, 0, MapArrival(e.time_s, e.follower_id, e)) for e in encounters]
    if period_s > 0:
        for r, (t0, t1) in spans.items():
            out += [(float(t), 1, MapArrival(float(t), r))
                    for t in np.arange(t0 + period_s, t1, period_s)]
    out.sort(key=lambda c: (c[0], c[1]))
    return [a for _, _, a in out]


@dataclass(frozen=True, eq=False, kw_only=True)
class ArrivalRecord:
    """One follower map as the leader processed it (every source records these; a source's
    record adds its own context and the truth it has).

    Attributes:
        index: the arrival's number (from 0); time_s: when it arrived [s].
        overlap, overlap_true: shared landmarks as counted and truly.
        decision, method, reason: the selector's choice and account.
        success: a transform was found; T, cov: it (NaN if none).
        alternatives: every method's outcome, by name.
        global_map: the global map after this arrival.
        accepted: the transform passed the check and was merged; ``check`` says why.
        robot_gate: the robot-robot measurement gate's account ("" without a measurement).
    """

    index: int
    time_s: float
    follower_id: int
    overlap: int
    overlap_true: int
    decision: str
    method: str
    reason: str
    success: bool
    T: FloatArray
    cov: FloatArray
    alternatives: dict[str, dict[str, object]]
    global_map: GlobalMap
    accepted: bool = True
    check: str = ""
    robot_gate: str = ""


class ArrivalOutcome(Protocol):
    """What a source records of one follower map at the leader (the selector's choice, the
    transform, its check and the global map after it)."""

    @property
    def overlap(self) -> int: ...
    @property
    def overlap_true(self) -> int: ...
    @property
    def decision(self) -> str: ...
    @property
    def method(self) -> str: ...
    @property
    def reason(self) -> str: ...
    @property
    def success(self) -> bool: ...
    @property
    def accepted(self) -> bool: ...
    @property
    def check(self) -> str: ...
    @property
    def T(self) -> FloatArray: ...
    @property
    def cov(self) -> FloatArray: ...
    @property
    def T_true(self) -> FloatArray | None: ...
    @property
    def error(self) -> FloatArray | None: ...
    @property
    def alternatives(self) -> dict[str, dict[str, object]]: ...
    @property
    def global_map(self) -> GlobalMap: ...
    @property
    def leader_map_size(self) -> int: ...
    @property
    def follower_map_size(self) -> int: ...


def outcome_dict(rec: ArrivalOutcome) -> dict[str, object]:
    """The record of an arrival as JSON-ready values (``rendezvous.json``; the transform's
    matrix None when none was found, the truth and the error None when unknown)."""
    err = rec.error
    return {
        "overlap": rec.overlap,
        "overlap_true": rec.overlap_true,
        "decision": rec.decision,
        "method": rec.method,
        "reason": rec.reason,
        "success": rec.success,
        "accepted": rec.accepted,
        "check": rec.check,
        "T_leader_follower": rec.T.tolist(),
        "T_matrix": matrix(rec.T) if rec.success else None,
        "cov_T": rec.cov.tolist(),
        "T_true": None if rec.T_true is None else rec.T_true.tolist(),
        "error_abs": None if err is None else err.tolist(),
        "alternatives": rec.alternatives,
        "global_map_landmarks": len(rec.global_map),
        "leader_map_landmarks": rec.leader_map_size,
        "follower_map_landmarks": rec.follower_map_size,
    }


# ---------------------------------------------------------------------- robots
class EngineRobot(Protocol):
    """One robot as the engine drives it."""

    #: True: every control is an instant of its own (fixed-rate); False: instants are the
    #: robot's measurement times
    steps_per_control: bool

    def odometry(self, ev: Odometry) -> None:
        """Take in a control issued at ``ev.t_s``."""

    def instant(self, t_s: float, scan: Scan | None) -> None:
        """Advance to ``t_s`` (the robot measured something then, or its control step ended)
        and take in its scan there, if any."""


class StepRobot:
    """A fixed-rate bicycle robot (the simulator's and CSV logs'): one control step per instant,
    replayed by :class:`~mrslam.slam.runner.RobotRunner` from the per-robot log the intake
    (:func:`mrslam.team.intake.mission_log`) made of this stream, scans included."""

    steps_per_control = True

    def __init__(self, runner: RobotRunner):
        self.runner = runner
        self._pending = False

    def odometry(self, ev: Odometry) -> None:
        k = self.runner.step_index
        controls = self.runner.stream.controls
        if (ev.model != "bicycle" or k >= controls.shape[0]
                or (controls[k, 0], controls[k, 1]) != (ev.v_mps, ev.turn)):
            raise DataError(f"robot {ev.robot_id}: the control at {ev.t_s!r} s is not step {k} "
                            "of the log the robot replays")
        self._pending = True

    def instant(self, t_s: float, scan: Scan | None) -> None:
        if self._pending and not self.runner.done:
            self.runner.step()
        self._pending = False


class LandmarkThinning:
    """Uses, per landmark, its first measurement, then each one at least ``interval_s`` after
    the last one used (0: every one). The camera measures a landmark several times a second
    with errors correlated over seconds; a filter that takes them as independent grows
    overconfident."""

    def __init__(self, interval_s: float):
        self.interval_s = interval_s
        self._last: dict[int, float] = {}

    def keep(self, t_s: float, ids: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Which of the measurements ``ids`` at ``t_s`` to use (time-ordered calls)."""
        keep = np.ones(ids.shape[0], dtype=bool)
        if self.interval_s <= 0:
            return keep
        last = self._last
        for i, lid in enumerate(ids.tolist()):
            prev = last.get(lid)
            if prev is not None and t_s - prev < self.interval_s:
                keep[i] = False
            else:
                last[lid] = t_s
        return keep


class UnicycleRobot:
    """A robot with variable-rate unicycle odometry (speed, angular velocity), each sample held
    for its ``dt_s``. At every measurement instant the motion since the previous one is applied
    exactly with one :meth:`~mrslam.slam.FastSlam2.predict_unicycle` call (samples clipped to
    the interval), then the landmark scan, and the estimate is recorded.

    Args:
        slam: the robot's estimator.
        start_s: its time origin [s] (its frame is its pose then); earlier measurements are
            not used.
        landmark_interval_s: a landmark's measurement is used only if none of the same
            landmark was in the last ``landmark_interval_s`` seconds (0: every one).
    """

    steps_per_control = False

    def __init__(self, slam: Estimator, start_s: float, landmark_interval_s: float = 0.0):
        self.slam = slam
        self.start_s = start_s
        self._thinning = LandmarkThinning(landmark_interval_s)
        self._seg: list[tuple[float, float, float, float]] = []
        self.t_prev = start_s
        self.times: list[float] = []
        self.est: list[FloatArray] = [np.zeros(3)]
        self.cov: list[FloatArray] = [np.zeros((3, 3))]
        self.odo: list[FloatArray] = [np.zeros(3)]
        self.dr = np.zeros(3)
        self.n_scans = 0
        self.wall_s = 0.0

    def odometry(self, ev: Odometry) -> None:
        if ev.model != "unicycle":
            raise DataError(f"robot {ev.robot_id}: a {ev.model} control for a unicycle robot")
        self._seg.append((ev.t_s, ev.t_s + ev.dt_s, ev.v_mps, ev.turn))

    def instant(self, t_s: float, scan: Scan | None) -> None:
        keep = None if scan is None else self._thinning.keep(t_s, scan.ids)
        if t_s < self.start_s:
            return
        t0 = time.perf_counter()
        if self._seg:
            seg = np.asarray(self._seg, dtype=float)
            s = np.maximum(seg[:, 0], self.t_prev)
            e = np.minimum(seg[:, 1], t_s)
            dt = np.maximum(e - s, 0.0)
            ok = dt > 0
            if ok.any():
                v, w, dt = seg[ok, 2], seg[ok, 3], dt[ok]
                delta = self.slam.predict_unicycle(v, w, dt)
                if delta is None:
                    delta, _ = unicycle_increment(v, w, dt, np.zeros((2, 2)))
                self.dr = compose(self.dr, delta)
            self._seg = [x for x in self._seg if x[1] > t_s]
        if scan is not None and keep is not None and keep.any():
            self.slam.update(scan.z[keep], scan.signatures[keep], scan.ids[keep])
            self.n_scans += 1
        mean, cov = self.slam.pose_estimate()
        self.times.append(t_s)
        self.est.append(mean)
        self.cov.append(cov)
        self.odo.append(self.dr)
        self.t_prev = t_s
        self.wall_s += time.perf_counter() - t0

    def pose_at(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """The recorded estimate at (or just before) ``t_s``."""
        i = bisect.bisect_right(self.times, t_s)
        return self.est[i], self.cov[i]


# ---------------------------------------------------------------------- the loop
class Engine:
    """A stream running through the robots and the leader on one clock, one instant at a time
    (:meth:`step`, :meth:`advance_to`) or to its end (:meth:`finish`, :func:`run_engine`).

    At each instant ``t`` of the stream: the arrivals due before ``t``; every robot that is due
    (it measured something at ``t``, or a fixed-rate robot's control step ended) advances and
    takes in its scan; the arrivals at ``t``; the controls issued at ``t``; then ``after(t)``.
    Arrivals after the stream's last instant come last. Events of robots not in ``robots``
    are skipped.
    """

    def __init__(self, stream: EventLog, robots: Mapping[int, EngineRobot],
                 arrivals: Sequence[MapArrival], arrive: Callable[[MapArrival], None],
                 after: Callable[[float], None] | None = None):
        self.stream = stream
        self.robots = robots
        self.queue = list(arrivals)
        self.arrive = arrive
        self.after = after
        self._i = 0
        self._qi = 0
        self._awaiting: set[int] = set()

    @property
    def done(self) -> bool:
        """Every event has been taken in."""
        return self._i >= len(self.stream.events)

    def _arrivals(self, t: float, inclusive: bool) -> None:
        q = self.queue
        while self._qi < len(q) and (q[self._qi].time_s <= t if inclusive
                                     else q[self._qi].time_s < t):
            self._qi += 1
            self.arrive(q[self._qi - 1])

    def step(self) -> float:
        """Process the next instant; returns its time [s].

        Raises:
            DataError: two scans of one robot at one time.
        """
        events, robots = self.stream.events, self.robots
        n, i = len(events), self._i
        t = events[i].t_s
        self._arrivals(t, inclusive=False)
        scans: dict[int, Scan] = {}
        due = self._awaiting
        awaiting: set[int] = set()
        controls: list[Odometry] = []
        while i < n and events[i].t_s == t:
            ev = events[i]
            i += 1
            if isinstance(ev, Odometry):
                controls.append(ev)
            elif isinstance(ev, Scan):
                if ev.robot_id in scans:
                    raise DataError(f"{self.stream.source}: robot {ev.robot_id} has two scans "
                                    f"at {t!r} s")
                scans[ev.robot_id] = ev
                due.add(ev.robot_id)
            elif isinstance(ev, Sighting):
                due.add(ev.observer_id)
        self._i = i
        for r in sorted(due):
            rb = robots.get(r)
            if rb is not None:
                rb.instant(t, scans.get(r))
        self._arrivals(t, inclusive=True)
        for ev in controls:
            rb = robots.get(ev.robot_id)
            if rb is not None:
                rb.odometry(ev)
                if rb.steps_per_control:
                    awaiting.add(ev.robot_id)
        self._awaiting = awaiting
        if self.after is not None:
            self.after(t)
        return t

    def advance_to(self, t_s: float) -> None:
        """Process every instant up to ``t_s`` (inclusive)."""
        events = self.stream.events
        while self._i < len(events) and events[self._i].t_s <= t_s:
            self.step()

    def finish(self) -> None:
        """Process the rest of the stream and every arrival left."""
        while not self.done:
            self.step()
        self._arrivals(math.inf, inclusive=True)


def run_engine(stream: EventLog, robots: Mapping[int, EngineRobot],
               arrivals: Sequence[MapArrival], arrive: Callable[[MapArrival], None],
               after: Callable[[float], None] | None = None) -> None:
    """Run a stream through the robots and the leader on one clock, to its end
    (:class:`Engine`).

    Raises:
        DataError: two scans of one robot at one time.
    """
    Engine(stream, robots, arrivals, arrive, after).finish()


__all__ = [
    "ArrivalOutcome",
    "ArrivalRecord",
    "Encounter",
    "Engine",
    "EngineRobot",
    "LandmarkThinning",
    "MapArrival",
    "StepRobot",
    "UnicycleRobot",
    "arrival_schedule",
    "encounter_rendezvous",
    "find_encounters",
    "outcome_dict",
    "run_engine",
]
