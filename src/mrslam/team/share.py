"""One process's share of a mission: what a networked node (:mod:`mrslam.net.nodes`) needs of
the mission it takes part in, whatever the source.

Every process of a networked team reads the same source and computes the same arrival schedule
from it; each runs only its own robot's estimator (seeded by the robot's id, so as it runs in
process). At an arrival the leader's process takes its :meth:`MissionShare.snapshot` and the
follower's process sends its :meth:`MissionShare.message`; the leader's desk
(:class:`~mrslam.team.rendezvous.MissionLeader`) receives the two whenever both are there, so the
networked global map is the in-process one.

Two shares implement it: :class:`SimShare` (the fixed-rate mission of a simulated scenario or a
CSV log, :mod:`mrslam.team.mission`) and :class:`~mrslam.team.event_mission.StreamShare` (the
variable-rate mission of a real-data source: MRCLAM, Victoria Park, the next dataset).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, Protocol

from pydantic import BaseModel

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.events import EventLog, Sighting
from mrslam.maps import LandmarkMap
from mrslam.merge import GlobalMap, MapMerger
from mrslam.sim.scenario import Scenario, SimulationLog
from mrslam.team.engine import Engine, MapArrival, StepRobot, arrival_schedule
from mrslam.team.leader import Leader
from mrslam.team.mission import (
    MissionResult,
    final_global_map,
    follower_message,
    leader_snapshot,
    mission_encounters,
    mission_result,
    mission_source,
    new_merger,
)
from mrslam.team.rendezvous import (
    FollowerMessage,
    LeaderAccount,
    LeaderSnapshot,
    MissionLeader,
    RendezvousRecord,
)

Fusion = Literal["kalman", "intersection"]


def networked_fusion(fusion: str | None, default: Fusion, field: str) -> Fusion:
    """How a networked leader builds its global map (it receives the followers' maps, not their
    graphs): ``fusion`` (the setting named ``field``), or unset, ``default``.

    Raises:
        InputError: ``joint``, which needs every robot's smoother in one process.
    """
    if fusion == "joint":
        raise InputError(f"{field} = 'joint' needs every robot's smoother in one process; a "
                         "networked leader receives the followers' maps only (use 'kalman' or "
                         "'intersection', or leave it unset)")
    return default if fusion is None else "kalman" if fusion == "kalman" else "intersection"


class MissionShare(Protocol):
    """A process's share of a mission (its robots' estimators; the whole arrival schedule).

    Attributes:
        leader_id: the mission's leader; robot_ids: every robot of the mission; running:
            the robots whose estimators this share runs.
        arrivals: every follower map the leader gets, in time order (the same in every process).
        start_s, tick_s: a node's clock: its first instant and its step [s].
        desk: the leader's side (used by the leader's process only).
        global_map: the final global map (None before :meth:`finish`).
        source: the data a real-data share reads (None for the simulated mission, whose
            settings say it all); with :attr:`config` it binds a leader's saved state.
    """

    leader_id: int
    robot_ids: tuple[int, ...]
    running: tuple[int, ...]
    source: str | None
    arrivals: list[MapArrival]
    start_s: float
    tick_s: float
    desk: MissionLeader

    @property
    def global_map(self) -> GlobalMap | None: ...
    @property
    def config(self) -> BaseModel: ...
    @property
    def end_s(self) -> float:
        """The last instant this share needs [s]."""
        ...
    @property
    def networked_fusion(self) -> Fusion:
        """How a networked leader builds the final global map (:func:`networked_fusion`)."""
        ...
    @property
    def rendezvous(self) -> list[RendezvousRecord]: ...
    @property
    def transforms(self) -> dict[int, FloatArray]: ...
    @property
    def leader(self) -> Leader: ...

    def engine(self, arrive: Callable[[MapArrival], None]) -> Engine:
        """The mission engine on this share's robots, with the arrivals that concern them."""
        ...

    def snapshot(self, a: MapArrival, k: int) -> LeaderSnapshot:
        """The leader's side of arrival ``a`` (the follower's ``k``-th, from 0)."""
        ...

    def message(self, a: MapArrival, k: int) -> FollowerMessage:
        """What the follower sends at arrival ``a`` (its ``k``-th)."""
        ...

    def pose(self, robot_id: int) -> tuple[FloatArray, FloatArray]:
        """A running robot's latest pose estimate and its covariance (own frame)."""
        ...

    def new_merger(self, leader_map: LandmarkMap) -> MapMerger:
        """An empty global map of the leader's merge settings on ``leader_map``."""
        ...

    def finish(self, fusion: Literal["kalman", "intersection", "joint"] | None = None
               ) -> GlobalMap:
        """The final global map (also set as :attr:`global_map`)."""
        ...


class SimShare(LeaderAccount):
    """The fixed-rate mission's share (:func:`mrslam.team.mission.run_mission`'s, for the robots
    ``running``): the source is ``events`` (a recorded stream), else ``sim`` (default: simulate
    the scenario). ``result`` is the mission's :class:`~mrslam.team.mission.MissionResult` on
    these robots (with the simulation's truth)."""

    def __init__(self, scenario: Scenario, running: tuple[int, ...],
                 sim: SimulationLog | None = None, events: EventLog | None = None):
        cfg = scenario.config
        self.scenario = scenario
        self.stream, self.sim = mission_source(scenario, sim, events)
        self.leader_id = cfg.team.leader_id
        self.robot_ids = tuple(sorted(self.sim.robots))
        self.running = tuple(running)
        self.tick_s = cfg.sim.dt_control_s
        self.start_s = 0.0
        self.source: str | None = None
        self.result: MissionResult = mission_result(scenario, self.sim, self.running)
        encounters = mission_encounters((e for e in self.stream if isinstance(e, Sighting)),
                                        self.leader_id, cfg.team.rendezvous_gap_s, self.tick_s)
        self.arrivals = arrival_schedule(encounters, {}, 0.0)
        self.desk = self.result.desk

    @property
    def config(self) -> BaseModel:
        return self.scenario.config

    def _mine(self) -> list[MapArrival]:
        return [a for a in self.arrivals
                if self.leader_id in self.running or a.follower_id in self.running]

    @property
    def end_s(self) -> float:
        """Its robots' routes' ends and the last arrival that concerns them (a robot that has
        finished its route stays where it is and can still meet the leader) [s]."""
        steps = [self.sim.robots[r].n_steps for r in self.running]
        steps += [round(a.time_s / self.tick_s) for a in self._mine()]
        return max(steps) * self.tick_s

    @property
    def networked_fusion(self) -> Fusion:
        """``team.global_map``, or unset, ``kalman``."""
        return networked_fusion(self.scenario.config.team.global_map, "kalman",
                                "team.global_map")

    @property
    def global_map(self) -> GlobalMap | None:
        return self.result.global_map

    def engine(self, arrive: Callable[[MapArrival], None]) -> Engine:
        robots = {r: StepRobot(self.result.runners[r]) for r in self.running}
        return Engine(self.stream, robots, self._mine(), arrive)

    def _step(self, a: MapArrival) -> int:
        return round(a.time_s / self.tick_s)

    def snapshot(self, a: MapArrival, k: int) -> LeaderSnapshot:
        assert a.encounter is not None  # (every fixed-rate arrival is a rendezvous)
        return leader_snapshot(self.result, a.encounter, self._step(a), k)

    def message(self, a: MapArrival, k: int) -> FollowerMessage:
        assert a.encounter is not None
        return follower_message(self.result, a.encounter, self._step(a), k)

    def pose(self, robot_id: int) -> tuple[FloatArray, FloatArray]:
        return self.result.filters[robot_id].pose_estimate()

    def new_merger(self, leader_map: LandmarkMap) -> MapMerger:
        return new_merger(self.result, leader_map)

    def finish(self, fusion: Literal["kalman", "intersection", "joint"] | None = None
               ) -> GlobalMap:
        return final_global_map(self.result, fusion)


__all__ = ["Fusion", "MissionShare", "SimShare", "networked_fusion"]
