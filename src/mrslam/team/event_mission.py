"""The variable-rate mission: every robot advanced at its own measurement instants on one
clock, whatever the source (an MRCLAM folder, a unicycle CSV log, the next dataset).

The mission engine (:func:`mrslam.team.engine.run_engine`, the one the fixed-rate mission of
:mod:`mrslam.team.mission` also uses) walks the source's event stream (:mod:`mrslam.events`) with
one :class:`~mrslam.team.engine.MotionRobot` per robot, each running its own estimator (the
smoother or FastSLAM 2.0, known association) in its own frame (its pose at its first odometry
sample is the origin); no truth reaches the estimators. Robot-to-robot measurements make the
encounters (:func:`~mrslam.team.engine.find_encounters`: the leader and a follower measured each
other within ``encounter_window_s``, after ``encounter_gap_s`` without); there, and every
``map_period_s``, the follower's map arrives at the leader (:class:`mrslam.team.leader.Leader`),
which aligns it with the Fig. 3 selector, checks and merges it; every method's transform (data
association, inter-robot, fused, and a geometry-only RANSAC that ignores the ids) is recorded.
The leader's side is :class:`~mrslam.team.rendezvous.MissionLeader`, as on every road; the
result is a :class:`~mrslam.team.result.MissionRun`; scoring it is
:func:`mrslam.scoring.score`'s, against the truth the source gave (:func:`run_stream` takes it
only to record each transform's error at its arrival).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np

from mrslam.align import RansacConfig
from mrslam.arrays import FloatArray
from mrslam.config import FilterConfig, MapCombineConfig, RealDataConfig, SmootherConfig
from mrslam.errors import InputError
from mrslam.events import EventLog, Scan, Sighting, TruePose, event_key
from mrslam.maps import LandmarkMap
from mrslam.merge import GlobalMap, MapMerger
from mrslam.motion import MotionModel, UnicycleModel
from mrslam.motion.ackermann import AckermannModel
from mrslam.scoring.truth import SourceTruth
from mrslam.sim.scenario import rng_for
from mrslam.slam import Estimator, EstimatorSpec, FilterNoise, estimator_map, make_estimator
from mrslam.team import engine
from mrslam.team.engine import Engine, MapArrival
from mrslam.team.mission import joint_global_map, make_leader
from mrslam.team.rendezvous import (
    FollowerMessage,
    LeaderAccount,
    LeaderSnapshot,
    MissionLeader,
)
from mrslam.team.result import MissionRun, track
from mrslam.team.share import Fusion, networked_fusion

#: geometry-only RANSAC (every landmark pair a candidate), recorded as an alternative
GEOMETRIC_RANSAC = RansacConfig(signature_threshold_m=1e6, candidates="within",
                                geometric_threshold=0.3, support_threshold_m=0.3)




def motion_models(cfg: RealDataConfig) -> dict[str, tuple[MotionModel, FloatArray]]:
    """The motion models a robot's odometry may come in, each with the covariance of one
    control sample: the unicycle (wheel odometry, MRCLAM; its sensor offset ``cfg.unicycle``)
    and the Ackermann car (``cfg.vehicle``, Victoria Park)."""
    v = cfg.vehicle
    car = AckermannModel(wheelbase_m=v.wheelbase_m, encoder_offset_m=v.encoder_offset_m,
                         laser_ahead_m=v.laser_ahead_m, laser_left_m=v.laser_left_m)
    u = cfg.unicycle
    wheels = UnicycleModel(sensor_ahead_m=u.sensor_ahead_m, sensor_left_m=u.sensor_left_m)
    return {"unicycle": (wheels, cfg.motion_cov),
            "ackermann": (car, cfg.ackermann_cov)}


def _estimator(cfg: RealDataConfig, rng: np.random.Generator) -> Estimator:
    """A robot's estimator (:func:`~mrslam.slam.make_estimator`) with the real-data noise and
    ``cfg.association``. The smoother's motion factors get the default variance floor of
    (1 mm)^2 / (1 mrad)^2: odometry at ~100 Hz with a scan at nearly every instant puts its
    keyframes millimetres apart. Unknown association also matches by signature (a tree's
    diameter, ``cfg.signature_cov``)."""
    unknown = cfg.association == "unknown"
    noise = FilterNoise(motion_cov=cfg.motion_cov, range_bearing_cov=cfg.range_bearing_cov,
                        wheelbase_m=1.0, signature_cov=cfg.signature_cov if unknown else None)
    flt = FilterConfig(estimator=cfg.estimator, particles=cfg.particles,
                       association=cfg.association, weighting=cfg.weighting,
                       known_gate_probability=cfg.known_gate_probability,
                       loop_closure_radius_m=cfg.loop_closure_radius_m,
                       drop_misses=cfg.drop_misses, view_range_m=cfg.view_range_m,
                       view_half_angle_deg=cfg.view_half_angle_deg)
    return make_estimator(EstimatorSpec(filter=flt, smoother=SmootherConfig(
        robust=cfg.robust, marginal_refresh_scans=cfg.marginal_refresh_scans),
                                        noise=noise, rng=rng))




def select_events(stream: EventLog, robots: tuple[int, ...], until_s: float | None
                  ) -> EventLog:
    """The events of ``robots`` (sightings: by them) up to ``until_s`` seconds after the
    earliest of their time origins (the true poses are kept whole); each robot keeps its
    time origin.

    Raises:
        InputError: a robot the stream does not have.
    """
    missing = [r for r in robots if r not in stream.robot_ids]
    if missing:
        raise InputError(f"robot(s) {missing} not in {stream.source} (has "
                         f"{list(stream.robot_ids)})")
    starts = stream.starts()
    keep = set(robots)
    t_end = math.inf if until_s is None else min(starts[r] for r in keep) + until_s

    events = tuple(e for e in stream if event_key(e)[2] in keep
                   and (isinstance(e, TruePose) or e.t_s <= t_end))
    return replace(stream, robot_ids=tuple(sorted(keep)), events=events,
                   start_s={r: starts[r] for r in keep})




def instants(stream: EventLog) -> int:
    """The number of measurement instants (distinct robot and time of a scan or a sighting by
    it): the unit of ``progress``."""
    return len({(e.observer_id if isinstance(e, Sighting) else e.robot_id, e.t_s)
                for e in stream if isinstance(e, Scan | Sighting)})


def _spans(stream: EventLog) -> dict[int, tuple[float, float]]:
    """Each robot's time origin and last odometry or measurement time [s]."""
    starts = stream.starts()
    end: dict[int, float] = {}
    for e in stream:
        if isinstance(e, TruePose):
            continue
        r = e.observer_id if isinstance(e, Sighting) else e.robot_id
        end[r] = max(end.get(r, -math.inf), e.t_s)
    return {r: (starts[r], end.get(r, starts[r])) for r in stream.robot_ids}




class StreamShare(LeaderAccount):
    """One process's share of a variable-rate mission: the estimators of ``running`` (every
    robot in process, one in a networked node) on the stream, the mission's whole arrival
    schedule (:func:`~mrslam.team.engine.arrival_schedule`: every process computes the same one
    from the stream) and the leader's side (:class:`~mrslam.team.rendezvous.MissionLeader`).
    A process builds the leader's snapshot (:meth:`snapshot`) or the follower's message
    (:meth:`message`) of an arrival from its own robot; in process both go to the desk at once
    (:meth:`arrive`). Each robot's estimator is seeded by its id, so every process runs it the
    same way.

    Raises:
        InputError: a robot in ``running`` that the stream does not have.
    """

    def __init__(self, stream: EventLog, source: SourceTruth, cfg: RealDataConfig,
                 running: tuple[int, ...] | None = None):
        self.stream, self.truth, self.cfg = stream, source, cfg
        self.source: str | None = stream.source
        self.leader_id = cfg.leader_id
        self.robot_ids = tuple(stream.robot_ids)
        running = self.robot_ids if running is None else tuple(running)
        unknown = sorted(set(running) - set(self.robot_ids))
        if unknown:
            raise InputError(f"robot(s) {unknown} not in {stream.source} (has "
                             f"{list(self.robot_ids)})")
        starts = stream.starts()
        models = motion_models(cfg)
        self.robots = {r: engine.MotionRobot(_estimator(cfg, rng_for(cfg.seed, "mrclam", r)),
                                             starts[r], models, cfg.landmark_interval_s)
                       for r in running}
        self.running = tuple(running)
        encounters = engine.find_encounters((e for e in stream if isinstance(e, Sighting)),
                                            self.leader_id, cfg.encounter_window_s,
                                            cfg.encounter_gap_s)
        self.spans = _spans(stream)
        self.arrivals = engine.arrival_schedule(
            encounters, {r: sp for r, sp in self.spans.items() if r != self.leader_id},
            cfg.map_period_s)
        team = cfg.team_for(signatures=any(isinstance(e, Scan) and bool(np.any(e.signatures))
                                           for e in stream))
        self.desk = MissionLeader(make_leader(team, known_ids=cfg.association == "known",
                                              extra_ransac={"data_association_geometric":
                                                            GEOMETRIC_RANSAC}),
                                  self.leader_id, cfg.robot_sigma_range_m,
                                  cfg.robot_sigma_bearing_rad, truth=source)
        self.combine = MapCombineConfig(method=cfg.map_method)
        self.global_map: GlobalMap | None = None
        self._maps: dict[int, LandmarkMap] = {}
        #: the clock of a networked node: its first instant and its step [s]
        self.start_s = min(starts[r] for r in self.robot_ids)
        self.tick_s = 0.05

    @property
    def end_s(self) -> float:
        """The last instant this share needs: its robots' last measurements and the last
        arrival that concerns them [s]."""
        mine = [a.time_s for a in self.arrivals
                if self.leader_id in self.robots or a.follower_id in self.robots]
        return max([*(self.spans[r][1] for r in self.robots), *mine])

    def engine(self, arrive: Callable[[MapArrival], None],
               after: Callable[[float], None] | None = None) -> Engine:
        """The mission engine on this share's robots, with the arrivals that concern them."""
        mine = [a for a in self.arrivals
                if self.leader_id in self.robots or a.follower_id in self.robots]
        return Engine(self.stream, self.robots, mine, arrive, after)

    def _times(self, a: MapArrival) -> tuple[float, float]:
        e = a.encounter
        return (a.time_s, a.time_s) if e is None else (e.t_leader_s, e.t_follower_s)

    def snapshot(self, a: MapArrival, k: int) -> LeaderSnapshot:
        """The leader's side of arrival ``a`` (the follower's ``k``-th): its map now, its pose
        and its measurement of the follower at the encounter (its pose now without one)."""
        lead = self.robots[self.leader_id]
        pose, cov = lead.pose_at(self._times(a)[0])
        e = a.encounter
        return LeaderSnapshot(a.follower_id, k, None, a.time_s,
                              estimator_map(lead.slam, self.combine, self.leader_id), pose, cov,
                              None if e is None else np.asarray(e.z_leader_follower), e)

    def message(self, a: MapArrival, k: int) -> FollowerMessage:
        """What follower ``a.follower_id`` sends at arrival ``a`` (its ``k``-th)."""
        f = a.follower_id
        rb = self.robots[f]
        pose, cov = rb.pose_at(self._times(a)[1])
        e = a.encounter
        return FollowerMessage(f, a.time_s, estimator_map(rb.slam, self.combine, f), pose, cov,
                               None if e is None else np.asarray(e.z_follower_leader), k)

    def arrive(self, a: MapArrival) -> None:
        """In process: follower ``a.follower_id``'s map arrives at the leader."""
        k = self.desk.arrivals_of(a.follower_id)
        self.desk.receive(self.snapshot(a, k), self.message(a, k))

    def pose(self, robot_id: int) -> tuple[FloatArray, FloatArray]:
        """A robot's latest pose estimate and covariance (its own frame)."""
        return self.robots[robot_id].slam.pose_estimate()

    def new_merger(self, leader_map: LandmarkMap) -> MapMerger:
        """An empty global map of the leader's merge settings on ``leader_map``."""
        return MapMerger(leader_map, self.desk.leader.merge)

    @property
    def config(self) -> RealDataConfig:
        return self.cfg

    @property
    def networked_fusion(self) -> Fusion:
        """``global_map``, or unset, ``intersection`` (the default without the joint graph)."""
        return networked_fusion(self.cfg.global_map, "intersection", "global_map")

    def finish(self, fusion: Literal["kalman", "intersection", "joint"] | None = None
               ) -> GlobalMap:
        """The final global map (set as :attr:`global_map`): the leader's final map with every
        follower's latest accepted contribution, fused as ``fusion`` says (default
        ``cfg.map_fusion``; ``joint`` needs every robot's smoother in this share)."""
        # every robot's final map before the global map (a smoother's map is read from its
        # graph: the order is the in-process mission's, so the figures are bit-identical)
        self._maps = {r: estimator_map(rb.slam, self.combine, r) for r, rb in self.robots.items()}
        slams = {r: rb.slam for r, rb in self.robots.items()}
        self.global_map = self.desk.finish(
            self._maps[self.leader_id], fusion or self.cfg.map_fusion,
            lambda transforms, _: joint_global_map(slams, transforms, self.leader_id))
        return self.global_map

    def run(self, wall_s: float) -> MissionRun:
        """The result of this share's robots (after :meth:`finish`)."""
        assert self.global_map is not None, "finish() first"
        cfg, starts = self.cfg, self.stream.starts()
        maps = self._maps
        tracks = {r: track(r, starts[r], [starts[r], *rb.times], rb.est, rb.cov, rb.odo,
                           maps[r], rb.n_scans, rb.slam.counters().get("resamples", 0),
                           rb.wall_s)
                  for r, rb in self.robots.items()}
        recorded = max(end for _, end in self.spans.values()) - self.truth.start_s
        return MissionRun(name=Path(self.stream.source).name, source=self.stream.source,
                          estimator=cfg.estimator, seed=cfg.seed, strategy=cfg.strategy,
                          settings=cfg.to_dict(), leader_id=self.leader_id,
                          robots=tracks, arrivals=list(self.desk.records),
                          global_map=self.global_map, transforms=dict(self.desk.transforms),
                          t0_s=self.truth.start_s, recorded_s=recorded, wall_s=wall_s,
                          truth=self.truth, ids_are_labels=cfg.association == "known")


def run_stream(stream: EventLog, source: SourceTruth, cfg: RealDataConfig,
               progress: Callable[[int], None] | None = None,
               t_wall: float | None = None) -> MissionRun:
    """The run proper: :func:`mrslam.team.engine.run_engine` advances every robot
    (:class:`~mrslam.team.engine.MotionRobot`) at its measurement instants on one clock and
    brings each follower map to the leader right after the later of an encounter's two
    measurements, and every ``cfg.map_period_s`` (:class:`StreamShare` with every robot).
    ``t_wall``: when the run began (for its wall time; default now)."""
    if t_wall is None:
        t_wall = time.perf_counter()
    share = StreamShare(stream, source, cfg)
    robots = share.robots
    reported = [0, 0]

    def after(t: float) -> None:
        reported[1] += 1
        if progress is not None and reported[1] % 256 == 0:
            done = sum(len(rb.times) for rb in robots.values())
            progress(done - reported[0])
            reported[0] = done

    engine.run_engine(stream, robots, share.arrivals, share.arrive, after)
    if progress is not None:
        progress(sum(len(rb.times) for rb in robots.values()) - reported[0])
    share.finish()
    return share.run(time.perf_counter() - t_wall)


__all__ = ["GEOMETRIC_RANSAC", "StreamShare", "instants", "run_stream", "select_events"]
