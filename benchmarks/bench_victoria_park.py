"""Victoria Park (the paper's hard case on real data): the whole 1,549 s drive with
``configs/victoria_park.toml`` (FastSLAM 2.0, unknown association by position and tree
diameter, the Ackermann car), as one robot and cut into two and four robots that only map alignment
can merge.

Rows, per robot: RMS position error against the GPS after an SE(2) fit (jumps left out) for the
estimate and for dead reckoning, scans, trees mapped; per run: the global map's size, the
robots merged, how the first merge was made, and the process CPU time against the recorded
duration (target: >= 10x real time).

    python benchmarks/bench_victoria_park.py      # prints Markdown tables
"""

from __future__ import annotations

import math
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from mrslam.config import MissionFileConfig
from mrslam.experiments.sources import run_source
from mrslam.geometry import compose, inverse, transform_points
from mrslam.scoring import score
from mrslam.scoring.metrics import umeyama_se2
from mrslam.settings import data_dir

REPO = Path(__file__).resolve().parents[1]


def run(robots: tuple[int, ...] = (1,)) -> list[dict[str, object]]:
    """One run of the drive as ``robots``: rows per robot and one summary row."""
    cfg = MissionFileConfig.model_validate(
        tomllib.loads((REPO / "configs" / "victoria_park.toml").read_text()))
    mission = cfg.mission.with_(robots=robots)
    t0 = time.process_time()
    res = run_source("victoria_park", data_dir() / "victoria_park", mission)
    cpu = time.process_time() - t0
    m = score(res, res.truth)
    rows: list[dict[str, object]] = []
    for rid, rm in m["robots"].items():  # type: ignore[union-attr]
        rows.append({"robots": len(robots), "robot": rid, "scans": rm["scans"],
                     "trees_mapped": rm["map"]["landmarks"],
                     "gps_rmse_m": rm.get("gps_rmse_m"),
                     "dead_reckoning_gps_rmse_m": rm.get("odometry_gps_rmse_m"),
                     "gps_fixes_used": rm.get("gps_fixes_used")})
    merges, merged_rmse = _merges(res)
    rows.append({"robots": len(robots), "robot": "global map",
                 "trees_mapped": len(res.global_map),
                 "robots_merged": ", ".join(str(r) for r in res.global_map.robots),
                 "merges": merges, "merged_gps_rmse_m": merged_rmse,
                 "cpu_s": round(cpu, 1), "recorded_s": round(res.recorded_s, 1),
                 "realtime_factor_cpu": round(res.recorded_s / cpu, 1)})
    return rows


def _merges(res: Any) -> tuple[str, float | None]:
    """Each robot's first accepted merge (method, time, overlap, and its transform's error
    against ``T_gps_leader^-1 T_gps_follower`` from the two robots' GPS fits), and the RMS
    error of every merged robot's trajectory, put into the leader's frame by its transform,
    after one SE(2) fit onto the GPS."""
    if len(res.robots) < 2:
        return "-", None
    fit = {r: res.truth.gps[r].fit(tr.times_s, tr.est_pose[:, :2]).T_gps_est
           for r, tr in res.robots.items()}
    lead = res.leader_id
    T = {lead: np.zeros(3)}
    parts = []
    for a in res.arrivals:
        if not a.accepted or a.follower_id in T:
            continue
        T[a.follower_id] = np.asarray(a.T, dtype=float)
        d = np.asarray(a.T) - compose(inverse(fit[lead]), fit[a.follower_id])
        dth = math.degrees(abs((d[2] + math.pi) % (2.0 * math.pi) - math.pi))
        parts.append(f"{a.follower_id}: {a.method} at {a.time_s - res.t0_s:.0f} s (overlap "
                     f"{a.overlap}; {math.hypot(d[0], d[1]):.2f} m, {dth:.2f} deg from GPS)")
    src, dst = [], []
    for r, Tr in T.items():
        gps = res.truth.gps[r]
        idx, est = gps.match(res.robots[r].times_s, res.robots[r].est_pose[:, :2])
        src.append(transform_points(Tr, est))
        dst.append(gps.xy[idx])
    S, D = np.vstack(src), np.vstack(dst)
    e = np.hypot(*(transform_points(umeyama_se2(S, D), S) - D).T)
    return "; ".join(parts) or "none", round(float(np.sqrt(np.mean(e * e))), 2)


def markdown_report() -> str:
    from bench_fastslam import markdown

    rows = run((1,)) + run((1, 2)) + run((1, 2, 3, 4))
    return ("`configs/victoria_park.toml` on the whole drive (M = 30 particles): one robot, and "
            "the drive cut into two and four robots (each its own frame, no sightings of each "
            "other, merged only by map alignment; each merge's transform against the one the "
            "two robots' GPS fits imply, and the merged trajectories' fit to the GPS). "
            "gps_rmse_m: RMS position error against the GPS "
            "after an SE(2) fit per robot (GPS jumps left out); published figures on this data, "
            "each with its own fixes and alignment: 2.5-4.4 m (data README). cpu_s: process "
            "CPU time of the run.\n\n" + markdown(rows))


if __name__ == "__main__":
    print(markdown_report())
