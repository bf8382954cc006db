"""The one result of a mission, whatever its source: each robot's track and final map, every map
arrival the leader processed, the global map and the accepted transforms.

A result holds what the robots and the leader computed, nothing measured against the truth:
scoring is :func:`mrslam.scoring.score` (``score(run, truth)``), writing is
:func:`mrslam.io.folders.write_run`, the figures are :func:`mrslam.viz.figures.run_figures`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mrslam.arrays import FloatArray
from mrslam.geometry import compose
from mrslam.maps import LandmarkMap
from mrslam.merge import GlobalMap
from mrslam.team.engine import ArrivalEntry

if TYPE_CHECKING:
    from mrslam.scoring.truth import SourceTruth


@dataclass(frozen=True, eq=False)
class RobotTrack:
    """One robot's run, at its estimate instants, in its own frame.

    Attributes:
        robot_id: the robot.
        start_s: its frame's time origin [s, the source's clock] (its pose then is the origin).
        times_s: ``(T,)`` the instants of the estimates [s, the source's clock]; the first is
            ``start_s``.
        est_pose: ``(T, 3)`` the estimator's pose (x [m], y [m], heading [rad]).
        est_cov: ``(T, 3, 3)`` its covariance, None where the estimator's road keeps none.
        odo_pose: ``(T, 3)`` odometry dead reckoning, None where not kept.
        map: the final map (robot frame).
        n_scans: landmark scans used; n_resamples: FastSLAM's resampling steps (0 otherwise).
        wall_s: time spent in this robot's estimator [s].
    """

    robot_id: int
    start_s: float
    times_s: FloatArray
    est_pose: FloatArray
    est_cov: FloatArray | None
    odo_pose: FloatArray | None
    map: LandmarkMap
    n_scans: int
    n_resamples: int
    wall_s: float


@dataclass(eq=False)
class MissionRun:
    """A whole mission: what every robot estimated, what the leader did with their maps.

    Attributes:
        name: what ran (the scenario's name, the source folder's name).
        source: where the data came from (``"simulator"`` or the folder), for messages.
        estimator: the robots' estimator (its registry name).
        seed: the seed of the robots' estimators; strategy: the leader's alignment strategy.
        settings: the resolved mission settings (``config.json``).
        leader_id: the robot that merged the maps.
        robots: each robot's track, by id.
        arrivals: every follower map the leader processed, in order (each road's
            :class:`~mrslam.team.rendezvous.RendezvousRecord`, an
            :class:`~mrslam.team.engine.ArrivalEntry`).
        global_map: the final global map (leader's frame).
        transforms: each merged follower's accepted ``T_leader_follower``.
        t0_s: time 0 of the outputs' times [s, the source's clock].
        recorded_s: how much data the mission ran over [s].
        wall_s: how long it took [s].
        truth: what the source had for scoring (no estimator saw it), None if nothing.
    """

    name: str
    source: str
    estimator: str
    seed: int
    strategy: str
    settings: dict[str, object]
    leader_id: int
    robots: dict[int, RobotTrack]
    arrivals: Sequence[ArrivalEntry]
    global_map: GlobalMap
    transforms: dict[int, FloatArray]
    t0_s: float
    recorded_s: float
    wall_s: float
    truth: SourceTruth | None = field(default=None)
    #: the landmark ids are the source's labels (known association), not the robots' own
    ids_are_labels: bool = True

    def path_in_leader_frame(self, robot_id: int, until_s: float | None = None
                             ) -> FloatArray | None:
        """Robot ``robot_id``'s estimated path ``(T, 3)`` in the leader's frame under its
        accepted transform (None if it has none); ``until_s``: only the estimates up to then
        [s, the source's clock]."""
        tr = self.robots[robot_id]
        est = tr.est_pose if until_s is None else tr.est_pose[tr.times_s <= until_s]
        if robot_id == self.leader_id:
            return est
        T = self.transforms.get(robot_id)
        return None if T is None else compose(T, est)


def track(robot_id: int, start_s: float, times_s: Sequence[float], est_pose: Sequence[FloatArray],
          est_cov: Sequence[FloatArray] | None, odo_pose: Sequence[FloatArray] | None,
          robot_map: LandmarkMap, n_scans: int, n_resamples: int, wall_s: float) -> RobotTrack:
    """A :class:`RobotTrack` from the per-instant lists a robot of the engine keeps."""
    return RobotTrack(robot_id=robot_id, start_s=float(start_s),
                      times_s=np.asarray(times_s, dtype=float),
                      est_pose=np.asarray(est_pose, dtype=float),
                      est_cov=None if est_cov is None else np.asarray(est_cov, dtype=float),
                      odo_pose=None if odo_pose is None else np.asarray(odo_pose, dtype=float),
                      map=robot_map, n_scans=n_scans, n_resamples=n_resamples, wall_s=wall_s)


__all__ = ["MissionRun", "RobotTrack", "track"]
