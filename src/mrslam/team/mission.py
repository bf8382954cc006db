"""The leader/follower mission (paper sections III.B and VI) on a fixed-rate source.

Every robot runs FastSLAM 2.0 or the smoother in its own frame, all on one clock: the mission
engine (:func:`mrslam.team.engine.run_engine`) walks the source's event stream (the simulator's
or a CSV log's) with one :class:`~mrslam.team.engine.StepRobot` per robot. A rendezvous happens
when the leader and a follower come within range of each other's inter-robot sensor (after
having been apart for at least ``team.rendezvous_gap_s``: :func:`mission_encounters`). The
follower sends a :class:`FollowerMessage` (its map, its pose estimate with covariance, its
observation of the leader); the leader counts the overlap, selects the method (Fig. 3), aligns,
and rebuilds the global map from its own latest map and each follower's latest map under its
latest transform (:class:`mrslam.merge.MapMerger`), so repeated rendezvous never count evidence
twice.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mrslam.align import (
    AssociationConfig,
    OverlapConfig,
    RansacConfig,
    SelectionConfig,
)
from mrslam.align.verify import VerifyConfig
from mrslam.arrays import FloatArray
from mrslam.config import AlignmentConfig, MapCombineConfig, ScenarioConfig, TeamConfig
from mrslam.errors import InputError
from mrslam.events import EventLog, Sighting
from mrslam.geometry import compose
from mrslam.maps import LandmarkMap
from mrslam.merge import GlobalMap, MapMerger, MergeConfig
from mrslam.scoring.score import global_map_error as score_global_map
from mrslam.scoring.score import score
from mrslam.scoring.truth import SourceTruth
from mrslam.sim.events import simulation_events
from mrslam.sim.scenario import (
    InterRobotObservation,
    Scenario,
    SimulationLog,
    rng_for,
    simulate,
)
from mrslam.slam import (
    Estimator,
    RobotRunner,
    estimator_map,
    make_filter,
)
from mrslam.slam.smoother import joint_landmark_map, landmarks_until
from mrslam.team.engine import (
    Encounter,
    MapArrival,
    StepRobot,
    arrival_schedule,
    find_encounters,
    run_engine,
)
from mrslam.team.intake import mission_log
from mrslam.team.leader import Leader
from mrslam.team.rendezvous import (
    FollowerMessage,
    LeaderAccount,
    LeaderSnapshot,
    MissionLeader,
    Transport,
)
from mrslam.team.result import MissionRun, RobotTrack

log = logging.getLogger(__name__)



def selection_config(cfg: ScenarioConfig | TeamConfig) -> SelectionConfig:
    """The alignment settings of a scenario: its ``[team]`` thresholds, its ``signature`` and
    ``[alignment]`` (a bare ``[team]`` table takes their defaults)."""
    scenario = cfg if isinstance(cfg, ScenarioConfig) else None
    team = cfg.team if isinstance(cfg, ScenarioConfig) else cfg
    alignment = scenario.alignment if scenario is not None else AlignmentConfig()
    signature = scenario.signature if scenario is not None else "width_z"
    return SelectionConfig(
        overlap_threshold=team.overlap_threshold,
        strategy="fused" if team.strategy == "fused" else "paper",
        overlap=OverlapConfig(signature_threshold_m=team.overlap_signature_threshold_m,
                              components=signature),
        ransac=RansacConfig(signature_threshold_m=team.signature_threshold_m,
                            geometric_threshold=team.geometric_threshold,
                            geometric_constraint=team.geometric_constraint,
                            support_threshold_m=team.support_threshold_m,
                            candidates=team.candidates, refine=alignment.refine),
    )


def merge_config(team: TeamConfig, known_ids: bool = False) -> MergeConfig:
    """The merging settings of a ``[team]`` table; ``known_ids`` (known association) fuses
    same-id landmarks (gated: one that disagrees beyond the covariances is an outlier)."""
    return MergeConfig(
        association=AssociationConfig(gate=team.merge_gate,
                                      distance_threshold_m=team.merge_distance_m,
                                      signature_threshold_m=team.merge_signature_threshold_m),
        inflate_transform_uncertainty=team.inflate_transform_uncertainty,
        match_ids=known_ids,
    )


def make_leader(cfg: ScenarioConfig | TeamConfig, known_ids: bool,
                extra_ransac: Mapping[str, RansacConfig] | None = None) -> Leader:
    """The leader of a mission, whatever its source: the ``[team]`` (and a scenario's
    ``signature`` and ``[alignment]``) settings; ``known_ids`` under known association;
    ``extra_ransac``: further RANSAC settings recorded as alternatives, by name."""
    team = cfg.team if isinstance(cfg, ScenarioConfig) else cfg
    return Leader(selection_config(cfg), merge_config(team, known_ids), known_ids=known_ids,
                  verify=VerifyConfig(min_supports=team.min_supports,
                                      min_support_fraction=team.min_support_fraction),
                  strategy=team.strategy, low_overlap=team.low_overlap,
                  transform_covariance=team.transform_covariance,
                  extra_ransac=dict(extra_ransac or {}))


@dataclass(eq=False)
class MissionResult(LeaderAccount):
    """The whole mission: per-robot runs, every rendezvous and the final global map."""

    scenario: Scenario
    sim: SimulationLog
    leader_id: int
    runners: dict[int, RobotRunner]
    filters: dict[int, Estimator]
    #: the leader's side: its Leader, every rendezvous's record, the accepted transforms
    desk: MissionLeader
    global_map: GlobalMap | None = None
    wall_s: float = 0.0
    #: where the stream came from ("simulator" or a log folder)
    source: str = "simulator"

    @property
    def horizons(self) -> dict[int, int]:
        """Follower id -> its smoother's keyframe when its map in the global map was handed
        off (what a joint global map may use of its graph)."""
        return self.desk.horizons

    def true_ids(self, robot_id: int, local_ids: NDArray[np.int64]) -> NDArray[np.int64]:
        """The true landmark behind each of robot ``robot_id``'s landmark ids: the id itself
        under known association, else the landmark whose observation created it."""
        return self.truth().true_ids(robot_id, local_ids)

    def robot_map(self, robot_id: int) -> LandmarkMap:
        cfg = self.scenario.config
        return estimator_map(self.filters[robot_id], cfg.map, robot_id)

    def robot_pose(self, robot_id: int) -> tuple[FloatArray, FloatArray]:
        """The pose ``(3,)`` and covariance ``(3, 3)`` that belong to :meth:`robot_map`."""
        return self.filters[robot_id].handoff_pose(self.scenario.config.map)

    def global_map_error(self, gm: GlobalMap | None = None) -> dict[str, object]:
        """A global map (default: the final one) against the truth
        (:func:`mrslam.scoring.score.global_map_error`)."""
        return score_global_map(self.run(), self.truth(), gm)

    def estimated_path_in_leader_frame(self, robot_id: int) -> FloatArray | None:
        """A robot's estimated path moved into the leader's frame with its latest transform."""
        est = self.runners[robot_id].est_pose
        if robot_id == self.leader_id:
            return est
        T = self.transforms.get(robot_id)
        return None if T is None else compose(T, est)

    def true_path_in_leader_frame(self, robot_id: int) -> FloatArray:
        return compose(self.sim.T_true(self.leader_id, robot_id),
                       self.sim.robots[robot_id].true_pose_local)

    def truth(self) -> SourceTruth:
        """What the simulator knows, for scoring (:func:`simulation_truth`; the leader side's
        records are evaluated against the same)."""
        assert self.desk.truth is not None  # (mission_result gives it one)
        return self.desk.truth

    def run(self) -> MissionRun:
        """The mission's result (:class:`~mrslam.team.result.MissionRun`) as it stands."""
        cfg = self.scenario.config
        dt = cfg.sim.dt_control_s
        tracks = {}
        for rid, runner in self.runners.items():
            est = runner.est_pose[:runner.step_index + 1]
            tracks[rid] = RobotTrack(
                robot_id=rid, start_s=0.0,
                times_s=np.arange(est.shape[0], dtype=float) * self.sim.robots[rid].dt_s,
                est_pose=est,
                est_cov=None, odo_pose=None, map=self.robot_map(rid),
                n_scans=runner._scan_index,
                n_resamples=self.filters[rid].counters().get("resamples", 0),
                wall_s=runner.predict_time_s + runner.update_time_s)
        T_max = max(log_r.n_steps for log_r in self.sim.robots.values())
        gm = self.global_map
        if gm is None:  # before the mission's end: the leader's map alone
            lead = self.robot_map(self.leader_id)
            gm = new_merger(self, lead).update_leader(lead)
        return MissionRun(
            name=cfg.name, source=self.source, estimator=cfg.filter.estimator, seed=cfg.seed,
            strategy=cfg.team.strategy, settings=cfg.model_dump(mode="json"),
            leader_id=self.leader_id, robots=tracks, arrivals=list(self.rendezvous),
            global_map=gm, transforms=dict(self.transforms), t0_s=0.0,
            recorded_s=T_max * dt, wall_s=self.wall_s, truth=self.truth(),
            ids_are_labels=cfg.filter.association == "known")

    def metrics(self) -> dict[str, object]:
        """:func:`mrslam.scoring.score` of the mission against the simulator's truth."""
        return score(self.run(), self.truth())


def simulation_truth(sim: SimulationLog, association: str, source: str = "simulator"
                     ) -> SourceTruth:
    """What a fixed-rate source knows that the robots do not: the world, the robots' true poses
    and, under unknown association, which landmark each measurement was of (the simulator's
    whole truth; a recorded log's, from ``source``, as far as it has them)."""
    simulated = source == "simulator"
    kind = "simulation" if simulated else "log"
    robot_file = "the simulator" if simulated else "groundtruth.csv"
    landmark_file = "the simulator" if simulated else "landmarks_truth.csv"
    w = sim.scenario.world
    poses, starts, meas = {}, {}, {}
    for rid, log_r in sim.robots.items():
        if association != "known":
            meas[rid] = np.concatenate([sc.ids for sc in log_r.scans if len(sc.ids)]
                                       or [np.zeros(0, np.int64)]).astype(np.int64)
        if not np.all(np.isfinite(log_r.start_pose_world)):
            continue  # a recorded stream without this robot's true poses
        t = np.arange(log_r.true_pose_world.shape[0], dtype=float) * log_r.dt_s
        poses[rid] = np.column_stack([t, log_r.true_pose_world])
        starts[rid] = np.asarray(log_r.start_pose_world, dtype=float)
    return SourceTruth(path=Path(source), kind=kind, start_s=0.0,
                       landmark_ids=np.asarray(w.ids, dtype=np.int64),
                       landmark_xy=np.asarray(w.xy, dtype=float), landmark_std=None,
                       robots_with_truth=tuple(starts), robot_ids=tuple(sim.robots),
                       robot_truth_file=robot_file, landmark_truth_file=landmark_file,
                       poses_world=poses, start_poses_world=starts,
                       landmark_width=np.asarray(w.width, dtype=float), measurement_ids=meas)


def mission_encounters(sightings: Iterable[Sighting], leader_id: int, gap_s: float,
                       dt_s: float) -> list[Encounter]:
    """The rendezvous of a fixed-rate mission: mutual sightings (both robots measured each
    other at the same step) of the leader and a follower after they have not seen each other
    for ``gap_s`` (at least one step; :func:`mrslam.team.engine.find_encounters`)."""
    gap_steps = max(1, round(gap_s / dt_s))
    return find_encounters(sightings, leader_id, 0.0, (gap_steps + 0.5) * dt_s)


def encounter_observation(enc: Encounter, leader_id: int, step: int
                          ) -> InterRobotObservation:
    """An encounter of a fixed-rate mission as the mutual observation at its step."""
    return InterRobotObservation(step, leader_id, enc.follower_id,
                                 np.asarray(enc.z_leader_follower, dtype=float),
                                 np.asarray(enc.z_follower_leader, dtype=float))


def rendezvous_events(sim: SimulationLog, leader_id: int, gap_s: float
                      ) -> dict[int, list[tuple[int, InterRobotObservation]]]:
    """Rendezvous of the leader with each follower, by control step (:func:`mission_encounters`
    of the log's mutual observations). Returns ``step -> [(follower_id, observation)]``."""
    dt = sim.scenario.config.sim.dt_control_s
    sightings = [s for ob in sim.inter_robot for s in (
        Sighting(ob.step * dt, ob.robot_i, ob.robot_j, float(ob.z_ij[0]), float(ob.z_ij[1])),
        Sighting(ob.step * dt, ob.robot_j, ob.robot_i, float(ob.z_ji[0]), float(ob.z_ji[1])))]
    out: dict[int, list[tuple[int, InterRobotObservation]]] = {}
    for enc in mission_encounters(sightings, leader_id, gap_s, dt):
        step = round(enc.time_s / dt)
        ev = encounter_observation(enc, leader_id, step)
        out.setdefault(step, []).append((enc.follower_id, ev))
    return out


def run_mission(scenario: Scenario, sim: SimulationLog | None = None,
                progress: Callable[[int], None] | None = None,
                on_step: Callable[[MissionResult, int], None] | None = None,
                transport: Transport | None = None,
                events: EventLog | None = None) -> MissionResult:
    """Run a leader/follower mission on a source's event stream through the mission engine
    (:func:`mrslam.team.engine.run_engine`).

    The simulator and a recorded log are two sources of one stream
    (:mod:`mrslam.events`); the mission takes it in through :func:`mission_log` either way.

    Args:
        scenario: the resolved scenario (``[team]`` gives the leader and the thresholds).
        sim: a simulation of it, if already computed (default: simulate it).
        events: a recorded stream instead of the simulator
            (:func:`mrslam.io.csvlog.read_log`); the scenario gives the settings.
        progress: called with the number of control steps done since the last call.
        on_step: called after every control step (for animations and recordings).
        transport: what carries a follower's message to the leader (``transport(message,
            step)`` returns what the leader receives); None hands it over in process. The CLI
            passes :class:`mrslam.net.wire.WireRoundTrip` (encode, authenticate, validate,
            decode: the networked team's wire format, exact, so a check that changes nothing).
    """
    cfg = scenario.config
    stream, sim = mission_source(scenario, sim, events)
    leader = cfg.team.leader_id
    dt = cfg.sim.dt_control_s
    result = mission_result(scenario, sim, tuple(sim.robots), stream.source)
    encounters = mission_encounters((e for e in stream if isinstance(e, Sighting)), leader,
                                    cfg.team.rendezvous_gap_s, dt)
    T_max = max(log_r.n_steps for log_r in sim.robots.values())

    def arrive(a: MapArrival) -> None:
        _rendezvous(result, a, transport)

    def after(t: float) -> None:
        step = round(t / dt)
        if step < 1:
            return
        if on_step is not None:
            on_step(result, step)
        if progress is not None and step % 500 == 0:
            progress(500)

    t0 = time.perf_counter()
    run_engine(stream, {r: StepRobot(runner) for r, runner in result.runners.items()},
               arrival_schedule(encounters, {}, 0.0), arrive, after)
    if progress is not None:
        progress(T_max % 500)
    final_global_map(result)
    result.wall_s = time.perf_counter() - t0
    return result


def mission_source(scenario: Scenario, sim: SimulationLog | None = None,
                   events: EventLog | None = None) -> tuple[EventLog, SimulationLog]:
    """The mission's stream from its source, a recorded stream (``events``) else the
    simulator's (``sim``, simulated if None), and the intake's per-robot logs of it
    (:func:`mission_log`).

    Raises:
        InputError: both a simulation and a recorded stream, or a leader not in the scenario.
        DataError: the stream does not fit the scenario (:func:`mission_log`).
    """
    if events is not None and sim is not None:
        raise InputError("give a simulation or a recorded event stream, not both")
    if events is None:
        events = simulation_events(simulate(scenario) if sim is None else sim)
    out = mission_log(scenario, events)
    leader = scenario.config.team.leader_id
    if leader not in out.robots:
        raise InputError(f"team.leader_id: robot {leader} is not in the scenario")
    return events, out


def mission_result(scenario: Scenario, sim: SimulationLog, robot_ids: tuple[int, ...],
                   source: str = "simulator") -> MissionResult:
    """A mission that runs the filters of ``robot_ids`` (all robots in process; one robot in a
    networked node) on the intake's logs, each seeded per robot, so every process runs a
    robot's filter the same way; its leader side (:class:`~mrslam.team.rendezvous.MissionLeader`)
    evaluates each rendezvous's record against ``sim``'s truth (what ``source`` has of it)."""
    cfg = scenario.config
    filters = {rid: make_filter(cfg.filter, cfg.vehicle_for(scenario.robot(rid)),
                                cfg.sensor_for(scenario.robot(rid)),
                                rng_for(cfg.seed, "filter", rid), cfg.smoother)
               for rid in robot_ids}
    runners = {rid: RobotRunner(sim.robots[rid], filters[rid]) for rid in robot_ids}
    truth = simulation_truth(sim, cfg.filter.association, source)
    desk = MissionLeader(make_leader(cfg, _known(cfg)), cfg.team.leader_id,
                         cfg.inter_robot.sigma_range_m, cfg.inter_robot.sigma_bearing_rad,
                         truth=truth)
    return MissionResult(scenario=scenario, sim=sim, leader_id=cfg.team.leader_id,
                         runners=runners, filters=filters, desk=desk, source=source)


def new_merger(result: MissionResult, leader_map: LandmarkMap) -> MapMerger:
    """An empty global map of this mission's leader's merge settings on ``leader_map``."""
    return MapMerger(leader_map, result.leader.merge)


def final_global_map(result: MissionResult,
                     fusion: Literal["kalman", "intersection", "joint"] | None = None
                     ) -> GlobalMap:
    """The final global map (set as ``result.global_map``): the leader's final map with every
    follower's latest accepted contribution, fused as ``fusion`` (default: the config's
    :attr:`~mrslam.config.ScenarioConfig.map_fusion`) says
    (:meth:`~mrslam.team.rendezvous.MissionLeader.finish`; ``joint``: one factor graph of the
    leader's and every merged follower's smoother, :func:`joint_global_map`)."""
    cfg = result.scenario.config
    gm = result.desk.finish(
        result.robot_map(result.leader_id), fusion or cfg.map_fusion,
        lambda transforms, horizons: joint_global_map(result.filters, transforms,
                                                      result.leader_id, cfg.map, horizons))
    result.global_map = gm
    return gm


def joint_global_map(estimators: Mapping[int, Estimator], transforms: Mapping[int, FloatArray],
                     leader: int, combine: MapCombineConfig | None = None,
                     horizons: Mapping[int, int] | None = None) -> GlobalMap:
    """The global map from one graph of the leader's and every merged follower's smoother
    (:func:`~mrslam.slam.smoother.joint_landmark_map`, under the accepted transforms
    ``transforms``: follower id -> ``T_leader_follower``; a follower named in ``horizons`` with
    its graph up to that keyframe only); each landmark's sources are the merged robots whose
    evidence holds it (their handed-off map, ``combine``, when they have no horizon)."""
    combine = combine or MapCombineConfig()
    m = joint_landmark_map(estimators, dict(transforms), leader, horizons=horizons)
    horizons = horizons or {}
    held = {r: (set(estimators[r].handoff_map(combine, r).ids.tolist()) if r not in horizons
                else landmarks_until(estimators[r], horizons[r]))
            for r in (leader, *transforms)}
    sources = tuple({r: int(i) for r, ids in held.items() if int(i) in ids} for i in m.ids)
    renum = LandmarkMap(ids=np.arange(len(m), dtype=np.int64), means=m.means, covs=m.covs,
                        signatures=m.signatures, counts=m.counts, robot_id=leader,
                        meta=dict(m.meta), shape_covs=m.shape_covs)
    return GlobalMap(map=renum, sources=sources, leader_id=leader)




def leader_snapshot(result: MissionResult, enc: Encounter, step: int, rendezvous: int
                    ) -> LeaderSnapshot:
    """The leader's side of rendezvous ``rendezvous`` with ``enc.follower_id`` at ``step``."""
    pose, cov = result.robot_pose(result.leader_id)
    dt = result.scenario.config.sim.dt_control_s
    return LeaderSnapshot(enc.follower_id, rendezvous, step, step * dt,
                          result.robot_map(result.leader_id), pose, cov,
                          np.asarray(enc.z_leader_follower, dtype=float), enc)


def follower_message(result: MissionResult, enc: Encounter, step: int, rendezvous: int
                     ) -> FollowerMessage:
    """What follower ``enc.follower_id`` sends at this rendezvous (from its own filter)."""
    f = enc.follower_id
    pose, cov = result.robot_pose(f)
    return FollowerMessage(robot_id=f, time_s=step * result.scenario.config.sim.dt_control_s,
                           map=result.robot_map(f), pose=pose, pose_cov=cov,
                           z_other_self=np.asarray(enc.z_follower_leader, dtype=float),
                           rendezvous=rendezvous)


def _rendezvous(result: MissionResult, a: MapArrival, transport: Transport | None) -> None:
    """An in-process rendezvous: the leader's snapshot, the follower's message (through
    ``transport``), received by the leader."""
    assert a.encounter is not None
    step = round(a.time_s / result.scenario.config.sim.dt_control_s)
    f = a.follower_id
    k = result.desk.arrivals_of(f)
    snap = leader_snapshot(result, a.encounter, step, k)
    msg = follower_message(result, a.encounter, step, k)
    if transport is not None:
        msg = transport(msg, step)
    keyframe = getattr(result.filters[f], "keyframe_index", None)  # (a smoother's)
    result.desk.receive(snap, msg, keyframe)


def _known(cfg: ScenarioConfig) -> bool:
    return cfg.filter.association == "known"
