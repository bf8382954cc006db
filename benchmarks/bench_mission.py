"""Section VI.A over 20 seeds: each alignment method alone, the Fig. 3 selector (as the paper has
it, and with ``team.low_overlap = "data_association"`` as the missions' files run it) and the
fused estimate; transform errors per rendezvous and the final global-map landmark RMS error.

``python benchmarks/bench_mission.py [--seeds 20]`` prints Markdown; ``run()`` returns rows.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
STRATEGIES = ("paper", "verified", "fused", "data_association", "inter_robot")
LABELS = {"paper": "selector (Fig. 3)",
          "verified": "selector, verified RANSAC below thr (team.low_overlap)",
          "fused": "fused", "data_association": "data association", "inter_robot": "inter-robot"}
#: the ``[team]`` settings of each strategy: the paper's selector as Fig. 3 has it, and as the
#: missions' files run it (``team.low_overlap = "data_association"``, beyond the paper)
TEAM = {"paper": {"strategy": "paper", "low_overlap": "inter_robot",
                  "transform_covariance": "relative"},
        "verified": {"strategy": "paper", "low_overlap": "data_association"},
        "fused": {"strategy": "fused"}, "data_association": {"strategy": "data_association"},
        "inter_robot": {"strategy": "inter_robot"}}
PAPER = {
    "two_robots.toml": ("section VI.A", {
        1: "overlap 2, inter-robot; T = (39.0889, -39.4249, -0.0013)",
        2: "overlap 13, data association; T = (41.1119, -39.2071, 0)"}),
    "four_robots.toml": ("section VI.B", {
        1: "robot 2: overlap 14, data association",
        2: "robot 3: overlap 5, inter-robot; T = (36.8141, 41.6536, 0.1097)",
        3: "robot 4: overlap 19, data association; T = (40.7603, -40.4778, 0)"}),
}


def _one(args: tuple[str, int, str]) -> dict[str, object]:
    from mrslam.io.scenario import load_scenario
    from mrslam.team import run_mission

    cfg, seed, strategy = args
    r = run_mission(load_scenario(REPO / "configs" / cfg,
                                  {"seed": seed, "team": TEAM[strategy]}))
    return {
        "seed": seed, "strategy": strategy,
        "rendezvous": [(rv.overlap, rv.overlap_true, rv.method, rv.error.tolist(),
                        rv.T.tolist(),
                        bool(rv.alternatives.get("data_association", {}).get("success")))
                       for rv in r.rendezvous],
        "gm_rmse": r.global_map_error().get("landmark_rmse_m", float("nan")),
    }


def run(seeds: int = 20, config: str = "two_robots.toml") -> tuple[list[dict[str, object]],
                                                                   list[dict[str, object]]]:
    jobs = [(config, s, st) for st in STRATEGIES for s in range(seeds)]
    with ProcessPoolExecutor(max_workers=os.cpu_count() or 1) as ex:
        runs = list(ex.map(_one, jobs))
    n_rv = max(len(x["rendezvous"]) for x in runs)  # type: ignore[arg-type]
    rv_rows = []
    for k in range(n_rv):
        paper = [x for x in runs if x["strategy"] == "paper" and len(x["rendezvous"]) > k]
        ov = [x["rendezvous"][k][0] for x in paper]  # type: ignore[index]
        ovt = [x["rendezvous"][k][1] for x in paper]  # type: ignore[index]
        picks = [x["rendezvous"][k][2] for x in paper]  # type: ignore[index]
        row: dict[str, object] = {
            "rendezvous": k + 1,
            "median errors over": f"{len(paper)} seeds",
            "overlap (median, range)": f"{np.median(ov):.0f} ({min(ov)}-{max(ov)})",
            "true overlap": f"{np.median(ovt):.0f}",
            "selector picks": ", ".join(f"{m}: {picks.count(m)}" for m in sorted(set(picks))),
        }
        for st in STRATEGIES:
            errs = np.array([x["rendezvous"][k][3] for x in runs  # type: ignore[index]
                             if x["strategy"] == st and len(x["rendezvous"]) > k])
            med = np.median(errs, axis=0)
            row[f"{LABELS[st]}: \\|dx\\|, \\|dy\\| [m], \\|dθ\\| [rad]"] = (
                f"{med[0]:.3f}, {med[1]:.3f}, {med[2]:.4f}")
        da_ok = [x["rendezvous"][k][5] for x in paper]  # type: ignore[index]
        row["RANSAC succeeded"] = f"{sum(da_ok)}/{len(da_ok)}"
        section, values = PAPER.get(config, ("paper", {}))
        row[f"paper ({section})"] = values.get(k + 1, "")
        rv_rows.append(row)
    gm_rows = []
    for st in STRATEGIES:
        v = np.array([x["gm_rmse"] for x in runs if x["strategy"] == st], dtype=float)
        gm_rows.append({"alignment": LABELS[st], "seeds": len(v),
                        "global-map landmark RMS [m] median": f"{np.median(v):.3f}",
                        "mean ± sd": f"{np.mean(v):.3f} ± {np.std(v):.3f}"})
    return rv_rows, gm_rows


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from bench_fastslam import markdown

    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--config", default="two_robots.toml")
    a = ap.parse_args()
    rv, gm = run(a.seeds, a.config)
    print(markdown(rv))
    print()
    print(markdown(gm))
