"""The mission's input: one time-ordered stream of sensor events, whatever its source.

A mission consumes, per robot, its odometry (the controls of a fixed-rate motion model), its
landmark scans (range-bearing measurements with ids and signatures) and the robots' sightings of
each other, plus, for scoring only, the ground truth when the source has it. Two sources give
such a stream: the simulator (:func:`simulation_events` of a
:class:`~mrslam.sim.scenario.SimulationLog`) and a CSV log on disk
(:func:`mrslam.io.csvlog.read_log`, format in ``docs/log_format.md``). :func:`mission_log` is the
mission's one intake: it turns a stream into the per-robot streams the filters replay and the
mutual sightings the rendezvous are made of, so :func:`mrslam.team.run_mission` runs the same
code on either source.

Times are ``step * dt_s`` on one clock that starts at 0: odometry row ``k`` is the control held
over ``[k dt, (k + 1) dt)``; a scan, a sighting or a true pose at step ``s`` is at ``s dt``, after
control step ``s`` (scans and sightings need ``s >= 1``).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace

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


@dataclass(frozen=True)
class Odometry:
    """Robot ``robot_id``'s control over ``[step dt, (step + 1) dt)``: speed [m/s] and steering
    angle [rad] of the bicycle model (``vehicle.wheelbase_m``)."""

    step: int
    robot_id: int
    v_mps: float
    steer_rad: float


@dataclass(frozen=True, eq=False)
class Scan:
    """One landmark scan of robot ``robot_id`` after control step ``step``: ``ids`` ``(K,)``
    (``-1``: unknown), ``z`` ``(K, 2)`` (range [m], bearing [rad] from the heading),
    ``signatures`` ``(K, 2)`` (width [m], height [m])."""

    step: int
    robot_id: int
    ids: NDArray[np.int64]
    z: FloatArray
    signatures: FloatArray


@dataclass(frozen=True)
class Sighting:
    """Robot ``observer_id`` measured robot ``observed_id`` at step ``step``: range [m] and
    bearing [rad] from the observer's heading to the observed robot's position."""

    step: int
    observer_id: int
    observed_id: int
    range_m: float
    bearing_rad: float


@dataclass(frozen=True)
class TruePose:
    """Ground truth: robot ``robot_id``'s pose (x [m], y [m], heading [rad]) in the world frame
    at step ``step`` (scoring only; no filter sees it)."""

    step: int
    robot_id: int
    x_m: float
    y_m: float
    theta_rad: float


Event = Odometry | Scan | Sighting | TruePose

#: order of event kinds at one instant: what was measured at ``s dt``, then the control from it
_KIND_ORDER = {Scan: 0, Sighting: 1, TruePose: 2, Odometry: 3}


def event_key(ev: Event) -> tuple[int, int, int]:
    """The stream's order: step, then kind (scans, sightings, truth, odometry), then robot."""
    robot = ev.observer_id if isinstance(ev, Sighting) else ev.robot_id
    return ev.step, _KIND_ORDER[type(ev)], robot


@dataclass(frozen=True, eq=False)
class EventLog:
    """A source's whole stream.

    Attributes:
        dt_s: the control period [s].
        robot_ids: the robots, ascending.
        events: every event in :func:`event_key` order.
        world: the true landmarks (ids ``0..N-1``, world frame), None if the source has none.
        source: where it came from (a folder, ``"simulator"``), for messages.
    """

    dt_s: float
    robot_ids: tuple[int, ...]
    events: tuple[Event, ...]
    world: World | None = None
    source: str = "simulator"

    def __iter__(self) -> Iterator[Event]:
        return iter(self.events)

    @property
    def n_steps(self) -> int:
        """The longest robot's number of control steps."""
        return 1 + max((e.step for e in self.events if isinstance(e, Odometry)), default=-1)


def sorted_events(events: Iterable[Event]) -> tuple[Event, ...]:
    return tuple(sorted(events, key=event_key))


def simulation_events(sim: SimulationLog) -> EventLog:
    """The simulator as a source: a simulated mission's stream (controls as the filters get them,
    with their noise; scans; both directions of every mutual sighting; the true poses)."""
    events: list[Event] = []
    for rid, log in sim.robots.items():
        events += [Odometry(k, rid, float(v), float(g)) for k, (v, g) in enumerate(log.controls)]
        events += [Scan(int(s), rid, sc.ids, sc.z, sc.signatures)
                   for s, sc in zip(log.obs_steps, log.scans, strict=True)]
        events += [TruePose(k, rid, float(p[0]), float(p[1]), float(p[2]))
                   for k, p in enumerate(log.true_pose_world)]
    for ob in sim.inter_robot:
        events.append(Sighting(ob.step, ob.robot_i, ob.robot_j, float(ob.z_ij[0]),
                               float(ob.z_ij[1])))
        events.append(Sighting(ob.step, ob.robot_j, ob.robot_i, float(ob.z_ji[0]),
                               float(ob.z_ji[1])))
    return EventLog(dt_s=sim.scenario.config.sim.dt_control_s, robot_ids=tuple(sorted(sim.robots)),
                    events=sorted_events(events), world=sim.scenario.world)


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
    if stream.world is None:
        raise DataError(f"{src}: a mission needs the true landmarks (landmarks_truth.csv) to "
                        "score its maps")
    if set(stream.robot_ids) != set(scenario.robot_ids):
        raise DataError(f"{src}: the log's robots {list(stream.robot_ids)} are not the "
                        f"scenario's {scenario.robot_ids}")
    if abs(stream.dt_s - cfg.sim.dt_control_s) > 1e-9 * cfg.sim.dt_control_s:
        raise DataError(f"{src}: the log's dt_s {stream.dt_s!r} differs from the scenario's "
                        f"sim.dt_control_s {cfg.sim.dt_control_s!r}")
    robots = {r: _Robot() for r in stream.robot_ids}
    sightings: dict[tuple[int, int, int], tuple[float, float]] = {}
    for ev in stream:
        if isinstance(ev, Odometry):
            r = robots[ev.robot_id]
            if ev.step != len(r.controls):
                raise DataError(f"{src}: robot {ev.robot_id} odometry step {ev.step} follows step "
                                f"{len(r.controls) - 1}; controls must be consecutive from 0")
            r.controls.append((ev.v_mps, ev.steer_rad))
        elif isinstance(ev, Scan):
            r = robots[ev.robot_id]
            r.scan_steps.append(ev.step)
            r.scans.append(LandmarkObservations(ids=np.asarray(ev.ids, dtype=np.int64),
                                                z=np.asarray(ev.z, dtype=float),
                                                signatures=np.asarray(ev.signatures,
                                                                      dtype=float)))
        elif isinstance(ev, Sighting):
            sightings[(ev.step, ev.observer_id, ev.observed_id)] = (ev.range_m, ev.bearing_rad)
        else:
            r = robots[ev.robot_id]
            if ev.step != len(r.truth):
                raise DataError(f"{src}: robot {ev.robot_id} ground truth step {ev.step} follows "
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
        logs[rid] = RobotLog(robot_id=rid, start_pose_world=truth[0].copy(), dt_s=stream.dt_s,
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


__all__ = ["Event", "EventLog", "Odometry", "Scan", "Sighting", "TruePose", "event_key",
           "mission_log", "simulation_events", "sorted_events"]
