"""The mission's input: one time-ordered stream of sensor events, whatever its source.

A mission consumes, per robot, its odometry (controls of the robot's own motion model: bicycle
or unicycle, each held for its ``dt_s``), its landmark scans (range-bearing measurements with ids
and signatures) and the robots' sightings of each other, plus, for scoring only, the ground truth
when the source has it. Every event has a time ``t_s`` [s] on one clock. Three sources give such
a stream: the simulator (:func:`simulation_events` of a
:class:`~mrslam.sim.scenario.SimulationLog`), a CSV log on disk
(:func:`mrslam.io.csvlog.read_log`, format in ``docs/log_format.md``) and an MRCLAM dataset
folder (:func:`mrslam.io.mrclam.mrclam_events`). The mission engine
(:func:`mrslam.team.engine.run_engine`) runs every robot's estimator over a stream.

The simulator and bicycle CSV logs are fixed-rate (``EventLog.dt_s``): odometry row ``k`` is
the control held over ``[k dt, (k + 1) dt)``; a scan, a sighting or a true pose at step ``s``
is at ``s dt``, after control step ``s`` (scans and sightings need ``s >= 1``).
:func:`mission_log` turns such a stream into the per-robot logs of the simulated mission
(:func:`mrslam.team.run_mission`) and the truth it scores against.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mrslam.errors import DataError
from mrslam.sim.scenario import (
    InterRobotObservation,
    RobotLog,
    Scenario,
    SimulationLog,
)
from mrslam.sim.sensors import LandmarkObservations
from mrslam.sim.world import World

FloatArray = NDArray[np.float64]


#: a robot's motion model: ``"bicycle"`` (speed, steering angle; the simulator's vehicles) or
#: ``"unicycle"`` (speed, angular velocity; wheel odometry such as MRCLAM's)
MotionModel = Literal["bicycle", "unicycle"]


@dataclass(frozen=True, slots=True)
class Odometry:
    """Robot ``robot_id``'s control held over ``[t_s, t_s + dt_s)`` in its motion model: speed
    ``v_mps`` [m/s] and ``turn``, the steering angle [rad] of the bicycle model
    (``vehicle.wheelbase_m``) or the angular velocity [rad/s] of the unicycle model."""

    t_s: float
    robot_id: int
    v_mps: float
    turn: float
    dt_s: float
    model: MotionModel = "bicycle"


@dataclass(frozen=True, eq=False, slots=True)
class Scan:
    """One landmark scan of robot ``robot_id`` at time ``t_s``: ``ids`` ``(K,)`` (``-1``:
    unknown), ``z`` ``(K, 2)`` (range [m], bearing [rad] from the heading), ``signatures``
    ``(K, 2)`` (width [m], height [m]; any two numbers that tell landmarks apart)."""

    t_s: float
    robot_id: int
    ids: NDArray[np.int64]
    z: FloatArray
    signatures: FloatArray


@dataclass(frozen=True, slots=True)
class Sighting:
    """Robot ``observer_id`` measured robot ``observed_id`` at time ``t_s``: range [m] and
    bearing [rad] from the observer's heading to the observed robot's position."""

    t_s: float
    observer_id: int
    observed_id: int
    range_m: float
    bearing_rad: float


@dataclass(frozen=True, slots=True)
class TruePose:
    """Ground truth: robot ``robot_id``'s pose (x [m], y [m], heading [rad]) in the world frame
    at time ``t_s`` (scoring only; no filter sees it)."""

    t_s: float
    robot_id: int
    x_m: float
    y_m: float
    theta_rad: float


Event = Odometry | Scan | Sighting | TruePose

#: order of event kinds at one instant: what was measured at ``t``, then the control from it
KIND_ORDER = {Scan: 0, Sighting: 1, TruePose: 2, Odometry: 3}


def event_key(ev: Event) -> tuple[float, int, int]:
    """The stream's order: time, then kind (scans, sightings, truth, odometry), then robot."""
    robot = ev.observer_id if isinstance(ev, Sighting) else ev.robot_id
    return ev.t_s, KIND_ORDER[type(ev)], robot


@dataclass(frozen=True, eq=False)
class EventLog:
    """A source's whole stream.

    Attributes:
        dt_s: the control period [s] of a fixed-rate stream (every time a multiple of it), None
            for a variable-rate one.
        robot_ids: the robots, ascending.
        events: every event in :func:`event_key` order.
        world: the true landmarks (world frame), None if the source has none.
        source: where it came from (a folder, ``"simulator"``), for messages.
        start_s: each robot's time origin [s] (its frame is its pose then); None: each robot's
            first odometry time.
    """

    dt_s: float | None
    robot_ids: tuple[int, ...]
    events: tuple[Event, ...]
    world: World | None = None
    source: str = "simulator"
    start_s: dict[int, float] | None = None

    def __iter__(self) -> Iterator[Event]:
        return iter(self.events)

    @property
    def n_steps(self) -> int:
        """The longest robot's number of control steps of a fixed-rate stream."""
        dt = self.dt_s
        if dt is None:
            raise DataError(f"{self.source}: a variable-rate stream has no control steps; a "
                            "simulated mission needs a fixed-rate one (run a unicycle log with "
                            "mrslam mrclam DIR)")
        return 1 + max((round(e.t_s / dt) for e in self.events if isinstance(e, Odometry)),
                       default=-1)

    def starts(self) -> dict[int, float]:
        """Each robot's time origin [s]: :attr:`start_s`, else its first odometry time."""
        if self.start_s is not None:
            return dict(self.start_s)
        out: dict[int, float] = {}
        for ev in self.events:
            if isinstance(ev, Odometry) and ev.robot_id not in out:
                out[ev.robot_id] = ev.t_s
        return out


def sorted_events(events: Iterable[Event]) -> tuple[Event, ...]:
    return tuple(sorted(events, key=event_key))


def same_event(a: Event, b: Event) -> bool:
    """Whether two events are equal field by field (a :class:`Scan` holds arrays, so it is not
    compared by ``==``)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, Scan):
        assert isinstance(b, Scan)
        return ((a.t_s, a.robot_id) == (b.t_s, b.robot_id) and np.array_equal(a.ids, b.ids)
                and np.array_equal(a.z, b.z) and np.array_equal(a.signatures, b.signatures))
    return bool(a == b)


def simulation_events(sim: SimulationLog) -> EventLog:
    """The simulator as a source: a simulated mission's stream (controls as the filters get them,
    with their noise; scans; both directions of every mutual sighting; the true poses)."""
    dt = sim.scenario.config.sim.dt_control_s
    events: list[Event] = []
    for rid, log in sim.robots.items():
        events += [Odometry(k * dt, rid, float(v), float(g), dt)
                   for k, (v, g) in enumerate(log.controls)]
        events += [Scan(int(s) * dt, rid, sc.ids, sc.z, sc.signatures)
                   for s, sc in zip(log.obs_steps, log.scans, strict=True)]
        events += [TruePose(k * dt, rid, float(p[0]), float(p[1]), float(p[2]))
                   for k, p in enumerate(log.true_pose_world)]
    for ob in sim.inter_robot:
        events.append(Sighting(ob.step * dt, ob.robot_i, ob.robot_j, float(ob.z_ij[0]),
                               float(ob.z_ij[1])))
        events.append(Sighting(ob.step * dt, ob.robot_j, ob.robot_i, float(ob.z_ji[0]),
                               float(ob.z_ji[1])))
    return EventLog(dt_s=dt, robot_ids=tuple(sorted(sim.robots)), events=sorted_events(events),
                    world=sim.scenario.world)


@dataclass
class _Robot:
    controls: list[tuple[float, float]] = field(default_factory=list)
    scan_steps: list[int] = field(default_factory=list)
    scans: list[LandmarkObservations] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)


def mission_log(scenario: Scenario, stream: EventLog) -> SimulationLog:
    """The mission's intake: a source's stream as the per-robot logs the filters replay and the
    mutual sightings (both robots measured each other at the same step) the rendezvous use.

    The scenario gives the settings; its robots must be the stream's. The mission scores every
    map and transform against the truth, so the stream must hold the true landmarks and every
    robot's true poses (a log without them can be read, but not yet run as a mission).

    Raises:
        DataError: the stream does not fit the scenario, is not a fixed-rate stream from step 0,
            or lacks ground truth.
    """
    cfg = scenario.config
    src = stream.source
    if stream.dt_s is None:
        raise DataError(f"{src}: a variable-rate stream is not a fixed-rate mission log; "
                        "the simulated mission needs one control per sim.dt_control_s (run a "
                        "unicycle log with mrslam mrclam DIR)")
    if stream.world is None:
        raise DataError(f"{src}: a mission needs the true landmarks (landmarks_truth.csv) to "
                        "score its maps")
    if set(stream.robot_ids) != set(scenario.robot_ids):
        raise DataError(f"{src}: the log's robots {list(stream.robot_ids)} are not the "
                        f"scenario's {scenario.robot_ids}")
    dt = stream.dt_s
    if abs(dt - cfg.sim.dt_control_s) > 1e-9 * cfg.sim.dt_control_s:
        raise DataError(f"{src}: the log's dt_s {stream.dt_s!r} differs from the scenario's "
                        f"sim.dt_control_s {cfg.sim.dt_control_s!r}")
    robots = {r: _Robot() for r in stream.robot_ids}
    sightings: dict[tuple[int, int, int], tuple[float, float]] = {}
    for ev in stream:
        step = _step(ev.t_s, dt, src)
        if isinstance(ev, Odometry):
            r = robots[ev.robot_id]
            if ev.model != "bicycle" or abs(ev.dt_s - dt) > 1e-9 * dt:
                raise DataError(f"{src}: robot {ev.robot_id} odometry at {ev.t_s!r} s is not a "
                                f"bicycle control of the stream's period {dt!r} s")
            if step != len(r.controls):
                raise DataError(f"{src}: robot {ev.robot_id} odometry step {step} follows step "
                                f"{len(r.controls) - 1}; controls must be consecutive from 0")
            r.controls.append((ev.v_mps, ev.turn))
        elif isinstance(ev, Scan):
            r = robots[ev.robot_id]
            r.scan_steps.append(step)
            r.scans.append(LandmarkObservations(ids=np.asarray(ev.ids, dtype=np.int64),
                                                z=np.asarray(ev.z, dtype=float),
                                                signatures=np.asarray(ev.signatures,
                                                                      dtype=float)))
        elif isinstance(ev, Sighting):
            sightings[(step, ev.observer_id, ev.observed_id)] = (ev.range_m, ev.bearing_rad)
        else:
            r = robots[ev.robot_id]
            if step != len(r.truth):
                raise DataError(f"{src}: robot {ev.robot_id} ground truth step {step} follows "
                                f"step {len(r.truth) - 1}; true poses must be consecutive from 0")
            r.truth.append((ev.x_m, ev.y_m, ev.theta_rad))
    logs: dict[int, RobotLog] = {}
    for rid, r in robots.items():
        T = len(r.controls)
        if T == 0:
            raise DataError(f"{src}: robot {rid} has no odometry")
        late = [s for s in r.scan_steps if not 1 <= s <= T]
        if late:
            raise DataError(f"{src}: robot {rid} scan at step {late[0]} is outside its "
                            f"odometry's steps 1..{T}")
        if len(r.truth) != T + 1:
            raise DataError(f"{src}: robot {rid} has {len(r.truth)} true poses; a mission needs "
                            f"one per step 0..{T} ({T} control steps) to score its maps")
        truth = np.asarray(r.truth, dtype=float)
        ctrl = np.asarray(r.controls, dtype=float).reshape(-1, 2)
        logs[rid] = RobotLog(robot_id=rid, start_pose_world=truth[0].copy(), dt_s=dt,
                             true_pose_world=truth, controls=ctrl,
                             controls_true=np.full_like(ctrl, np.nan),
                             obs_steps=np.asarray(r.scan_steps, dtype=np.int64),
                             scans=tuple(r.scans))
    mutual = []
    for (step, i, j), z_ij in sorted(sightings.items()):
        if i < j and (z_ji := sightings.get((step, j, i))) is not None:
            mutual.append(InterRobotObservation(step, i, j, np.asarray(z_ij, dtype=float),
                                                np.asarray(z_ji, dtype=float)))
    world = stream.world
    scn = scenario if world is scenario.world else replace(scenario, world=world)
    return SimulationLog(scenario=scn, robots=logs, inter_robot=tuple(mutual))


def _step(t_s: float, dt: float, src: str) -> int:
    k = round(t_s / dt)
    if abs(k * dt - t_s) > 1e-6 * dt:
        raise DataError(f"{src}: time {t_s!r} s is not a multiple of the stream's dt_s {dt!r}")
    return k


__all__ = [
    "KIND_ORDER",
    "Event",
    "EventLog",
    "MotionModel",
    "Odometry",
    "Scan",
    "Sighting",
    "TruePose",
    "event_key",
    "mission_log",
    "same_event",
    "simulation_events",
    "sorted_events",
]
