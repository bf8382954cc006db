"""The result-folder layout shared by every command.

```
DIR/
  config.json          resolved config (every default filled in)
  run.json             package version, seed, command
  metrics.json         the numbers
  ground_truth.json    true landmarks (world frame) and each robot's true start pose
  robot_<id>/
    trajectory_true.csv, trajectory_est.csv   t [s], x [m], y [m], theta [rad] (robot frame)
    trajectory_true.tum, trajectory_est.tum   the same in TUM format (t x y z qx qy qz qw)
    map.json, map.npz                          the robot's estimated map (robot frame)
  robot_<id>.png       one figure per robot (mrslam simulate)
  rendezvous.json      per rendezvous: overlap, method, transform, covariance, error (mrslam run)
  global_map.json/.npz the merged map with each landmark's sources (mrslam run)
  global_map.png, global_map_rendezvous_<k>.png   figures like the paper's Fig. 5, 6, 8, 9
```
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from mrslam.io.results import map_to_dict, run_record, write_json, write_map, write_npz
from mrslam.io.trajectory import write_trajectory

if TYPE_CHECKING:  # annotations only: importing the team stack costs every command
    from mrslam.experiments.simulate import SimulationResult
    from mrslam.merge import GlobalMap
    from mrslam.scoring.truth import SourceTruth
    from mrslam.sim.scenario import SimulationLog
    from mrslam.team import MissionResult
    from mrslam.team.result import MissionRun


def check_writable(out: Path, option: str = "--out") -> Path:
    """Create the result folder ``out`` and prove it writable before any work starts (a run
    must not compute for minutes and then fail at its first write)."""
    import os
    import tempfile

    from mrslam.errors import OutputError

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".mrslam-write-check.")
        try:
            os.write(fd, b"ok")
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{option} {out}: not writable ({exc.strerror or exc})") from None
    return out


def write_config(out: Path, config_dump: dict[str, object], command: str) -> None:
    write_json(out / "config.json", config_dump)
    write_json(out / "run.json", run_record(config_dump, command))


def write_ground_truth(out: Path, sim: SimulationLog) -> None:
    w = sim.scenario.world
    write_json(out / "ground_truth.json", {
        "frame": "world",
        "landmarks": {"ids": w.ids, "xy_m": w.xy, "z_m": w.z, "width_m": w.width},
        "robots": {str(r): {"start_pose_world": log.start_pose_world.tolist()}
                   for r, log in sim.robots.items()},
    })


def write_trajectories(d: Path, dt_s: float, true_pose: NDArray[np.float64],
                       est_pose: NDArray[np.float64]) -> None:
    """``trajectory_true`` and ``trajectory_est`` as CSV and TUM (:mod:`mrslam.io.trajectory`)."""
    t = np.arange(est_pose.shape[0]) * dt_s
    write_trajectory(d, "trajectory_true", t, true_pose)
    write_trajectory(d, "trajectory_est", t, est_pose)


def global_map_to_dict(gm: GlobalMap) -> dict[str, Any]:
    d = map_to_dict(gm.map)
    d["schema"] = "mrslam.global_map/1"
    d["leader_id"] = gm.leader_id
    d["sources"] = [{str(k): int(v) for k, v in s.items()} for s in gm.sources]
    d["kinds"] = list(gm.kinds())
    # follower landmarks the same-id gate refused (not fused): a merge never drops them silently
    d["outliers"] = [{"robot_id": o.robot_id, "local_id": o.local_id,
                      "global_index": o.global_index, "distance_m": o.distance_m, "d2": o.d2}
                     for o in gm.outliers]
    return d


def write_global_map(path_stem: Path, gm: GlobalMap) -> None:
    """``<stem>.json`` (with the sources of each landmark) and ``<stem>.npz``."""
    write_json(path_stem.with_suffix(".json"), global_map_to_dict(gm))
    robots = sorted({r for s in gm.sources for r in s})
    src = np.array([[s.get(r, -1) for r in robots] for s in gm.sources],
                   dtype=np.int64).reshape(len(gm), len(robots))
    m = gm.map
    write_npz(path_stem.with_suffix(".npz"), ids=m.ids, means=m.means, covs=m.covs,
              signatures=m.signatures, counts=m.counts, robot_id=np.array(m.robot_id),
              source_robots=np.array(robots, dtype=np.int64), sources=src)


def _simulated_folder(out: Path, result: MissionResult | SimulationResult, command: str) -> None:
    """A simulated run's folder: the resolved scenario, the command, the ground truth."""
    out.mkdir(parents=True, exist_ok=True)
    write_config(out, result.scenario.config.model_dump(mode="json"), command)
    write_ground_truth(out, result.sim)


def write_simulation(out: Path, result: SimulationResult, command: str) -> None:
    """Everything ``mrslam simulate`` writes except the figures."""
    _simulated_folder(out, result, command)
    for rid, rr in result.robots.items():
        d = out / f"robot_{rid}"
        write_trajectories(d, rr.log.dt_s, rr.true_pose, rr.est_pose)
        write_map(d / "map", rr.map)
    write_json(out / "metrics.json", result.metrics())


def write_run(out: Path, run: MissionRun, command: str) -> None:
    """Everything a mission writes except the figures, whatever its source::

        config.json, run.json, metrics.json (:func:`mrslam.scoring.score`), ground_truth.json
        (what the source has), rendezvous.json, global_map.json/.npz,
        robot_<id>/trajectory_est.csv, trajectory_true.csv, trajectory_odometry.csv
                   (t [s from the mission's time 0], x [m], y [m], theta [rad], robot frame;
                   the true and odometry ones where the run has them), and each as ``.tum``
                   too (:mod:`mrslam.io.trajectory`),
        robot_<id>/map.json/.npz
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_config(out, run.settings, command)
    truth = run.truth
    if truth is not None:
        write_json(out / "ground_truth.json", truth_to_dict(truth, run))
    for rid, tr in run.robots.items():
        d = out / f"robot_{rid}"
        t = tr.times_s - run.t0_s
        write_trajectory(d, "trajectory_est", t, tr.est_pose)
        if tr.odo_pose is not None:
            write_trajectory(d, "trajectory_odometry", t, tr.odo_pose)
        true = None if truth is None else truth.poses_in_frame(rid, tr.times_s)
        if true is not None:
            write_trajectory(d, "trajectory_true", t, true)
        write_map(d / "map", tr.map)
    write_json(out / "rendezvous.json", [e.to_dict() for e in run.arrivals])
    write_global_map(out / "global_map", run.global_map)
    from mrslam.scoring import score

    write_json(out / "metrics.json", score(run, truth))


def truth_to_dict(truth: SourceTruth, run: MissionRun) -> dict[str, Any]:
    """``ground_truth.json``: the true landmarks (world frame) and each robot's true start
    pose (null where the source has none)."""
    landmarks: dict[str, Any] = {"ids": truth.landmark_ids, "xy_m": truth.landmark_xy,
                                 "std_m": truth.landmark_std}
    if truth.landmark_width is not None:
        landmarks["width_m"] = truth.landmark_width
    return {
        "frame": {"dataset": "world (Vicon)", "log": "world (the log's ground truth)"}.get(
            truth.kind, "world"),
        "dataset": str(truth.path),
        "landmarks": landmarks,
        "robots": {str(r): {"start_pose_world": (None if (p := truth.start_poses_world.get(r))
                                                 is None else p.tolist()),
                            "start_time_s": tr.start_s}
                   for r, tr in run.robots.items()},
    }


def global_map_from_dict(d: dict[str, Any], source: str = "<global map>") -> GlobalMap:
    from mrslam.errors import DataError
    from mrslam.io.results import map_from_dict
    from mrslam.merge import GlobalMap
    from mrslam.merge.global_map import Outlier

    m = map_from_dict(d, source)
    try:
        sources = [{int(k): int(v) for k, v in s.items()} for s in d["sources"]]
        outliers = tuple(Outlier(int(o["robot_id"]), int(o["local_id"]), int(o["global_index"]),
                                 float(o["distance_m"]), float(o["d2"]))
                         for o in d.get("outliers", []))
        return GlobalMap(map=m, sources=tuple(sources), leader_id=int(d["leader_id"]),
                         outliers=outliers)
    except KeyError as exc:
        raise DataError(f"{source}: missing field {exc.args[0]!r}") from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise DataError(f"{source}: bad global map ({exc})") from None


def _read_json(path: Path) -> Any:
    import json

    from mrslam.errors import DataError

    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise DataError(f"{path}: not found (is {path.parent} a 'mrslam run' result folder?)"
                        ) from None
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot read ({exc})") from None


@dataclass(frozen=True, eq=False)
class MissionFolder:
    """What a ``mrslam run`` folder holds for planning: all in the leader's frame."""

    path: Path
    global_map: GlobalMap
    true_xy: NDArray[np.float64]
    true_widths: NDArray[np.float64]
    final_poses: dict[int, NDArray[np.float64]]
    config: dict[str, Any]
    #: each robot's true final pose in the leader's frame (the truth's, not the map's)
    true_final_poses: dict[int, NDArray[np.float64]] | None = None


def read_mission_folder(path: Path) -> MissionFolder:
    """Read the global map, the truth and each robot's final pose from a mission folder."""
    from mrslam.errors import DataError
    from mrslam.geometry import compose, inverse, transform_points

    path = Path(path)
    gm = global_map_from_dict(_read_json(path / "global_map.json"), str(path / "global_map.json"))
    gt = _read_json(path / "ground_truth.json")
    metrics = _read_json(path / "metrics.json")
    config = _read_json(path / "config.json")
    leader = gm.leader_id
    if gt.get("robots", {}).get(str(leader), {}).get("start_pose_world", 0) is None:
        raise DataError(f"{path}: the mission's source had no ground truth for the leader "
                        f"(robot {leader}); planning drives and scores in the true world, so it "
                        "needs a source with true poses and landmarks")
    try:
        T_l_w = inverse(np.asarray(gt["robots"][str(leader)]["start_pose_world"], dtype=float))
        true_xy = transform_points(T_l_w, np.asarray(gt["landmarks"]["xy_m"], dtype=float))
        widths = np.asarray(gt["landmarks"]["width_m"], dtype=float)
        transforms = {int(k): np.asarray(v["T"], dtype=float)
                      for k, v in metrics.get("transforms", {}).items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{path}: ground_truth.json or metrics.json incomplete ({exc})") from None
    transforms[leader] = np.zeros(3)
    poses = {}
    true_poses = {}
    for rid, T in transforms.items():
        try:
            T_w_r = np.asarray(gt["robots"][str(rid)]["start_pose_world"], dtype=float)
            f_true = path / f"robot_{rid}" / "trajectory_true.csv"
            last_true = np.loadtxt(f_true, delimiter=",", skiprows=1, ndmin=2)[-1, 1:4]
            true_poses[rid] = compose(T_l_w, compose(T_w_r, last_true))
        except (KeyError, OSError, ValueError, IndexError):
            pass
        f = path / f"robot_{rid}" / "trajectory_est.csv"
        try:
            last = np.loadtxt(f, delimiter=",", skiprows=1, ndmin=2)[-1, 1:4]
        except (OSError, ValueError, IndexError) as exc:
            raise DataError(f"{f}: cannot read the estimated trajectory ({exc})") from None
        poses[rid] = compose(T, last)
    return MissionFolder(path=path, global_map=gm, true_xy=true_xy, true_widths=widths,
                         final_poses=poses, config=config, true_final_poses=true_poses)
