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

import time
import tomllib
from pathlib import Path

from mrslam.config import MissionFileConfig
from mrslam.experiments.sources import run_source
from mrslam.scoring import score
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
    first = next((a for a in res.arrivals if a.accepted), None)
    rows.append({"robots": len(robots), "robot": "global map",
                 "trees_mapped": len(res.global_map),
                 "robots_merged": ", ".join(str(r) for r in res.global_map.robots),
                 "first_merge": "-" if first is None else
                 f"{first.method} at {first.time_s - res.t0_s:.0f} s (overlap {first.overlap})",
                 "cpu_s": round(cpu, 1), "recorded_s": round(res.recorded_s, 1),
                 "realtime_factor_cpu": round(res.recorded_s / cpu, 1)})
    return rows


def markdown_report() -> str:
    from bench_fastslam import markdown

    rows = run((1,)) + run((1, 2)) + run((1, 2, 3, 4))
    return ("`configs/victoria_park.toml` on the whole drive (M = 30 particles): one robot, and "
            "the drive cut into two and four robots (each its own frame, no sightings of each other, "
            "merged only by map alignment). gps_rmse_m: RMS position error against the GPS "
            "after an SE(2) fit per robot (GPS jumps left out); published figures on this data, "
            "each with its own fixes and alignment: 2.5-4.4 m (data README). cpu_s: process "
            "CPU time of the run.\n\n" + markdown(rows))


if __name__ == "__main__":
    print(markdown_report())
