"""The simulator as a source: a simulated mission's event stream (:mod:`mrslam.events`)."""

from __future__ import annotations

from mrslam.events import Event, EventLog, Odometry, Scan, Sighting, TruePose, sorted_events
from mrslam.sim.scenario import SimulationLog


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


__all__ = ["simulation_events"]
