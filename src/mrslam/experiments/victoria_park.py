"""Victoria Park as a source of the variable-rate mission (:mod:`mrslam.team.event_mission`): the
car's drive (Ackermann odometry, tree detections with their diameters, no labels) as one robot,
or cut into ``K`` consecutive segments that are ``K`` robots (``robots = [1, ..., K]``) which only
map alignment can merge (they never see each other); the GPS is the truth, for the trajectories
only (positions, after an SE(2) fit; its jumps left out). The trees were never surveyed, so the
maps are scored by what the trajectories show.

Reading and splitting are :mod:`mrslam.io.victoria_park`'s; the car is
:class:`mrslam.motion.ackermann.AckermannModel` (``[mission.vehicle]``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mrslam.config import RealDataConfig
from mrslam.errors import InputError
from mrslam.events import EventLog
from mrslam.io.victoria_park import load_victoria_park, split_drive, victoria_park_events
from mrslam.scoring.truth import SourceTruth


def victoria_park_source(path: Path, cfg: RealDataConfig) -> tuple[EventLog, SourceTruth]:
    """The stream of ``cfg.robots`` (``[1]``: the whole drive; ``[1, ..., K]``: the drive cut
    into ``K`` robots, all starting together) over the first ``cfg.until_s`` seconds, and the
    GPS as each robot's truth.

    Raises:
        InputError: robot ids other than ``1..K``.
        DataError: a missing or malformed file
            (:func:`~mrslam.io.victoria_park.load_victoria_park`).
    """
    k = len(cfg.robots)
    if tuple(sorted(cfg.robots)) != tuple(range(1, k + 1)):
        raise InputError(f"robots: a Victoria Park drive cut into {k} robot(s) has ids "
                         f"{list(range(1, k + 1))}, got {list(cfg.robots)}")
    vp = load_victoria_park(path, until_s=cfg.until_s)
    if k == 1:
        stream = victoria_park_events(vp)
        gps = {1: vp.gps} if vp.gps is not None else {}
    else:
        split = split_drive(vp, k)
        stream, gps = split.stream, dict(split.gps or {})
    truth = SourceTruth(path=Path(path), kind="Victoria Park drive",
                        start_s=min(stream.starts().values()),
                        landmark_ids=np.zeros(0, np.int64), landmark_xy=np.zeros((0, 2)),
                        landmark_std=None, robots_with_truth=(), robot_ids=stream.robot_ids,
                        robot_truth_file="true poses (its GPS has positions only)",
                        landmark_truth_file="surveyed trees", gps=gps)
    return stream, truth


__all__ = ["victoria_park_source"]
