"""One scenario, every robot with its own FastSLAM 2.0 (``mrslam simulate``)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mrslam.arrays import FloatArray
from mrslam.geometry import inverse, transform_points
from mrslam.maps import LandmarkMap
from mrslam.scoring.metrics import (
    MapScore,
    pose_nees,
    position_rmse,
    score_map,
    trajectory_errors,
)
from mrslam.sim.scenario import RobotLog, Scenario, SimulationLog, rng_for, simulate
from mrslam.slam import Estimator, RobotRunner, estimator_map, make_filter


@dataclass(frozen=True, eq=False)
class RobotResult:
    """One robot's run: estimates, truth (both in the robot's frame) and scores."""

    robot_id: int
    log: RobotLog
    est_pose: FloatArray
    scan_pose: FloatArray
    scan_cov: FloatArray
    nees: FloatArray
    map: LandmarkMap
    map_true_ids: NDArray[np.int64]
    map_score: MapScore
    pose_rmse_m: float
    wall_s: float
    n_resamples: int

    @property
    def true_pose(self) -> FloatArray:
        return np.asarray(self.log.true_pose_local, dtype=np.float64)

    @property
    def scan_times_s(self) -> FloatArray:
        return np.asarray(self.log.obs_steps * self.log.dt_s, dtype=np.float64)

    def metrics(self) -> dict[str, float | int]:
        s = self.map_score
        return {
            **trajectory_errors(self.est_pose, self.true_pose),
            "final_pose_error_m": float(
                np.hypot(*(self.est_pose[-1, :2] - self.true_pose[-1, :2]))),
            **s.metrics(),
            "nees_mean": float(np.mean(self.nees)) if self.nees.size else float("nan"),
            "nees_median": float(np.median(self.nees)) if self.nees.size else float("nan"),
            "landmarks_estimated": s.n_estimated,
            "landmarks_seen": s.n_seen,
            "landmarks_missing": s.n_missing,
            "landmarks_duplicated": s.n_duplicates,
            "control_steps": self.log.n_steps,
            "observation_steps": len(self.log.obs_steps),
            "observations": int(sum(len(sc.ids) for sc in self.log.scans)),
            "resamples": self.n_resamples,
            "wall_s": self.wall_s,
        }


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Every robot's result for one scenario."""

    scenario: Scenario
    sim: SimulationLog
    robots: dict[int, RobotResult] = field(default_factory=dict)

    def metrics(self) -> dict[str, object]:
        return {
            "scenario": self.scenario.config.name,
            "seed": self.scenario.config.seed,
            "association": self.scenario.config.filter.association,
            "estimator": self.scenario.config.filter.estimator,
            "particles": self.scenario.config.filter.particles,
            "map_method": self.scenario.config.map.method,
            "robots": {str(r): res.metrics() for r, res in self.robots.items()},
        }


def true_ids_of(slam: Estimator, log: RobotLog, m: LandmarkMap) -> NDArray[np.int64]:
    """The true landmark behind each landmark of ``m``: its id under known association, else
    the landmark whose observation created it (creation tags index the concatenated scans)."""
    if slam.tags_are_ids:
        return m.ids.astype(np.int64)
    all_ids = np.concatenate([sc.ids for sc in log.scans if len(sc.ids)] or [np.zeros(0, int)])
    return all_ids[m.ids].astype(np.int64)


def run_robot(scenario: Scenario, log: RobotLog,
              progress: Callable[[int], None] | None = None) -> RobotResult:
    """Run the robot's estimator over its log and score it against the truth."""
    cfg = scenario.config
    rc = scenario.robot(log.robot_id)
    slam = make_filter(cfg.filter, cfg.vehicle_for(rc), cfg.sensor_for(rc),
                       rng_for(cfg.seed, "filter", log.robot_id), cfg.smoother)
    runner = RobotRunner(log, slam)
    t0 = time.perf_counter()
    runner.run(progress=progress)
    wall = time.perf_counter() - t0
    truth = log.true_pose_local
    m = estimator_map(slam, cfg.map, log.robot_id)
    tids = true_ids_of(slam, log, m)
    true_xy = transform_points(inverse(log.start_pose_world), scenario.world.xy)
    seen = np.concatenate([sc.ids for sc in log.scans] or [np.zeros(0, np.int64)])
    nees = pose_nees(runner.scan_pose, runner.scan_cov, truth[log.obs_steps])
    return RobotResult(
        robot_id=log.robot_id,
        log=log,
        est_pose=runner.est_pose,
        scan_pose=runner.scan_pose,
        scan_cov=runner.scan_cov,
        nees=nees,
        map=m,
        map_true_ids=tids,
        map_score=score_map(m, tids, true_xy, seen),
        pose_rmse_m=position_rmse(runner.est_pose, truth),
        wall_s=wall,
        n_resamples=slam.counters().get("resamples", 0),
    )


def run_simulation(scenario: Scenario, sim: SimulationLog | None = None,
                   progress: Callable[[int, int], None] | None = None) -> SimulationResult:
    """Simulate a scenario (unless ``sim`` is given) and run each robot's filter.

    ``progress(robot_id, n_steps)`` is called as control steps are processed.
    """
    sim = simulate(scenario) if sim is None else sim
    result = SimulationResult(scenario=scenario, sim=sim)
    for rid, log in sim.robots.items():
        cb = None if progress is None else (lambda n, rid=rid: progress(rid, n))
        result.robots[rid] = run_robot(scenario, log, cb)
    return result
