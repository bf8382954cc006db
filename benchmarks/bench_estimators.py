"""FastSLAM 2.0 (100 and 1,000 particles) against the GTSAM smoother, same logs, same seeds.

Scenarios: configs/webmap.toml (one robot), configs/two_robots.toml and configs/four_robots.toml
(whole missions: the global map in the leader's frame), MRCLAM dataset 6 (first ``until_s``
seconds, all five robots). Per run: ATE after the SE(2) fit and the pose RMSE in the robot's own
frame (mean over robots), the map's landmark RMSE and mean landmark NEES in its own frame and after
the SE(2) fit to the truth, wall time. Cells report the median over seeds and the 25-75 % range.

``python benchmarks/bench_estimators.py [--seeds 20] [--scenarios two_robots,four_robots]
[--estimators fastslam-100,smoother] [--mrclam-until 300] [--json out.json]`` prints Markdown;
``run()`` returns the summary rows.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
ESTIMATORS = {"fastslam-100": ("fastslam", 100), "fastslam-1000": ("fastslam", 1000),
              "smoother": ("smoother", 100)}
SCENARIOS = ("webmap", "two_robots", "four_robots", "mrclam6")
KEYS = ("ate_rmse_m", "pose_rmse_m", "landmark_rmse_aligned_m", "landmark_rmse_m",
        "landmark_nees_aligned_mean", "landmark_nees_mean", "wall_s")
#: the default ``make bench`` cells: 3 seeds of every simulated cell (FastSLAM 1,000 only on
#: webmap and two_robots) and MRCLAM 6's first 300 s; about 5 minutes on 2 idle cores
DEFAULT_SEEDS = 3
DEFAULT_MRCLAM_UNTIL_S = 300.0


def _map_keys(m: dict[str, object]) -> dict[str, float]:
    return {k: float(m.get(k, float("nan"))) for k in  # type: ignore[arg-type]
            ("landmark_rmse_aligned_m", "landmark_rmse_m", "landmark_nees_aligned_mean",
             "landmark_nees_mean")}


def _one(args: tuple[str, str, int, float]) -> dict[str, object]:
    scenario, label, seed, until_s = args
    kind, particles = ESTIMATORS[label]
    t0, c0 = time.perf_counter(), time.process_time()
    out: dict[str, object] = {"scenario": scenario, "estimator": label, "seed": seed}
    try:
        if scenario == "mrclam6":
            from mrslam.experiments.mrclam import MrclamConfig, run_mrclam
            from mrslam.io.mrclam import load_mrclam
            from mrslam.settings import data_dir

            ds = load_mrclam(data_dir() / "mrclam" / "MRCLAM_Dataset6")
            r = run_mrclam(ds, MrclamConfig(particles=particles, seed=seed, until_s=until_s,
                                            estimator=kind))  # type: ignore[arg-type]
            m = r.metrics()
            robots = m["robots"].values()  # type: ignore[union-attr]
            out.update(_map_keys(m["global_map"]))  # type: ignore[arg-type]
        else:
            from mrslam.io.scenario import load_scenario

            scn = load_scenario(REPO / "configs" / f"{scenario}.toml",
                                {"seed": seed,
                                 "filter": {"estimator": kind, "particles": particles}})
            if scenario == "webmap":
                from mrslam.experiments.simulate import run_simulation

                rm = run_simulation(scn).robots[1].metrics()
                robots = [rm]
                out.update(_map_keys(rm))  # type: ignore[arg-type]
            else:
                from mrslam.team import run_mission

                m = run_mission(scn).metrics()
                robots = m["robots"].values()  # type: ignore[union-attr]
                out.update(_map_keys(m["global_map"]))  # type: ignore[arg-type]
        for k in ("ate_rmse_m", "pose_rmse_m"):
            out[k] = float(np.mean([float(r[k]) for r in robots]))  # type: ignore[index]
    except Exception as exc:  # a failed run is a result of the benchmark, not its end
        out["error"] = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0][:80]}"
    out["wall_s"] = time.perf_counter() - t0
    out["cpu_s"] = time.process_time() - c0
    return out


def _cells(scenarios: tuple[str, ...], estimators: tuple[str, ...], seeds: int,
           until_s: float, full: bool) -> list[tuple[str, str, int, float]]:
    jobs = []
    for sc in scenarios:
        for est in estimators:
            if not full and est == "fastslam-1000" and sc in ("four_robots", "mrclam6"):
                continue
            n = 1 if sc == "mrclam6" and est == "smoother" else seeds  # deterministic
            jobs += [(sc, est, s, until_s) for s in range(n)]
    return jobs


def _fmt(v: list[float]) -> str:
    a = np.asarray([x for x in v if np.isfinite(x)])
    if a.size == 0:
        return "-"
    med = float(np.median(a))
    if a.size < 3:
        return f"{med:.3g}"
    q1, q3 = np.percentile(a, [25, 75])
    return f"{med:.3g} ({q1:.3g}-{q3:.3g})"


def summarise(runs: list[dict[str, object]]) -> list[dict[str, object]]:
    rows = []
    cells = sorted({(str(r["scenario"]), str(r["estimator"])) for r in runs},
                   key=lambda c: (SCENARIOS.index(c[0]), list(ESTIMATORS).index(c[1])))
    for sc, est in cells:
        rs = [r for r in runs if r["scenario"] == sc and r["estimator"] == est]
        ok = [r for r in rs if "error" not in r]
        row: dict[str, object] = {"scenario": sc, "estimator": est,
                                  "runs (failed)": f"{len(rs)} ({len(rs) - len(ok)})"}
        for k in KEYS:
            row[k] = _fmt([float(r[k]) for r in ok])  # type: ignore[arg-type]
        nees = [max(float(r["landmark_nees_mean"]), float(r["landmark_nees_aligned_mean"]))
                for r in ok]  # type: ignore[arg-type]
        row["NEES <= 6 both"] = f"{np.mean(np.asarray(nees) <= 6.0):.0%}" if ok else "-"
        rows.append(row)
    return rows


def run(seeds: int = DEFAULT_SEEDS, scenarios: tuple[str, ...] = SCENARIOS,
        estimators: tuple[str, ...] = tuple(ESTIMATORS),
        until_s: float = DEFAULT_MRCLAM_UNTIL_S, full: bool = False,
        workers: int | None = None) -> tuple[list[dict[str, object]], list[dict[str, object]]]:
    """Run the cells; returns (summary rows, every run)."""
    jobs = _cells(scenarios, estimators, seeds, until_s, full)
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as ex:
        runs = list(ex.map(_one, jobs))
    return summarise(runs), runs


def markdown_report(seeds: int = DEFAULT_SEEDS) -> str:
    from bench_fastslam import markdown

    rows, runs = run(seeds)
    fails = sorted({str(r["error"]) for r in runs if "error" in r})
    lines = [
        f"`python benchmarks/bench_estimators.py --seeds {seeds}` (MRCLAM 6: first "
        f"{DEFAULT_MRCLAM_UNTIL_S:.0f} s; the smoother is deterministic there, one run; "
        "FastSLAM 1,000 only on webmap and two_robots unless `--full`). Median over seeds "
        "(25-75 %). Maps: webmap the robot's map, the missions and MRCLAM the leader's global "
        "map. `aligned`: after the least-squares SE(2) fit (Umeyama, no scale) to the truth. "
        "NEES: mean over the map's landmarks (2 dof; an honest estimator gives about 2).", "",
        markdown(rows)]
    if fails:
        lines += ["", "Failed runs: " + "; ".join(fails)]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=DEFAULT_SEEDS)
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--estimators", default=",".join(ESTIMATORS))
    ap.add_argument("--mrclam-until", type=float, default=DEFAULT_MRCLAM_UNTIL_S)
    ap.add_argument("--full", action="store_true", help="FastSLAM 1,000 on every scenario")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--json", type=Path, default=None, help="also write every run here")
    a = ap.parse_args()
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_fastslam import markdown

    rows, runs = run(a.seeds, tuple(a.scenarios.split(",")), tuple(a.estimators.split(",")),
                     a.mrclam_until, a.full, a.workers)
    if a.json is not None:
        a.json.write_text(json.dumps({"rows": rows, "runs": runs}, indent=1))
    print(markdown(rows))
    for r in runs:
        if "error" in r:
            print(f"failed: {r['scenario']} {r['estimator']} seed {r['seed']}: {r['error']}")


if __name__ == "__main__":
    main()
