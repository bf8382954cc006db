"""The final global map of the simulated missions with the smoother: Kalman fusion of the robots'
maps (``team.global_map = "kalman"``, what a networked leader builds) against one factor graph of
every merged robot's smoother (``"joint"``, the in-process default), seeds 1-20, scored against
the truth in the leader's frame and after the SE(2) fit. Each seed's mission runs once and
both final maps are built from it (:func:`mrslam.team.mission.final_global_map`).

``python benchmarks/bench_fusion.py [--seeds 20]`` prints Markdown; ``run()`` returns rows.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CONFIGS = ("two_robots.toml", "four_robots.toml")
FUSIONS = ("kalman", "joint")


def _one(job: tuple[str, int]) -> list[dict[str, object]]:
    from mrslam.io.scenario import load_scenario
    from mrslam.team import run_mission
    from mrslam.team.mission import final_global_map

    cfg, seed = job
    r = run_mission(load_scenario(REPO / "configs" / cfg, {"seed": seed}))
    out: list[dict[str, object]] = []
    for fusion in FUSIONS:
        gm = final_global_map(r, fusion)
        g = r.metrics()["global_map"]
        assert isinstance(g, dict)
        out.append({"config": cfg, "seed": seed, "fusion": fusion,
                    "merged": len(gm.robots) == len(r.scenario.config.robots),
                    **{k: float(g.get(k, float("nan"))) for k in (
                        "landmark_rmse_m", "landmark_rmse_aligned_m", "landmark_nees_mean",
                        "landmark_nees_aligned_mean")}})
    return out


def run(seeds: int = 20) -> list[dict[str, object]]:
    jobs = [(c, s) for c in CONFIGS for s in range(1, seeds + 1)]
    with ProcessPoolExecutor(max_workers=os.cpu_count() or 1) as ex:
        runs = [row for rows in ex.map(_one, jobs) for row in rows]
    rows = []
    for c in CONFIGS:
        for f in FUSIONS:
            rs = [r for r in runs if r["config"] == c and r["fusion"] == f]

            def col(key: str, rs: list[dict[str, object]] = rs) -> np.ndarray:
                return np.array([float(r[key]) for r in rs])  # type: ignore[arg-type]

            rows.append({
                "mission": c, "global_map": f, "seeds": len(rs),
                "all robots merged": sum(bool(r["merged"]) for r in rs),
                "RMSE aligned median [m]": float(np.median(col("landmark_rmse_aligned_m"))),
                "RMSE aligned worst [m]": float(np.max(col("landmark_rmse_aligned_m"))),
                "RMSE leader frame median [m]": float(np.median(col("landmark_rmse_m"))),
                "RMSE leader frame worst [m]": float(np.max(col("landmark_rmse_m"))),
                "NEES aligned median": float(np.median(col("landmark_nees_aligned_mean"))),
                "NEES leader frame median": float(np.median(col("landmark_nees_mean"))),
            })
    return rows


def markdown_report(seeds: int = 20) -> str:
    from bench_fastslam import markdown

    return "\n".join([
        f"`python benchmarks/bench_fusion.py --seeds {seeds}`: the mission files with the smoother "
        f"(their default), seeds 1-{seeds}; the final global map by Kalman fusion of the robots' "
        "latest merged maps (`team.global_map = \"kalman\"`, what a networked leader builds) or "
        "as one factor graph of the leader's and every merged follower's smoother, each "
        "follower's graph up to the keyframe of its last merged map (`\"joint\"`, the default "
        "in process); both from the same run of each seed. Mean NEES per landmark, 2 dof "
        "(honest: about 2).", "", markdown(run(seeds))])


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    print(markdown_report(ap.parse_args().seeds))
