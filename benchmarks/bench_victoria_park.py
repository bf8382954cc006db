"""Victoria Park (the paper's hard case on real data): the whole 1,549 s drive with
``configs/victoria_park.toml`` (FastSLAM 2.0, unknown association by position and tree
diameter, the Ackermann car), as one robot and cut into two and four robots that only map alignment
can merge.

Rows, per robot: RMS position error against the GPS after an SE(2) fit (jumps left out) for the
estimate and for dead reckoning, scans, trees mapped; per run: the global map's size, the
robots merged, every merge's transform against the GPS-implied one (accepted and refused),
and the process CPU time against the recorded
duration (target: >= 10x real time).

    python benchmarks/bench_victoria_park.py      # prints Markdown tables
"""

from __future__ import annotations

import math
import time
import tomllib
from pathlib import Path
from typing import Any

from mrslam.config import MissionFileConfig
from mrslam.experiments.sources import run_source
from mrslam.experiments.victoria_park import gps_fits, merge_scores, merged_gps_rmse
from mrslam.scoring import score
from mrslam.scoring.gps import implied_transform, transform_offset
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
                 "mapped_twice": m["global_map"].get("mapped_twice"),  # type: ignore[union-attr]
                 "robots_merged": ", ".join(str(r) for r in res.global_map.robots),
                 "merges": merges, "merged_gps_rmse_m": merged_rmse,
                 "cpu_s": round(cpu, 1), "recorded_s": round(res.recorded_s, 1),
                 "realtime_factor_cpu": round(res.recorded_s / cpu, 1)})
    return rows


def _merges(res: Any) -> tuple[str, float | None]:
    """Per follower, every map that came with a transform scored against the one the two
    robots' GPS fits imply (:func:`mrslam.experiments.victoria_park.merge_scores`): how many
    the leader accepted (from when, the worst one's offset) and refused (the nearest one's),
    and the final transform's offset; and the RMS error of every merged robot's trajectory put
    into the leader's frame by its final transform, after one SE(2) fit onto the GPS
    (:func:`~mrslam.experiments.victoria_park.merged_gps_rmse`)."""
    if len(res.robots) < 2:
        return "-", None
    fits = gps_fits(res)
    scores = merge_scores(res)
    parts = []
    for f in sorted(r for r in res.robots if r != res.leader_id):
        acc = [s for s in scores if s.follower_id == f and s.accepted]
        ref = [s for s in scores if s.follower_id == f and not s.accepted]
        text = f"{f}: {len(acc)} accepted"
        if acc:
            worst = max(acc, key=lambda s: (s.error_m, s.error_deg))
            text += (f" from {acc[0].time_s:.0f} s (worst {worst.error_m:.2f} m, "
                     f"{worst.error_deg:.2f} deg)")
        text += f", {len(ref)} refused"
        if ref:
            near = min(ref, key=lambda s: s.error_m)
            text += f" (nearest {near.error_m:.1f} m off)"
        if f in res.transforms:
            m, deg = transform_offset(res.transforms[f],
                                      implied_transform(fits[res.leader_id], fits[f]))
            text += f"; final {m:.2f} m, {deg:.2f} deg from GPS"
        parts.append(text)
    rmse = merged_gps_rmse(res)
    return "; ".join(parts), (None if math.isnan(rmse) else round(rmse, 2))


def markdown_report() -> str:
    from bench_fastslam import markdown

    rows = run((1,)) + run((1, 2)) + run((1, 2, 3, 4))
    return ("`configs/victoria_park.toml` on the whole drive (M = 30 particles): one robot, and "
            "the drive cut into two and four robots (each its own frame, no sightings of each "
            "other, merged only by map alignment; every map that came with a transform scored "
            "against the one the two robots' GPS fits imply (the leader refuses a data "
            "association transform with too little evidence: `[mission]` merge_min_supports, "
            "merge_min_support_fraction), and the merged trajectories' fit to the GPS). "
            "gps_rmse_m: RMS position error against the GPS "
            "after an SE(2) fit per robot (GPS jumps left out); published figures on this data, "
            "each with its own fixes and alignment: 2.5-4.4 m (data README). mapped_twice: "
            "global-map trees that look like another one mapped again, no truth needed "
            "(nearer than their 3-sigma ellipses allow, gauge-free covariances, widths within "
            "3 sigma; `mrslam.scoring.metrics.mapped_twice`). cpu_s: process "
            "CPU time of the run.\n\n" + markdown(rows))


if __name__ == "__main__":
    print(markdown_report())
