"""A Rerun recording (``.rrd``) of a mission: robots, particles and maps over time.

Needs the ``viz`` extra (``pip install mrslam[viz]``); imported only when ``--rerun`` is given.
Everything is logged in the leader's frame on the timeline ``sim_time``: true landmarks, each
robot's true pose, its estimated pose and particles (followers once a rendezvous has given their
transform), each robot's own map, and the global map after every rendezvous.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mrslam.errors import MrSlamError
from mrslam.geometry import compose, transform_points
from mrslam.slam import FastSlam2

_COLORS = [(0, 114, 178), (213, 94, 0), (0, 158, 115), (204, 121, 167), (230, 159, 0)]
_KIND_COLORS = {"leader_only": (0, 114, 178), "follower_only": (213, 94, 0),
                "fused": (0, 0, 0)}


@dataclass
class RerunRecorder:
    path: Path
    every_s: float = 0.5
    _rec: Any = None
    _rv_logged: int = 0
    _trails: dict[int, list[Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            import rerun as rr
        except ImportError:
            raise MrSlamError("--rerun needs the rerun-sdk package: pip install 'mrslam[viz]'"
                              ) from None
        self._rr = rr
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rec = rr.RecordingStream("mrslam")
        self._rec.save(str(self.path))

    def observe(self, result: Any, step: int) -> None:
        rr, rec = self._rr, self._rec
        dt = result.scenario.config.sim.dt_control_s
        if step == 1:
            true_xy = result.sim.landmarks_in_frame(result.leader_id)
            rec.set_time("sim_time", duration=0.0)
            rec.log("world/true_landmarks", rr.Points2D(true_xy, radii=0.3,
                                                        colors=(180, 180, 180)), static=True)
        if step % max(1, round(self.every_s / dt)):
            return
        rec.set_time("sim_time", duration=step * dt)
        robots = sorted(result.runners)
        for j, rid in enumerate(robots):
            color = _COLORS[j % len(_COLORS)]
            true_pose = result.true_path_in_leader_frame(rid)[
                min(step, result.sim.robots[rid].n_steps)]
            rec.log(f"world/robot_{rid}/true_pose", rr.Points2D(true_pose[None, :2], radii=0.8,
                                                                colors=color))
            T = np.zeros(3) if rid == result.leader_id else result.transforms.get(rid)
            if T is None:
                continue
            slam = result.filters[rid]
            if isinstance(slam, FastSlam2):
                parts = compose(T, slam.particles.pose)
                rec.log(f"world/robot_{rid}/particles", rr.Points2D(parts[:, :2], radii=0.15,
                                                                    colors=color))
            est = compose(T, result.runners[rid].est_pose[min(step,
                                                              result.runners[rid].step_index)])
            self._trails.setdefault(rid, []).append(est[:2])
            rec.log(f"world/robot_{rid}/estimated_path",
                    rr.LineStrips2D([np.array(self._trails[rid])], colors=color))
            m = result.robot_map(rid)
            if len(m):
                rec.log(f"world/robot_{rid}/map", rr.Points2D(transform_points(T, m.means),
                                                              radii=0.35, colors=color))
        while self._rv_logged < len(result.rendezvous):
            rv = result.rendezvous[self._rv_logged]
            gm = rv.global_map
            kinds = gm.kinds()
            rec.log("world/global_map", rr.Points2D(
                gm.map.means, radii=0.5, colors=[_KIND_COLORS[k] for k in kinds]))
            rec.log("log/rendezvous", rr.TextLog(
                f"rendezvous {rv.index + 1}: robot {rv.follower_id}, overlap {rv.overlap}, "
                f"{rv.method}, T = {np.round(rv.T, 3).tolist()}"))
            self._rv_logged += 1

    def close(self, result: Any) -> None:
        self._rec.flush()
