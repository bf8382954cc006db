"""Planning on a mission's global map (``mrslam plan``) and the planning experiment.

Plans are made on the merged map (the leader's frame) and judged in the true world: the driven
path's clearance to the true landmark discs, the true landmarks it hits, and its length against
the shortest collision-free path among the true landmarks.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam.config import VehicleConfig
from mrslam.errors import InputError, PlanningError
from mrslam.io.folders import MissionFolder, read_mission_folder
from mrslam.planning import (
    DriveConfig,
    PaperConfig,
    PaperPlanner,
    Path,
    Planner,
    TangentConfig,
    TangentPlanner,
    evaluate_path,
    true_shortest_path,
)

PLANNERS = ("paper", "tangent")


def planners_for(vehicle: VehicleConfig, names: list[str], k_sigma: float = 3.0
                 ) -> dict[str, Planner]:
    """The named planners, driving the mission's vehicle."""
    drive = DriveConfig(vehicle=vehicle)
    out: dict[str, Planner] = {}
    for n in names:
        if n == "paper":
            out[n] = PaperPlanner(PaperConfig(drive=drive))
        elif n == "tangent":
            out[n] = TangentPlanner(TangentConfig(drive=drive, k_sigma=k_sigma))
        else:
            raise InputError(f"--planner: unknown planner '{n}'; use paper, tangent or all")
    return out


@dataclass(frozen=True, eq=False)
class PlanOutcome:
    planner: str
    path: Path | None
    error: str | None
    true_clearance_m: float = float("nan")
    true_collisions: int = 0
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, object]:
        if self.path is None:
            return {"planner": self.planner, "reached": False, "error": self.error}
        p = self.path
        return {
            "planner": self.planner, "reached": p.reached, "length_m": p.length_m,
            "planned_length_m": p.planned_length_m, "map_clearance_m": p.clearance_m,
            "true_min_clearance_m": self.true_clearance_m,
            "true_collisions": self.true_collisions, "planning_time_s": p.planning_time_s,
            "wall_s": self.wall_s, "max_deviation_m": p.max_deviation_m, "reason": p.reason,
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

    def to_dict(self) -> dict[str, object]:
        return {"frame": f"robot {self.folder.global_map.leader_id} (leader)",
                "robot_id": self.robot_id, "start": self.start.tolist(), "goal": list(self.goal),
                "k_sigma": self.k_sigma, "robot_radius_m": self.robot_radius_m,
                "planners": {k: v.to_dict() for k, v in self.outcomes.items()}}


def vehicle_of(folder: MissionFolder) -> VehicleConfig:
    return VehicleConfig.model_validate(folder.config.get("vehicle", {}))


def _run_planner(planner: Planner, name: str, folder: MissionFolder, start: NDArray[np.float64],
                 goal: tuple[float, float], radius: float) -> PlanOutcome:
    t0 = time.perf_counter()
    try:
        path = planner.plan(folder.global_map.map, (float(start[0]), float(start[1]),
                                                    float(start[2])), goal)
    except PlanningError as exc:
        return PlanOutcome(name, None, str(exc), wall_s=time.perf_counter() - t0)
    ev = evaluate_path(path, folder.true_xy, folder.true_widths, radius)
    return PlanOutcome(name, path, None, ev.min_clearance_m, ev.collisions,
                       time.perf_counter() - t0)


def plan_on_result(result_dir: str | FsPath, goal: tuple[float, float], robot_id: int | None = None,
                   planners: list[str] | None = None, k_sigma: float = 3.0) -> PlanReport:
    """Plan robot ``robot_id``'s path (default: the leader) from its final pose to ``goal``."""
    folder = read_mission_folder(FsPath(result_dir))
    rid = folder.global_map.leader_id if robot_id is None else robot_id
    if rid not in folder.final_poses:
        raise InputError(f"--robot: robot {rid} has no pose in the leader's frame (it never met "
                         f"the leader); robots with one: {sorted(folder.final_poses)}")
    if not all(math.isfinite(g) for g in goal):
        raise InputError("--goal: coordinates must be finite numbers")
    veh = vehicle_of(folder)
    names = planners or list(PLANNERS)
    start = folder.final_poses[rid]
    outcomes = {n: _run_planner(p, n, folder, start, goal, veh.radius_m)
                for n, p in planners_for(veh, names, k_sigma).items()}
    return PlanReport(folder, rid, start, goal, outcomes, k_sigma, veh.radius_m)


# ----------------------------------------------------------------- the planning experiment
def _free(p: NDArray[np.float64], centres: NDArray[np.float64], radii: NDArray[np.float64],
          margin: float) -> bool:
    return bool(np.all(np.hypot(*(centres - p).T) > radii + margin))


def random_pairs(folder: MissionFolder, n: int, rng: np.random.Generator,
                 min_distance_m: float = 30.0, margin_m: float = 2.0
                 ) -> list[tuple[NDArray[np.float64], tuple[float, float]]]:
    """Start poses and goals in free space of both the true world and the map's inflated discs."""
    m = folder.global_map.map
    lo, hi = m.means.min(axis=0), m.means.max(axis=0)
    veh = vehicle_of(folder)
    true_r = folder.true_widths / 2 + veh.radius_m
    sd = np.sqrt(np.linalg.eigvalsh(m.covs)[:, -1])
    map_r = np.maximum(m.signatures[:, 0], 0) / 2 + veh.radius_m + 3.0 * sd
    out: list[tuple[NDArray[np.float64], tuple[float, float]]] = []
    tries = 0
    while len(out) < n and tries < 100 * n:
        tries += 1
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        if np.hypot(*(a - b)) < min_distance_m:
            continue
        if not all(_free(p, folder.true_xy, true_r, margin_m) and _free(p, m.means, map_r, margin_m)
                   for p in (a, b)):
            continue
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        out.append((np.array([a[0], a[1], heading]), (float(b[0]), float(b[1]))))
    return out


def _pair_task(args: tuple[str, int, NDArray[np.float64], tuple[float, float], float]
               ) -> dict[str, Any]:
    path, index, start, goal, k_sigma = args
    folder = read_mission_folder(FsPath(path))
    veh = vehicle_of(folder)
    row: dict[str, Any] = {"folder": path, "pair": index}
    try:
        best = true_shortest_path(folder.true_xy, folder.true_widths, veh.radius_m,
                                  (float(start[0]), float(start[1]), float(start[2])), goal)
        row["true_shortest_m"] = best.planned_length_m
    except PlanningError:
        row["true_shortest_m"] = float("nan")
    for name, planner in planners_for(veh, list(PLANNERS), k_sigma).items():
        o = _run_planner(planner, name, folder, start, goal, veh.radius_m)
        row[name] = o.to_dict()
    return row


@dataclass
class PlanningExperiment:
    rows: list[dict[str, Any]] = field(default_factory=list)

    def summary(self) -> list[dict[str, object]]:
        out = []
        for name in PLANNERS:
            rs = [r for r in self.rows if name in r]
            ok = [r for r in rs if r[name].get("reached")]
            rel = [r[name]["length_m"] / r["true_shortest_m"] for r in ok
                   if np.isfinite(r["true_shortest_m"]) and r["true_shortest_m"] > 0]
            rel_plan = [r[name]["planned_length_m"] / r["true_shortest_m"] for r in ok
                        if np.isfinite(r["true_shortest_m"]) and r["true_shortest_m"] > 0]
            clear = [r[name]["true_min_clearance_m"] for r in ok]
            coll = [r[name]["true_collisions"] for r in ok]
            times = [r[name]["planning_time_s"] for r in ok]
            out.append({
                "planner": name, "pairs": len(rs),
                "success rate": f"{len(ok) / max(len(rs), 1):.2f}",
                "paths with a collision": f"{np.mean([c > 0 for c in coll]):.2f}" if coll else "-",
                "collisions per path (mean)": f"{np.mean(coll):.2f}" if coll else "-",
                "driven length / true shortest (median)":
                    f"{np.median(rel):.3f}" if rel else "-",
                "planned length / true shortest (median)":
                    f"{np.median(rel_plan):.3f}" if rel_plan else "-",
                "min true clearance [m] (median)": f"{np.median(clear):.2f}" if clear else "-",
                "planning time [s] (median)": f"{np.median(times):.3f}" if times else "-",
            })
        return out


def run_planning_experiment(folders: list[str | FsPath], pairs: int, seed: int = 0,
                            workers: int | None = None, k_sigma: float = 3.0
                            ) -> PlanningExperiment:
    """Random start/goal pairs on each mission's global map, every planner, judged by truth."""
    rng = np.random.default_rng(seed)
    tasks = []
    for f in folders:
        folder = read_mission_folder(FsPath(f))
        for i, (s, g) in enumerate(random_pairs(folder, pairs, rng)):
            tasks.append((str(f), i, s, g, k_sigma))
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as ex:
        rows = list(ex.map(_pair_task, tasks, chunksize=4))
    return PlanningExperiment(rows)
