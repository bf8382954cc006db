"""The figures of a mission, whatever its source (:class:`~mrslam.team.result.MissionRun`):
``global_map.png`` (the final global map in the leader's frame, like the paper's Fig. 5, 6, 8, 9),
``global_map_rendezvous_<k>.png`` after each map arrival (when asked for) and ``robot_<id>.png``
(each robot's own map in its frame, when asked for). True landmarks and paths are drawn where the
source's truth has them; where it is GPS, ``gps.png`` (:func:`mrslam.viz.gps.gps_figure`: the map
and paths over the GPS track, the error over time)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mrslam.arrays import FloatArray
from mrslam.geometry import compose

if TYPE_CHECKING:
    from mrslam.team.result import MissionRun

#: how figure titles name an estimator
ESTIMATOR_TITLE = {"fastslam": "FastSLAM 2.0", "smoother": "the smoother"}


def _finite(p: FloatArray) -> FloatArray:
    return p[np.all(np.isfinite(p), axis=1)]


def true_landmarks(run: MissionRun, robot_id: int) -> FloatArray:
    """The true landmarks ``(L, 2)`` in a robot's frame (none without the truth)."""
    t = run.truth
    lm = None if t is None else t.landmarks_in_frame(robot_id)
    return np.zeros((0, 2)) if lm is None else lm[1]


def true_path_in_leader_frame(run: MissionRun, robot_id: int, until_s: float | None = None
                              ) -> FloatArray | None:
    """A robot's true path ``(T, 3)`` in the leader's frame at its estimate instants (up to
    ``until_s``), None without its truth."""
    t = run.truth
    if t is None:
        return None
    tr = run.robots[robot_id]
    times = tr.times_s if until_s is None else tr.times_s[tr.times_s <= until_s]
    own = t.poses_in_frame(robot_id, times)
    T = np.zeros(3) if robot_id == run.leader_id else t.T_true(run.leader_id, robot_id)
    return None if own is None or T is None else compose(T, own)


def run_figures(out: Path, run: MissionRun, per_arrival: bool = False,
                per_robot: bool = False) -> list[Path]:
    """Write the mission's figures into ``out``; returns their paths."""
    from mrslam.io.results import save_figure
    from mrslam.viz.figures import global_map_figure, robot_map_figure
    from mrslam.viz.style import close

    robots = sorted(run.robots)
    lead_xy = true_landmarks(run, run.leader_id)
    written = []

    def save(fig: object, name: str) -> None:
        save_figure(fig, out / name)
        close(fig)
        written.append(out / name)

    if per_arrival:
        merged: dict[int, FloatArray] = {}  # each follower's transform as of that arrival
        for a in run.arrivals:
            if a.success:
                merged[a.follower_id] = a.T
            until = a.time_s
            lead = run.robots[run.leader_id]
            paths = {run.leader_id: lead.est_pose[lead.times_s <= until]}
            for f, T in merged.items():
                tr = run.robots[f]
                paths[f] = compose(T, tr.est_pose[tr.times_s <= until])
            true_paths = {r: _finite(p) for r in robots
                          if (p := true_path_in_leader_frame(run, r, until)) is not None}
            save(global_map_figure(
                a.global_map, lead_xy, paths, true_paths,
                title=(f"After rendezvous {a.index + 1} ({a.time_s - run.t0_s:.0f} s, robot "
                       f"{a.follower_id}): overlap {a.overlap}, {a.method.replace('_', ' ')}"),
                robots=robots), f"global_map_rendezvous_{a.index + 1}.png")
    paths = {r: p for r in robots if (p := run.path_in_leader_frame(r)) is not None}
    true_paths = {r: _finite(p) for r in paths
                  if (p := true_path_in_leader_frame(run, r)) is not None}
    save(global_map_figure(run.global_map, lead_xy, paths, true_paths,
                           title=f"{run.name}: global map in robot {run.leader_id}'s frame",
                           robots=robots), "global_map.png")
    if run.truth is not None and run.truth.gps:
        from mrslam.scoring.score import robot_gps_fits
        from mrslam.viz.gps import gps_figure

        fits = robot_gps_fits(run)
        if fits:  # none when no fix matches an estimate in time: no figure
            save(gps_figure(run, fits=fits), "gps.png")
    if per_robot:
        est = ESTIMATOR_TITLE.get(run.estimator, run.estimator)
        for rid, tr in run.robots.items():
            truth = run.truth
            tp = None if truth is None else truth.poses_in_frame(rid, tr.times_s)
            tp = np.zeros((0, 3)) if tp is None else _finite(tp)
            save(robot_map_figure(rid, true_landmarks(run, rid), tr.map, tp, tr.est_pose,
                                  title=f"Robot {rid}: {est}, {run.name}"), f"robot_{rid}.png")
    return written


__all__ = ["ESTIMATOR_TITLE", "run_figures", "true_landmarks", "true_path_in_leader_frame"]
