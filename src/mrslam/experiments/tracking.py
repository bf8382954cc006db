"""How closely the closed loop follows its plans: noise-free drives judged against the plan.

Issue 25's target is the tracking deviation without noise, at most 0.3 m worst: with perfect
control, sensing and map, what is left between the path driven and the plan is the controller's
own error (pure pursuit on a steering-rate-limited car) and the plan's drivability (curvature
jumps between its pieces). This experiment measures it where the goals are not picked: start
and goal uniform in the true free space of a world (the ``free`` sampler of
:mod:`mrslam.experiments.planning`), the true landmarks as the map, the safe planner, no control
or sensor noise, no initial error, the full closed loop (localiser, replans) as
:func:`mrslam.planning.drive_closed_loop` runs it. Each drive is scored by
:meth:`~mrslam.planning.closed_loop.ClosedLoopResult.tracking_deviation_m`: the largest distance
from a driven position to the plan that guided the robot there.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam.config import SensorConfig, VehicleConfig
from mrslam.errors import InputError
from mrslam.experiments.planning import crowded, free_space_pairs, planners_for
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning import (
    ClosedLoopConfig,
    DriveConfig,
    UnreachableGoalError,
    drive_closed_loop,
    evaluate_path,
)
from mrslam.sim.world import World

#: the true landmarks as a map: their positions known to this standard deviation [m]
MAP_STD_M = 0.01


def world_map(world: World) -> LandmarkMap:
    """The true landmarks as a map (ids = world rows, covariance ``MAP_STD_M``^2 I)."""
    n = world.xy.shape[0]
    return LandmarkMap(ids=np.arange(n, dtype=np.int64), means=world.xy.copy(),
                       covs=np.broadcast_to(np.eye(2) * MAP_STD_M**2, (n, 2, 2)).copy(),
                       signatures=np.stack([world.width, np.zeros(n)], axis=1),
                       counts=np.ones(n, np.int64))


def noise_free(vehicle: VehicleConfig, sensor: SensorConfig, observe_every: int = 8
               ) -> ClosedLoopConfig:
    """The closed loop without control or sensor noise and without initial error."""
    return ClosedLoopConfig(drive=DriveConfig(vehicle=vehicle), sensor=sensor,
                            observe_every=observe_every, control_noise=False,
                            sensor_noise=False, initial_std_m=0.0, initial_std_deg=0.0)


def _drive(args: tuple[World, VehicleConfig, ClosedLoopConfig, int, NDArray[np.float64],
                       tuple[float, float], int]) -> dict[str, Any]:
    world, vehicle, cfg, index, start, goal, seed = args
    planner = planners_for(vehicle, ["safe"])["safe"]
    n = world.xy.shape[0]
    row: dict[str, Any] = {"pair": index, "start": start.tolist(), "goal": list(goal),
                           "crowded": crowded(np.stack([start[:2], np.asarray(goal)]), world.xy)}
    try:
        res = drive_closed_loop(planner, world_map(world), world, start, start, np.asarray(goal),
                                cfg, np.random.default_rng([seed, index]),
                                {i: i for i in range(n)})
    except UnreachableGoalError as exc:
        row.update(no_path=True, reason=str(exc))
        return row
    ev = evaluate_path(res.true_poses, world.xy, world.width, vehicle.radius_m)
    row.update(no_path=False, reached=res.reached, reason=res.reason, replans=res.replans,
               tracking_deviation_m=res.tracking_deviation_m(), true_collisions=ev.collisions)
    return row


@dataclass(frozen=True)
class TrackingExperiment:
    """The drives of :func:`run_tracking_experiment`, one row per pair."""

    rows: list[dict[str, Any]]

    def summary(self, crowded_only: bool = False) -> dict[str, float]:
        """pairs, driven (planned), reached_rate (over the driven), collisions, and the
        tracking deviation's median, 90th percentile and worst over the driven [m]."""
        rows = [r for r in self.rows if r["crowded"]] if crowded_only else self.rows
        driven = [r for r in rows if not r["no_path"]]
        dev = np.asarray([r["tracking_deviation_m"] for r in driven], dtype=float)
        dev = dev[np.isfinite(dev)]
        nan = float("nan")
        return {
            "pairs": float(len(rows)), "driven": float(len(driven)),
            "reached_rate": (sum(r["reached"] for r in driven) / len(driven)) if driven else nan,
            "true_collisions": float(sum(r["true_collisions"] for r in driven)),
            "median_tracking_deviation_m": float(np.median(dev)) if dev.size else nan,
            "p90_tracking_deviation_m": float(np.percentile(dev, 90)) if dev.size else nan,
            "max_tracking_deviation_m": float(dev.max()) if dev.size else nan,
        }


def run_tracking_experiment(world: World, vehicle: VehicleConfig, sensor: SensorConfig,
                            pairs: int, seed: int = 0, observe_every: int = 8,
                            workers: int | None = None) -> TrackingExperiment:
    """``pairs`` noise-free closed-loop drives of the safe planner between free-space pairs of
    ``world`` (the true landmarks as the map), each scored by its tracking deviation."""
    if not 1 <= pairs <= 100_000:
        raise InputError(f"pairs: {pairs} is outside [1, 100000]")
    if world.xy.shape[0] < 2:
        raise InputError(f"world: {world.xy.shape[0]} landmark(s); the free space between "
                         "landmarks needs at least 2")
    cfg = noise_free(vehicle, sensor, observe_every)
    drawn = free_space_pairs(world, vehicle.radius_m, pairs, np.random.default_rng(seed))
    tasks = [(world, vehicle, cfg, i, s, g, seed) for i, (s, g) in enumerate(drawn)]
    if workers == 1:
        return TrackingExperiment([_drive(t) for t in tasks])
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as ex:
        return TrackingExperiment(list(ex.map(_drive, tasks, chunksize=4)))
