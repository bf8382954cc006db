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

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrslam.config import RealDataConfig
from mrslam.errors import InputError
from mrslam.events import EventLog
from mrslam.geometry import transform_points
from mrslam.io.victoria_park import load_victoria_park, split_drive, victoria_park_events
from mrslam.scoring.gps import implied_transform, transform_offset
from mrslam.scoring.metrics import umeyama_se2
from mrslam.scoring.score import robot_gps_fits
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


@dataclass(frozen=True)
class MergeScore:
    """One follower map's transform against the one the GPS implies.

    Attributes:
        follower_id: the follower; time_s: when its map arrived [s from the run's start].
        method: the transform's method; overlap: the signature overlap.
        accepted: the leader merged it; check: the leader's account.
        error_m, error_deg: :func:`~mrslam.scoring.gps.transform_offset` against
            ``T_gps_leader^-1 T_gps_follower`` (both robots' whole trajectories fitted to the GPS).
    """

    follower_id: int
    time_s: float
    method: str
    overlap: int
    accepted: bool
    check: str
    error_m: float
    error_deg: float

    def line(self) -> str:
        """``2 at 300 s: data_association, overlap 141, accepted: 2.20 m, 4.10 deg from GPS``"""
        state = "accepted" if self.accepted else "refused"
        return (f"{self.follower_id} at {self.time_s:.0f} s: {self.method}, overlap "
                f"{self.overlap}, {state}: {self.error_m:.2f} m, "
                f"{self.error_deg:.2f} deg from GPS")


def gps_fits(run: Any) -> dict[int, np.ndarray]:
    """Each robot's ``T_gps_est`` (:func:`~mrslam.scoring.score.robot_gps_fits`, its whole
    trajectory fitted to its GPS), by id."""
    if run.truth is None or not run.truth.gps:
        raise InputError("gps_fits: the run has no GPS truth")
    fits = robot_gps_fits(run)
    if missing := sorted(set(run.robots) - set(fits)):
        raise InputError(f"gps_fits: robot(s) {missing} have no GPS fixes matching their "
                         "estimate in time (an SE(2) fit needs at least 3)")
    return {r: f.T_gps_est for r, f in fits.items()}


def merge_scores(run: Any) -> list[MergeScore]:
    """Every follower map that came with a transform, accepted or refused, scored against the
    transform the two robots' GPS fits imply (:func:`gps_fits`), in arrival order."""
    fits = gps_fits(run)
    lead = run.leader_id
    out = []
    for a in run.arrivals:
        T = np.asarray(a.T, dtype=float)
        if not a.success or not np.all(np.isfinite(T)):
            continue
        ref = implied_transform(fits[lead], fits[a.follower_id])
        m, deg = transform_offset(T, ref)
        out.append(MergeScore(int(a.follower_id), float(a.time_s - run.t0_s), str(a.method),
                              int(a.overlap), bool(a.accepted), str(a.check), m, deg))
    return out


def merged_gps_rmse(run: Any, transforms: dict[int, np.ndarray] | None = None) -> float:
    """RMS position error [m] of every merged robot's trajectory put into the leader's frame by
    its transform (``transforms``, default the run's final accepted ones), after one SE(2) fit of
    them all onto the GPS (NaN with no follower merged)."""
    T = {run.leader_id: np.zeros(3), **dict(run.transforms if transforms is None
                                            else transforms)}
    if len(T) < 2:
        return math.nan
    src, dst = [], []
    for r, Tr in T.items():
        gps = run.truth.gps[r]
        idx, est = gps.match(run.robots[r].times_s, run.robots[r].est_pose[:, :2])
        src.append(transform_points(np.asarray(Tr, dtype=float), est))
        dst.append(gps.xy[idx])
    S, D = np.vstack(src), np.vstack(dst)
    e = np.hypot(*(transform_points(umeyama_se2(S, D), S) - D).T)
    return float(np.sqrt(np.mean(e * e)))


__all__ = ["MergeScore", "gps_fits", "merge_scores", "merged_gps_rmse", "victoria_park_source"]
