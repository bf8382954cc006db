"""Planning on a mission's global map (``mrslam plan``) and the planning experiment.

Plans are made on the merged map (the leader's frame) and judged in the true world: the driven
path's clearance to the true landmark discs, the true landmarks it hits, and its length against
the shortest collision-free path among the true landmarks.

Two modes:

- ``closed_loop`` (default): the robot drives in the true world with control noise, localises on
  the merged map with its range-bearing sensor and follows the plan
  (:func:`~mrslam.planning.closed_loop.drive_closed_loop`); ``Path.driven`` holds the true
  poses. For random pairs the true start is the map-frame start moved by the SE(2) fit of the
  map onto the truth (the robot starts localised on the map). The safe planner sizes the discs
  of the landmarks the robot has seen from their positions relative to the robot
  (:mod:`mrslam.planning.relative`).
- ``open_loop`` (the paper's reading): the plan is driven with the vehicle model in the map's
  frame and that path is judged against the truth as is.

The experiment judges arrival by the world (:data:`ARRIVAL`): a drive succeeds when its true
final position is within ``ARRIVAL_TOLERANCE_M`` of the true goal (the map goal moved by the
map-to-truth fit), whatever the robot's own stop rule said. Pairs come from the unbiased
``free`` sampler (:func:`free_pairs`: start and goal uniform in the true free space) or the
``clear`` one (:func:`random_pairs`: open space only); the crowded pairs (:func:`crowded`) get
their own summary, and so do the pairs whose goal lies beyond the map (:func:`goal_unmapped`:
farther than the sensor's range from every mapped landmark, where the robot arrives on its
odometry and the landmarks it maps on the way) and the others.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam.config import SensorConfig, VehicleConfig
from mrslam.errors import InputError, PlanningError
from mrslam.geometry import compose, inverse, transform_points
from mrslam.io.folders import MissionFolder, read_mission_folder
from mrslam.planning import (
    ClosedLoopConfig,
    DriveConfig,
    Path,
    Planner,
    UnreachableGoalError,
    available_planners,
    drive_closed_loop,
    evaluate_path,
    get_planner,
    id_association,
    true_shortest_path,
)
from mrslam.planning.base import map_clearance, max_deviation, polyline_length
from mrslam.scoring.metrics import umeyama_se2
from mrslam.sim.world import World

#: the registered planners (:func:`mrslam.planning.available_planners`), in registration order:
#: ``--planner all`` runs them in this order and the closed loop seeds each one's noise by its
#: place here
PLANNERS = available_planners()
MODES = ("closed_loop", "open_loop")
#: a goal farther than this outside the map's bounding box is refused, ``--allow-unmapped`` or
#: not [m]
GOAL_BOUND_M = 500.0
#: the mapped area: the bounding box of the map's landmarks and the robots' final poses grown by
#: this (or by the sensor's range, when larger) [m]; a goal outside it is refused unless
#: ``allow_unmapped``
MAPPED_MARGIN_M = 20.0
#: the samplers of start/goal pairs (:func:`free_pairs`, default, and :func:`random_pairs`)
SAMPLERS = ("free", "clear")
#: the experiment counts a drive as arrived when its TRUE final position is within this of the
#: true goal [m]
ARRIVAL_TOLERANCE_M = 1.5
#: a point is in a crowded area when at least ``CROWDED_COUNT`` true landmarks lie within
#: ``CROWDED_RADIUS_M`` of it; a pair is crowded when its start or its goal is
CROWDED_RADIUS_M = 10.0
CROWDED_COUNT = 5
#: the subsets of pairs a summary is over (:meth:`PlanningExperiment.summary`): every pair, the
#: crowded ones (:func:`crowded`), those whose goal lies within the map's reach and those whose
#: goal lies beyond it (:func:`goal_unmapped`)
PAIRS_OF = ("all", "crowded", "mapped_goal", "unmapped_goal")


def planners_for(vehicle: VehicleConfig, names: list[str], k_sigma: float = 3.0,
                 collision_probability: float = 0.01) -> dict[str, Planner]:
    """The named planners from the registry (:func:`mrslam.planning.get_planner`), driving the
    mission's vehicle, with the margin each uses: ``k_sigma`` or ``collision_probability``."""
    drive = DriveConfig(vehicle=vehicle)
    return {n: get_planner(n).configured(drive, k_sigma=k_sigma,
                                         collision_probability=collision_probability)
            for n in check_planners(names)}


def check_mode(mode: str) -> str:
    if mode not in MODES:
        raise InputError(f"--mode: unknown mode '{mode}'; use closed_loop or open_loop")
    return mode


def check_k_sigma(k_sigma: float) -> float:
    if not (math.isfinite(k_sigma) and 0.0 <= k_sigma <= 10.0):
        raise InputError(f"--k-sigma: must be a finite number in [0, 10], got {k_sigma}")
    return k_sigma


def check_collision_probability(p: float) -> float:
    if not (math.isfinite(p) and 0.0 < p < 0.5):
        raise InputError(f"--collision-probability: must be in (0, 0.5), got {p}")
    return p


def check_sampler(sampler: str) -> str:
    if sampler not in SAMPLERS:
        raise InputError(f"--sampler: unknown sampler '{sampler}'; use {' or '.join(SAMPLERS)}")
    return sampler


def mapped_margin_m(folder: MissionFolder) -> float:
    """How far beyond the map's landmarks and poses the mapped area reaches [m]."""
    rng = float(folder.config.get("sensor", {}).get("max_range_m", 0.0) or 0.0)
    return max(MAPPED_MARGIN_M, rng)


def check_goal(goal: tuple[float, float], folder: MissionFolder,
               allow_unmapped: bool = False) -> tuple[float, float]:
    """A finite goal within the mapped area (the bounding box of the map's landmarks and the
    robots' final poses grown by :func:`mapped_margin_m`), or with ``allow_unmapped`` within
    ``GOAL_BOUND_M`` of that box."""
    if len(goal) != 2 or not all(math.isfinite(g) for g in goal):
        raise InputError(f"--goal: coordinates must be two finite numbers, got {goal}")
    m = folder.global_map.map
    pts = np.vstack([m.means, np.asarray([p[:2] for p in folder.final_poses.values()]
                                         ).reshape(-1, 2)])
    margin = mapped_margin_m(folder)
    if not allow_unmapped:
        lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
        out_m = float(np.max(np.maximum(np.maximum(lo - goal, np.asarray(goal) - hi), 0.0)))
        if out_m > 0.0:
            raise InputError(
                f"--goal: ({goal[0]:g}, {goal[1]:g}) lies {out_m:.0f} m outside the mapped area "
                f"(x in [{lo[0]:.0f}, {hi[0]:.0f}], y in [{lo[1]:.0f}, {hi[1]:.0f}]: the map's "
                f"landmarks and the robots' poses grown by {margin:g} m); nothing is known of "
                "the obstacles there: pass --allow-unmapped to drive there anyway")
    lo, hi = pts.min(axis=0) - GOAL_BOUND_M, pts.max(axis=0) + GOAL_BOUND_M
    if not (lo[0] <= goal[0] <= hi[0] and lo[1] <= goal[1] <= hi[1]):
        raise InputError(f"--goal: ({goal[0]:g}, {goal[1]:g}) is more than {GOAL_BOUND_M:g} m "
                         f"outside the map (x in [{lo[0] + GOAL_BOUND_M:.0f}, "
                         f"{hi[0] - GOAL_BOUND_M:.0f}], y in [{lo[1] + GOAL_BOUND_M:.0f}, "
                         f"{hi[1] - GOAL_BOUND_M:.0f}])")
    return (float(goal[0]), float(goal[1]))


#: ``mrslam plan``'s exit codes: no path, drove but did not reach the goal
EXIT_NO_PATH = 2
EXIT_NOT_REACHED = 3


@dataclass(frozen=True, eq=False)
class PlanOutcome:
    planner: str
    path: Path | None
    error: str | None
    true_clearance_m: float = float("nan")
    true_collisions: int = 0
    wall_s: float = 0.0
    mode: str = "open_loop"
    estimated: NDArray[np.float64] | None = None
    replans: int = 0
    new_obstacles: int = 0
    error_kind: str | None = None

    def to_dict(self) -> dict[str, object]:
        if self.path is None:
            return {"planner": self.planner, "mode": self.mode, "reached": False,
                    "no_path": self.error_kind is not None, "error": self.error,
                    "error_kind": self.error_kind}
        p = self.path
        return {
            "planner": self.planner, "mode": self.mode, "reached": p.reached, "no_path": False,
            "length_m": p.length_m, "planned_length_m": p.planned_length_m,
            "map_clearance_m": p.clearance_m, "true_min_clearance_m": self.true_clearance_m,
            "true_collisions": self.true_collisions, "planning_time_s": p.planning_time_s,
            "wall_s": self.wall_s, "max_deviation_m": p.max_deviation_m,
            "replans": self.replans, "new_obstacles": self.new_obstacles, "reason": p.reason,
        }


@dataclass(frozen=True, eq=False)
class PlanReport:
    folder: MissionFolder
    robot_id: int
    start: NDArray[np.float64]
    goal: tuple[float, float]
    outcomes: dict[str, PlanOutcome]
    k_sigma: float
    robot_radius_m: float
    mode: str = "closed_loop"
    collision_probability: float = 0.01

    @property
    def no_path(self) -> bool:
        """Some planner answered that there is no path."""
        return any(o.path is None for o in self.outcomes.values())

    @property
    def exit_code(self) -> int:
        """``mrslam plan``'s exit code: 2 when some planner found no path, else 3 when some
        drove but did not reach the goal (by the robot's estimate: its own stop rule), else 0."""
        if self.no_path:
            return EXIT_NO_PATH
        if any(o.path is not None and not o.path.reached for o in self.outcomes.values()):
            return EXIT_NOT_REACHED
        return 0

    def to_dict(self) -> dict[str, object]:
        return {"frame": f"robot {self.folder.global_map.leader_id} (leader)",
                "mode": self.mode, "robot_id": self.robot_id, "start": self.start.tolist(),
                "goal": list(self.goal), "k_sigma": self.k_sigma,
                "collision_probability": self.collision_probability,
                "robot_radius_m": self.robot_radius_m,
                "planners": {k: v.to_dict() for k, v in self.outcomes.items()}}


def vehicle_of(folder: MissionFolder) -> VehicleConfig:
    return VehicleConfig.model_validate(folder.config.get("vehicle", {}))


def closed_loop_config(folder: MissionFolder) -> ClosedLoopConfig:
    cfg = folder.config
    sim = cfg.get("sim", {})
    return ClosedLoopConfig(
        drive=DriveConfig(vehicle=vehicle_of(folder)),
        sensor=SensorConfig.model_validate(cfg.get("sensor", {})),
        observe_every=int(sim.get("observe_every", 8)))


def known_association(folder: MissionFolder) -> dict[int, int] | None:
    """True landmark id -> global map row, when the mission used known association."""
    if folder.config.get("filter", {}).get("association", "known") != "known":
        return None
    return id_association(folder.global_map.sources)


def true_world(folder: MissionFolder) -> World:
    n = folder.true_xy.shape[0]
    return World(ids=np.arange(n, dtype=np.int64), xy=folder.true_xy, z=np.zeros(n),
                 width=folder.true_widths)


def T_truth_map(folder: MissionFolder) -> NDArray[np.float64]:
    """SE(2) fit of the map onto the true landmarks (true frame <- map frame)."""
    assoc = known_association(folder)
    m = folder.global_map.map
    if assoc:
        ids = np.asarray(sorted(assoc), dtype=np.int64)
        ids = ids[ids < folder.true_xy.shape[0]]
        rows = np.asarray([assoc[int(i)] for i in ids], dtype=np.int64)
        return umeyama_se2(m.means[rows], folder.true_xy[ids])
    from scipy.spatial import cKDTree

    _, j = cKDTree(folder.true_xy).query(m.means)
    return umeyama_se2(m.means, folder.true_xy[np.asarray(j, dtype=np.int64)])


def _run_planner(planner: Planner, name: str, folder: MissionFolder, start: NDArray[np.float64],
                 goal: tuple[float, float], radius: float, mode: str = "open_loop",
                 true_start: NDArray[np.float64] | None = None, seed: int = 0) -> PlanOutcome:
    t0 = time.perf_counter()
    if mode == "open_loop":
        try:
            path = planner.plan(folder.global_map.map, (float(start[0]), float(start[1]),
                                                        float(start[2])), goal)
        except UnreachableGoalError as exc:
            return PlanOutcome(name, None, str(exc), wall_s=time.perf_counter() - t0,
                               mode=mode, error_kind=exc.kind)
        except PlanningError as exc:
            return PlanOutcome(name, None, str(exc), wall_s=time.perf_counter() - t0, mode=mode)
        ev = evaluate_path(path, folder.true_xy, folder.true_widths, radius)
        return PlanOutcome(name, path, None, ev.min_clearance_m, ev.collisions,
                           time.perf_counter() - t0, mode=mode)
    ts = start if true_start is None else true_start
    rng = np.random.default_rng([seed, PLANNERS.index(name) if name in PLANNERS else 99])
    gm = folder.global_map.map
    try:
        res = drive_closed_loop(planner, gm, true_world(folder), ts, start, goal,
                                closed_loop_config(folder), rng, known_association(folder))
    except UnreachableGoalError as exc:
        return PlanOutcome(name, None, str(exc), wall_s=time.perf_counter() - t0, mode=mode,
                           error_kind=exc.kind)
    wp = res.waypoints if res.waypoints.shape[0] else np.asarray([start[:2], goal])
    path = Path(waypoints=wp, driven=res.true_poses, length_m=polyline_length(res.true_poses),
                planned_length_m=(res.planned_length_m if math.isfinite(res.planned_length_m)
                                  else polyline_length(res.est_poses)),
                clearance_m=map_clearance(res.est_poses, gm, radius), reached=res.reached,
                planning_time_s=res.planning_time_s,
                max_deviation_m=(res.tracking_deviation_m() if res.plans
                                 else max_deviation(res.est_poses, wp)), planner=name,
                reason=res.reason)
    ev = evaluate_path(path, folder.true_xy, folder.true_widths, radius)
    return PlanOutcome(name, path, None, ev.min_clearance_m, ev.collisions,
                       time.perf_counter() - t0, mode=mode, estimated=res.est_poses,
                       replans=res.replans, new_obstacles=res.new_obstacles)


def plan_on_result(result_dir: str | FsPath, goal: tuple[float, float], robot_id: int | None = None,
                   planners: list[str] | None = None, k_sigma: float = 3.0,
                   mode: str = "closed_loop", collision_probability: float = 0.01,
                   seed: int = 0, allow_unmapped: bool = False) -> PlanReport:
    """Plan robot ``robot_id``'s path (default: the leader) from its final pose to ``goal``.

    Closed loop, the robot starts from its true final pose, localising from its final estimate.
    A goal outside the mapped area (:func:`check_goal`) is refused unless ``allow_unmapped``.
    """
    check_mode(mode)
    check_k_sigma(k_sigma)
    check_collision_probability(collision_probability)
    folder = read_mission_folder(FsPath(result_dir))
    rid = folder.global_map.leader_id if robot_id is None else robot_id
    if rid not in folder.final_poses:
        raise InputError(f"--robot: robot {rid} has no pose in the leader's frame (it never met "
                         f"the leader); robots with one: {sorted(folder.final_poses)}")
    veh = vehicle_of(folder)
    names = planners or list(PLANNERS)
    configured = planners_for(veh, names, k_sigma, collision_probability)
    goal = check_goal(goal, folder, allow_unmapped)
    start = folder.final_poses[rid]
    true_start = (folder.true_final_poses or {}).get(rid)
    if mode == "closed_loop" and true_start is None:
        raise InputError(f"--mode closed_loop: robot {rid}'s true trajectory is missing in "
                         f"{result_dir}")
    outcomes = {n: _run_planner(p, n, folder, start, goal, veh.radius_m, mode, true_start, seed)
                for n, p in configured.items()}
    return PlanReport(folder, rid, start, goal, outcomes, k_sigma, veh.radius_m, mode,
                      collision_probability)


# ----------------------------------------------------------------- the planning experiment
def _free(p: NDArray[np.float64], centres: NDArray[np.float64], radii: NDArray[np.float64],
          margin: float) -> bool:
    return bool(np.all(np.hypot(*(centres - p).T) > radii + margin))


def random_pairs(folder: MissionFolder, n: int, rng: np.random.Generator,
                 min_distance_m: float = 30.0, margin_m: float = 2.0
                 ) -> list[tuple[NDArray[np.float64], tuple[float, float]]]:
    """The ``clear`` sampler: start poses and goals (map frame) in the map's bounding box, in
    free space of both the true world and the map's 3-sigma discs, each grown by ``margin_m``
    (biased to open space: it leaves out the crowded parts of the map)."""
    m = folder.global_map.map
    lo, hi = m.means.min(axis=0), m.means.max(axis=0)
    veh = vehicle_of(folder)
    true_r = folder.true_widths / 2 + veh.radius_m
    sd = np.sqrt(np.linalg.eigvalsh(m.covs)[:, -1])
    map_r = np.maximum(m.signatures[:, 0], 0) / 2 + veh.radius_m + 3.0 * sd
    pairs = _draw_pairs(n, rng, lo, hi, min_distance_m,
                        lambda p: _free(p, folder.true_xy, true_r, margin_m)
                        and _free(p, m.means, map_r, margin_m))
    return [(np.array([a[0], a[1], heading]), (float(b[0]), float(b[1])))
            for a, b, heading in pairs]


def _draw_pairs(n: int, rng: np.random.Generator, lo: NDArray[np.float64],
                hi: NDArray[np.float64], min_distance_m: float,
                free: Callable[[NDArray[np.float64]], bool]
                ) -> list[tuple[NDArray[np.float64], NDArray[np.float64], float]]:
    """Up to ``n`` (start, goal, heading from start to goal) drawn uniformly in the box
    ``[lo, hi]``, at least ``min_distance_m`` apart, both points ``free`` (100 n tries)."""
    out: list[tuple[NDArray[np.float64], NDArray[np.float64], float]] = []
    tries = 0
    while len(out) < n and tries < 100 * n:
        tries += 1
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        if np.hypot(*(a - b)) < min_distance_m or not (free(a) and free(b)):
            continue
        out.append((a, b, math.atan2(b[1] - a[1], b[0] - a[0])))
    return out


def free_space_pairs(world: World, robot_radius_m: float, n: int, rng: np.random.Generator,
                     min_distance_m: float = 30.0, margin_m: float = 0.0
                     ) -> list[tuple[NDArray[np.float64], tuple[float, float]]]:
    """Up to ``n`` start poses (heading from start to goal) and goals uniform in a world's free
    space: the bounding box of its landmarks, outside every body grown by the robot's radius
    and ``margin_m``, start and goal at least ``min_distance_m`` apart (world frame)."""
    xy = world.xy
    r = world.width / 2 + robot_radius_m
    return [(np.array([a[0], a[1], h]), (float(b[0]), float(b[1])))
            for a, b, h in _draw_pairs(n, rng, xy.min(axis=0), xy.max(axis=0), min_distance_m,
                                       lambda p: _free(p, xy, r, margin_m))]


def free_pairs(folder: MissionFolder, n: int, rng: np.random.Generator,
               min_distance_m: float = 30.0, margin_m: float = 0.0
               ) -> list[tuple[NDArray[np.float64], tuple[float, float]]]:
    """The ``free`` sampler (unbiased): :func:`free_space_pairs` of the TRUE world (start and
    goal uniform in the true free space, heading from start to goal), taken into the map's frame
    by the inverse of the map-to-truth fit (:func:`T_truth_map`): the experiment's true start
    and goal are the sampled points themselves."""
    T_map_truth = inverse(T_truth_map(folder))
    out: list[tuple[NDArray[np.float64], tuple[float, float]]] = []
    for start, goal in free_space_pairs(true_world(folder), vehicle_of(folder).radius_m, n, rng,
                                        min_distance_m, margin_m):
        g = compose(T_map_truth, np.array([goal[0], goal[1], 0.0]))
        out.append((np.asarray(compose(T_map_truth, start), dtype=float),
                    (float(g[0]), float(g[1]))))
    return out


def crowded(points: NDArray[np.float64], true_xy: NDArray[np.float64]) -> bool:
    """Whether any of ``points`` ``(K, 2)`` (true frame) lies in a crowded area: at least
    ``CROWDED_COUNT`` true landmarks within ``CROWDED_RADIUS_M``."""
    d = np.hypot(true_xy[None, :, 0] - points[:, None, 0], true_xy[None, :, 1] - points[:, None, 1])
    return bool(np.any((d < CROWDED_RADIUS_M).sum(axis=1) >= CROWDED_COUNT))


def goal_map_distance_m(folder: MissionFolder, goal: tuple[float, float]) -> float:
    """The distance from ``goal`` (map frame) to the nearest landmark of the global map [m]."""
    means = folder.global_map.map.means
    if not len(means):
        return float("inf")
    return float(np.min(np.hypot(means[:, 0] - goal[0], means[:, 1] - goal[1])))


def goal_unmapped(folder: MissionFolder, goal: tuple[float, float]) -> bool:
    """Whether ``goal`` lies beyond the map: farther than :func:`mapped_margin_m` (the sensor's
    range) from every mapped landmark, a place none of the map's landmarks can be seen from.
    The bounding box :func:`check_goal` accepts has such pockets (the true world's parts no
    robot mapped); a robot driving there leaves the map behind and arrives on its odometry and
    the landmarks it maps on the way."""
    return goal_map_distance_m(folder, goal) > mapped_margin_m(folder)


def check_planners(names: list[str] | tuple[str, ...] | None) -> tuple[str, ...]:
    """The planners to run (None: every registered one, :data:`PLANNERS`), checked."""
    if names is None:
        return PLANNERS
    out = tuple(dict.fromkeys(names))
    known = available_planners()
    bad = [n for n in out if n not in known]
    if bad or not out:
        raise InputError(f"--planner: unknown planner '{bad[0] if bad else ''}'; use "
                         f"{', '.join(known)} or all")
    return out


def fit_rms_m(folder: MissionFolder) -> float:
    """RMS residual [m] of the map-to-truth fit (:func:`T_truth_map`) over the landmarks it
    pairs: how well the merged map's pieces agree with the truth as one rigid frame."""
    T = T_truth_map(folder)
    m = folder.global_map.map
    moved = transform_points(T, m.means)
    assoc = known_association(folder)
    if assoc:
        pairs = [(r, i) for i, r in assoc.items() if i < folder.true_xy.shape[0]]
        rows = np.asarray([r for r, _ in pairs], dtype=np.int64)
        ids = np.asarray([i for _, i in pairs], dtype=np.int64)
        res = moved[rows] - folder.true_xy[ids]
    else:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(folder.true_xy).query(moved)
        return float(np.sqrt(np.mean(np.asarray(dist) ** 2)))
    return float(np.sqrt(np.mean(np.sum(res**2, axis=1))))


def _pair_task(args: tuple[str, int, NDArray[np.float64], tuple[float, float], float, str,
                            float, int, tuple[str, ...]]) -> dict[str, Any]:
    path, index, start, goal, k_sigma, mode, p_coll, seed, names = args
    folder = read_mission_folder(FsPath(path))
    veh = vehicle_of(folder)
    row: dict[str, Any] = {"folder": path, "pair": index, "start": start.tolist(),
                           "goal": list(goal)}
    # the true world is judged in the leader's true frame; closed loop the robot starts at the
    # true place of its map-frame start (the map fitted onto the truth), and its goal is the
    # true place of the map goal
    T = T_truth_map(folder)
    true_start = compose(T, start) if mode == "closed_loop" else start
    true_goal = compose(T, np.array([goal[0], goal[1], 0.0])) if mode == "closed_loop" else (
        np.array([goal[0], goal[1], 0.0]))
    row["true_start"] = [float(v) for v in true_start]
    row["true_goal"] = [float(true_goal[0]), float(true_goal[1])]
    row["crowded"] = crowded(np.stack([true_start[:2], true_goal[:2]]), folder.true_xy)
    row["goal_map_distance_m"] = goal_map_distance_m(folder, goal)
    row["goal_unmapped"] = goal_unmapped(folder, goal)
    try:
        best = true_shortest_path(folder.true_xy, folder.true_widths, veh.radius_m,
                                  (float(true_start[0]), float(true_start[1]),
                                   float(true_start[2])),
                                  (float(true_goal[0]), float(true_goal[1])))
        row["true_shortest_m"] = best.planned_length_m
    except PlanningError:
        row["true_shortest_m"] = float("nan")
    paths: dict[str, list[list[float]]] = {}
    for name, planner in planners_for(veh, list(names), k_sigma, p_coll).items():
        o = _run_planner(planner, name, folder, start, goal, veh.radius_m, mode, true_start,
                         seed * 100_003 + index)
        row[name] = d = o.to_dict()
        if o.path is not None:
            # judged by the world: the true final position against the true goal
            err = float(np.hypot(*(o.path.driven[-1, :2] - true_goal[:2])))
            d["true_goal_error_m"] = err
            d["arrived"] = err <= ARRIVAL_TOLERANCE_M
            drv = o.path.driven[:, :2]
            paths[name] = drv[:: max(1, drv.shape[0] // 200)].tolist()
        else:
            d["arrived"] = False
    row["_driven"] = paths
    return row


#: how ``reachable_pairs`` (the denominator of ``success_rate``) is judged, in planning.json
REACHABILITY = (
    "a pair is reachable when a collision-free path exists in the true world: the exact "
    "shortest path among the true landmark discs (radius true width / 2 + robot radius, no "
    "margin) from the true start to the true goal (closed loop: the map-frame start and goal "
    "moved by the SE(2) fit of the map onto the true landmarks; open loop: as given), found "
    "by the tangent planner; success_rate is over the reachable pairs, collision_rate and "
    "no_path_rate over all pairs")

#: how ``success_rate`` is judged, in planning.json
ARRIVAL = (
    f"a drive succeeds when its TRUE final position lies within {ARRIVAL_TOLERANCE_M:g} m of "
    "the true goal (the map goal moved by the map-to-truth fit, closed loop) and it hit no true "
    "landmark; the robot's own stop rule (its estimate within the goal tolerance of the map "
    "goal) is estimate_reached_rate; true_goal_error_m is the true final position's distance "
    "to the true goal")

#: what ``goal_unmapped`` means, in planning.json
UNMAPPED_GOAL = (
    "the goal lies farther than the sensor's range (at least 20 m) from every landmark of the "
    "global map: no mapped landmark can be seen from it, so the robot arrives there on its "
    "odometry and the landmarks it maps on the way (the true world's parts no robot mapped); "
    "'mapped_goal' are the others")

SUMMARY_KEYS = ("pairs", "reachable_pairs", "success_rate", "estimate_reached_rate",
                "collision_rate", "no_path_rate", "no_path_reachable_rate",
                "median_true_goal_error_m", "max_true_goal_error_m", "median_length_ratio",
                "min_true_clearance_m", "median_planning_time_s")


def summarise(rows: list[dict[str, Any]], name: str) -> dict[str, float]:
    """One planner's figures over ``rows`` (all numbers; ``nan`` where undefined):

    - ``pairs``; ``reachable_pairs``: pairs with a collision-free path in the true world;
    - ``success_rate``: arrived in the true world (:data:`ARRIVAL`) without a collision, over the
      reachable pairs; ``estimate_reached_rate``: the robot's own opinion, over the same;
    - ``collision_rate``: pairs whose driven path hit a true landmark, over all pairs;
    - ``no_path_rate``: pairs the planner answered "no path", over all pairs;
      ``no_path_reachable_rate``: the same over the reachable pairs;
    - ``median_true_goal_error_m``, ``max_true_goal_error_m``: the true final position's
      distance to the true goal, over the driven reachable pairs;
    - ``median_length_ratio``: driven length / true shortest, over the successes;
    - ``min_true_clearance_m``: the smallest true clearance of any driven path;
    - ``median_planning_time_s``: over the pairs that were planned.
    """
    rs = [r for r in rows if name in r]
    reach = [r for r in rs if np.isfinite(r["true_shortest_m"])]
    driven = [r for r in rs if "length_m" in r[name]]
    coll = [r for r in driven if r[name]["true_collisions"] > 0]
    ok = [r for r in reach if r[name].get("arrived") and "length_m" in r[name]
          and r[name]["true_collisions"] == 0]
    est_ok = [r for r in reach if r[name].get("reached")]
    nopath = [r for r in rs if r[name].get("no_path")]
    nopath_reach = [r for r in reach if r[name].get("no_path")]
    errs = [r[name]["true_goal_error_m"] for r in reach if "true_goal_error_m" in r[name]]
    rel = [r[name]["length_m"] / r["true_shortest_m"] for r in ok if r["true_shortest_m"] > 0]
    clear = [r[name]["true_min_clearance_m"] for r in driven]
    times = [r[name]["planning_time_s"] for r in driven]
    n, nr = max(len(rs), 1), max(len(reach), 1)
    return {
        "pairs": float(len(rs)),
        "reachable_pairs": float(len(reach)),
        "success_rate": len(ok) / nr,
        "estimate_reached_rate": len(est_ok) / nr,
        "collision_rate": len(coll) / n,
        "no_path_rate": len(nopath) / n,
        "no_path_reachable_rate": len(nopath_reach) / nr,
        "median_true_goal_error_m": float(np.median(errs)) if errs else float("nan"),
        "max_true_goal_error_m": float(np.max(errs)) if errs else float("nan"),
        "median_length_ratio": float(np.median(rel)) if rel else float("nan"),
        "min_true_clearance_m": float(np.min(clear)) if clear else float("nan"),
        "median_planning_time_s": float(np.median(times)) if times else float("nan"),
    }


@dataclass
class PlanningExperiment:
    rows: list[dict[str, Any]] = field(default_factory=list)
    mode: str = "closed_loop"
    sampler: str = "free"
    #: per mission folder: the RMS residual of the map-to-truth fit [m] (:func:`fit_rms_m`)
    fit_rms: dict[str, float] = field(default_factory=dict)
    #: the planners that drove each pair
    planners: tuple[str, ...] = PLANNERS

    def pairs_of(self, subset: str = "all") -> list[dict[str, Any]]:
        """The rows of one subset of :data:`PAIRS_OF`."""
        if subset not in PAIRS_OF:
            raise InputError(f"pairs_of: unknown subset '{subset}'; use {', '.join(PAIRS_OF)}")
        keep: dict[str, Callable[[dict[str, Any]], bool]] = {
            "all": lambda r: True, "crowded": lambda r: bool(r.get("crowded")),
            "mapped_goal": lambda r: not r.get("goal_unmapped"),
            "unmapped_goal": lambda r: bool(r.get("goal_unmapped"))}
        return [r for r in self.rows if keep[subset](r)]

    def summary(self, subset: str = "all") -> dict[str, dict[str, float]]:
        """Per planner, :func:`summarise` over the pairs of ``subset`` (:data:`PAIRS_OF`)."""
        rows = self.pairs_of(subset)
        return {name: summarise(rows, name) for name in self.planners}

    def json_rows(self) -> list[dict[str, Any]]:
        return [{k: v for k, v in r.items() if not k.startswith("_")} for r in self.rows]

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "sampler": self.sampler, "reachability": REACHABILITY,
                "arrival": ARRIVAL,
                "crowded": (f"start or goal with at least {CROWDED_COUNT} true landmarks within "
                            f"{CROWDED_RADIUS_M:g} m"),
                "unmapped_goal": UNMAPPED_GOAL, "planners": list(self.planners),
                "fit_rms_m": self.fit_rms, "summary": self.summary(),
                **{f"summary_{subset}": self.summary(subset) for subset in PAIRS_OF[1:]},
                "pairs": self.json_rows()}


def run_planning_experiment(folders: list[str | FsPath], pairs: int, seed: int = 0,
                            workers: int | None = None, k_sigma: float = 3.0,
                            mode: str = "closed_loop", collision_probability: float = 0.01,
                            sampler: str = "free",
                            progress: Callable[[int, int], None] | None = None,
                            planners: list[str] | tuple[str, ...] | None = None
                            ) -> PlanningExperiment:
    """Random start/goal pairs on each mission's global map (``sampler``: ``free``, unbiased,
    :func:`free_pairs`; ``clear``, :func:`random_pairs`), each of ``planners`` (None: every
    registered one), judged by truth. ``progress(done, total)`` is called once the pairs are
    drawn and after each pair."""
    names = check_planners(planners)
    check_mode(mode)
    check_k_sigma(k_sigma)
    check_collision_probability(collision_probability)
    check_sampler(sampler)
    rng = np.random.default_rng(seed)
    tasks = []
    fits: dict[str, float] = {}
    for f in folders:
        folder = read_mission_folder(FsPath(f))
        fits[str(f)] = fit_rms_m(folder)
        draw = free_pairs if sampler == "free" else random_pairs
        for i, (s, g) in enumerate(draw(folder, pairs, rng)):
            tasks.append((str(f), i, s, g, k_sigma, mode, collision_probability, seed, names))
    report = progress or (lambda done, total: None)
    report(0, len(tasks))
    rows = []
    if workers == 1:
        for t in tasks:
            rows.append(_pair_task(t))
            report(len(rows), len(tasks))
    else:
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as ex:
            for row in ex.map(_pair_task, tasks, chunksize=1):
                rows.append(row)
                report(len(rows), len(tasks))
    return PlanningExperiment(rows, mode, sampler, fits, names)
