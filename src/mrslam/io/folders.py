"""The result-folder layout shared by every command.

```
DIR/
  config.json          resolved config (every default filled in)
  run.json             package version, seed, command
  metrics.json         the numbers
  ground_truth.json    true landmarks (world frame) and each robot's true start pose
  robot_<id>/
    trajectory_true.csv, trajectory_est.csv   t [s], x [m], y [m], theta [rad] (robot frame)
    map.json, map.npz                          the robot's estimated map (robot frame)
  robot_<id>.png       one figure per robot
```
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mrslam.experiments.simulate import SimulationResult
from mrslam.io.results import run_record, write_csv, write_json, write_map


def write_config(out: Path, config_dump: dict[str, object], command: str) -> None:
    write_json(out / "config.json", config_dump)
    write_json(out / "run.json", run_record(config_dump, command))


def write_ground_truth(out: Path, result: SimulationResult) -> None:
    w = result.scenario.world
    write_json(out / "ground_truth.json", {
        "frame": "world",
        "landmarks": {"ids": w.ids, "xy_m": w.xy, "z_m": w.z, "width_m": w.width},
        "robots": {str(r): {"start_pose_world": log.start_pose_world.tolist()}
                   for r, log in result.sim.robots.items()},
    })


def write_simulation(out: Path, result: SimulationResult, command: str) -> None:
    """Everything ``mrslam simulate`` writes except the figures."""
    out.mkdir(parents=True, exist_ok=True)
    write_config(out, result.scenario.config.model_dump(mode="json"), command)
    write_ground_truth(out, result)
    for rid, rr in result.robots.items():
        d = out / f"robot_{rid}"
        t = np.arange(rr.est_pose.shape[0]) * rr.log.dt_s
        cols = ["t_s", "x_m", "y_m", "theta_rad"]
        write_csv(d / "trajectory_true.csv", cols, np.column_stack([t, rr.true_pose]))
        write_csv(d / "trajectory_est.csv", cols, np.column_stack([t, rr.est_pose]))
        write_map(d / "map", rr.map)
    write_json(out / "metrics.json", result.metrics())
