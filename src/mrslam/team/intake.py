"""The simulated mission's intake: a fixed-rate source's stream (:mod:`mrslam.events`) as the
per-robot logs the filters replay (:func:`mission_log`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from mrslam.errors import DataError
from mrslam.events import EventLog, Odometry, Scan, Sighting, World
from mrslam.sim.scenario import InterRobotObservation, RobotLog, Scenario, SimulationLog
from mrslam.sim.sensors import LandmarkObservations

#: the world of a stream without true landmarks
NO_WORLD = World(ids=np.zeros(0, np.int64), xy=np.zeros((0, 2)), z=np.zeros(0), width=np.zeros(0))


@dataclass
class _Robot:
    controls: list[tuple[float, float]] = field(default_factory=list)
    scan_steps: list[int] = field(default_factory=list)
    scans: list[LandmarkObservations] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)


def mission_log(scenario: Scenario, stream: EventLog) -> SimulationLog:
    """The mission's intake: a source's stream as the per-robot logs the filters replay and the
    mutual sightings (both robots measured each other at the same step) the rendezvous use.

    The scenario gives the settings; its robots must be the stream's. Running needs no truth:
    the true landmarks are the stream's (none if it has none: the scenario's own world is
    never used for a recorded stream), and a robot without true poses gets NaN ones (its start
    pose unknown), which scoring reports as what it cannot score.

    Raises:
        DataError: the stream does not fit the scenario, is not a fixed-rate stream from step 0,
            or has some but not all of a robot's true poses.
    """
    cfg = scenario.config
    src = stream.source
    if stream.dt_s is None:
        raise DataError(f"{src}: a variable-rate stream is not a fixed-rate mission log; "
                        "the simulated mission needs one control per sim.dt_control_s (run a "
                        "unicycle log with mrslam mrclam DIR)")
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
        if r.truth and len(r.truth) != T + 1:
            raise DataError(f"{src}: robot {rid} has {len(r.truth)} true poses; a mission scores "
                            f"with one per step 0..{T} ({T} control steps) or none")
        truth = (np.asarray(r.truth, dtype=float) if r.truth
                 else np.full((T + 1, 3), np.nan))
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
    world = stream.world if stream.world is not None else NO_WORLD
    scn = scenario if world is scenario.world else replace(scenario, world=world)
    return SimulationLog(scenario=scn, robots=logs, inter_robot=tuple(mutual))


def _step(t_s: float, dt: float, src: str) -> int:
    k = round(t_s / dt)
    if abs(k * dt - t_s) > 1e-6 * dt:
        raise DataError(f"{src}: time {t_s!r} s is not a multiple of the stream's dt_s {dt!r}")
    return k


__all__ = ["mission_log"]
