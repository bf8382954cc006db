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

import numpy as np

from mrslam.align import RansacConfig
from mrslam.arrays import FloatArray
from mrslam.config import FilterConfig, MapCombineConfig, RealDataConfig, SmootherConfig
from mrslam.errors import InputError
from mrslam.events import EventLog, Scan, Sighting, TruePose, event_key
from mrslam.motion import MotionModel, UnicycleModel
from mrslam.motion.ackermann import AckermannModel
from mrslam.scoring.truth import SourceTruth
from mrslam.sim.scenario import rng_for
from mrslam.slam import Estimator, EstimatorSpec, FilterNoise, estimator_map, make_estimator
from mrslam.team import engine
from mrslam.team.mission import joint_global_map, make_leader
from mrslam.team.rendezvous import FollowerMessage, LeaderSnapshot, MissionLeader
from mrslam.team.result import MissionRun, track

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
    return make_estimator(EstimatorSpec(filter=flt, smoother=SmootherConfig(robust=cfg.robust),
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




def run_stream(stream: EventLog, source: SourceTruth, cfg: RealDataConfig,
               progress: Callable[[int], None] | None = None,
               t_wall: float | None = None) -> MissionRun:
    """The run proper: :func:`mrslam.team.engine.run_engine` advances every robot
    (:class:`~mrslam.team.engine.MotionRobot`) at its measurement instants on one clock and
    brings each follower map to the leader right after the later of an encounter's two
    measurements, and every ``cfg.map_period_s``. ``t_wall``: when the run began (for its
    wall time; default now)."""
    if t_wall is None:
        t_wall = time.perf_counter()
    starts = stream.starts()
    models = motion_models(cfg)
    robots = {r: engine.MotionRobot(_estimator(cfg, rng_for(cfg.seed, "mrclam", r)),
                                    starts[r], models, cfg.landmark_interval_s)
              for r in stream.robot_ids}
    leader = cfg.leader_id
    encounters = engine.find_encounters((e for e in stream if isinstance(e, Sighting)),
                                        leader, cfg.encounter_window_s, cfg.encounter_gap_s)
    all_spans = _spans(stream)
    spans = {r: sp for r, sp in all_spans.items() if r != leader}
    arrivals = engine.arrival_schedule(encounters, spans, cfg.map_period_s)
    team = cfg.team_for(signatures=any(isinstance(e, Scan) and bool(np.any(e.signatures))
                                       for e in stream))
    desk = MissionLeader(make_leader(team, known_ids=cfg.association == "known",
                                     extra_ransac={"data_association_geometric":
                                                   GEOMETRIC_RANSAC}),
                         leader, cfg.robot_sigma_range_m, cfg.robot_sigma_bearing_rad,
                         truth=source)
    reported = [0, 0]

    def after(t: float) -> None:
        reported[1] += 1
        if progress is not None and reported[1] % 256 == 0:
            done = sum(len(rb.times) for rb in robots.values())
            progress(done - reported[0])
            reported[0] = done

    engine.run_engine(stream, robots, arrivals, lambda a: _arrival(a, robots, cfg, desk), after)
    if progress is not None:
        progress(sum(len(rb.times) for rb in robots.values()) - reported[0])
    maps = {r: estimator_map(rb.slam, MapCombineConfig(method=cfg.map_method), r)
            for r, rb in robots.items()}
    slams = {r: rb.slam for r, rb in robots.items()}
    gm = desk.finish(maps[leader], cfg.map_fusion,
                     lambda transforms, _: joint_global_map(slams, transforms, leader))
    wall = time.perf_counter() - t_wall
    tracks = {r: track(r, starts[r], [starts[r], *rb.times], rb.est, rb.cov, rb.odo, maps[r],
                       rb.n_scans, rb.slam.counters().get("resamples", 0), rb.wall_s)
              for r, rb in robots.items()}
    recorded = max(end for _, end in all_spans.values()) - source.start_s
    return MissionRun(name=Path(stream.source).name, source=stream.source,
                      estimator=cfg.estimator, seed=cfg.seed, strategy=cfg.strategy,
                      settings=cfg.to_dict(), leader_id=leader,
                      robots=tracks, arrivals=list(desk.records), global_map=gm,
                      transforms=dict(desk.transforms),
                      t0_s=source.start_s, recorded_s=recorded, wall_s=wall, truth=source,
                      ids_are_labels=cfg.association == "known")


def _arrival(a: engine.MapArrival, robots: dict[int, engine.MotionRobot], cfg: RealDataConfig,
             desk: MissionLeader) -> None:
    """Follower ``a.follower_id``'s map arrives at the leader: at encounter ``a.encounter``
    (with both robots' poses at their measurements and the mutual measurements) or
    periodically (their poses now, no measurement)."""
    t, f, e, leader = a.time_s, a.follower_id, a.encounter, cfg.leader_id
    t_l, t_f = (t, t) if e is None else (e.t_leader_s, e.t_follower_s)
    combine = MapCombineConfig(method=cfg.map_method)
    k = desk.arrivals_of(f)
    pose_l, cov_l = robots[leader].pose_at(t_l)
    pose_f, cov_f = robots[f].pose_at(t_f)
    snap = LeaderSnapshot(f, k, None, t, estimator_map(robots[leader].slam, combine, leader),
                          pose_l, cov_l, None if e is None else np.asarray(e.z_leader_follower),
                          e)
    msg = FollowerMessage(f, t, estimator_map(robots[f].slam, combine, f), pose_f, cov_f,
                          None if e is None else np.asarray(e.z_follower_leader), k)
    desk.receive(snap, msg)


__all__ = ["GEOMETRIC_RANSAC", "instants", "run_stream", "select_events"]
