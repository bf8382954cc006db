"""Multi-robot SLAM on the real MRCLAM datasets 6 and 1 (five robots, ~15 min each), with the
default estimator (the smoother with the joint global map) and with FastSLAM 2.0.

Rows: per robot the trajectory error (ATE: RMS position error after the best SE(2) alignment)
of the estimator and of raw odometry dead reckoning, and the map RMSE in the robot's own frame;
the global map's landmark RMS error vs Landmark_Groundtruth.dat in the leader's frame; per
encounter the transform error of each method (selected, data association, inter-robot, fused,
geometry-only RANSAC); the wall time against the recorded duration (target: 20x faster).
Dataset 1 has no robot ground truth: its rows give the map scores only.

    python benchmarks/bench_mrclam.py             # prints Markdown tables
    from bench_mrclam import run; rows = run()    # rows as dicts
"""

from __future__ import annotations

import math
import time

from mrslam.config import RealDataConfig
from mrslam.experiments.mrclam import run_mrclam
from mrslam.io.mrclam import load_mrclam
from mrslam.scoring import score
from mrslam.settings import data_dir

METHODS = ("selected", "data_association", "inter_robot", "fused", "data_association_geometric")


def _err(e: object) -> str:
    if not isinstance(e, list):
        return "-"
    return f"{math.hypot(e[0], e[1]):.2f} m / {math.degrees(e[2]):.1f}°"


def run(particles: int = 100, until_s: float | None = None, seed: int = 0,
        estimator: str = "smoother", dataset: int = 6) -> list[dict]:
    """Benchmark rows (``kind`` = robot, global_map, encounter or timing)."""
    folder = data_dir() / "mrclam" / f"MRCLAM_Dataset{dataset}"
    t0 = time.perf_counter()
    ds = load_mrclam(folder)
    t_load = time.perf_counter() - t0
    res = run_mrclam(ds, RealDataConfig(particles=particles, until_s=until_s, seed=seed,
                                      estimator=estimator))  # type: ignore[arg-type]
    m = score(res, res.truth)
    rows: list[dict] = []
    for rid, rm in m["robots"].items():  # type: ignore[union-attr]
        rows.append({"kind": "robot", "robot": rid, "ate_rmse_m": rm.get("ate_rmse_m"),
                     "odometry_ate_rmse_m": rm.get("odometry_ate_rmse_m"),
                     "map_rmse_m": rm["map"].get("landmark_rmse_m"),
                     "map_rmse_aligned_m": rm["map"].get("landmark_rmse_aligned_m"),
                     "landmarks": rm["map"]["landmarks"], "scans": rm["scans"]})
    gm = m["global_map"]
    rows.append({"kind": "global_map", "landmarks": gm["landmarks"],  # type: ignore[index]
                 "landmark_rmse_m": gm.get("landmark_rmse_m"),  # type: ignore[union-attr]
                 "landmark_rmse_aligned_m": gm.get("landmark_rmse_aligned_m"),  # type: ignore[union-attr]
                 "landmark_nees_aligned_mean": gm.get(  # type: ignore[union-attr]
                     "landmark_nees_aligned_mean"),
                 "landmark_nees_mean": gm.get("landmark_nees_mean"),  # type: ignore[union-attr]
                 "duplicates": gm.get("duplicates"),  # type: ignore[union-attr]
                 "robots_merged": gm.get("robots_merged")})  # type: ignore[union-attr]
    for e in res.arrivals:
        d = e.to_dict()
        row = {"kind": "encounter", "index": e.index + 1, "time_s": d["time_s"],
               "source": "encounter" if e.encounter is not None else "map message",
               "follower": e.follower_id, "overlap": e.overlap, "method": e.method,
               "accepted": e.accepted, "selected": d["error_abs"]}
        for k in METHODS[1:]:
            row[k] = e.alternatives.get(k, {}).get("error_abs")
        rows.append(row)
    rows.append({"kind": "timing", "wall_s": res.wall_s, "load_s": t_load,
                 "recorded_s": res.recorded_s, "speedup": res.recorded_s / res.wall_s,
                 "particles": particles, "estimator": estimator})
    return rows


def markdown_report() -> str:
    """The whole benchmark as Markdown (tables and the timing line)."""
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        main()
    return buf.getvalue().strip()


NAMES = {"smoother": "the smoother (default: joint global map, inflated landmark noise)",
         "fastslam": "FastSLAM 2.0 (100 particles, default: equal-weight covariance "
                     "intersection of the robots' maps)"}


def _tables(rows: list[dict]) -> None:
    est = next(r for r in rows if r["kind"] == "timing")["estimator"]
    print(f"### Dataset 6, {NAMES[est]}\n")
    print("| robot | ATE estimator [m] | ATE odometry [m] | map RMSE own frame [m] "
          "| map RMSE aligned [m] | landmarks | scans |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        if r["kind"] == "robot":
            print(f"| {r['robot']} | {r['ate_rmse_m']:.3f} | {r['odometry_ate_rmse_m']:.3f} | "
                  f"{r['map_rmse_m']:.3f} | {r['map_rmse_aligned_m']:.3f} | {r['landmarks']} | "
                  f"{r['scans']} |")
    g = next(r for r in rows if r["kind"] == "global_map")
    print(f"\nGlobal map: {g['landmarks']} landmarks, {g['duplicates']} duplicates, robots "
          f"{g['robots_merged']} merged; RMSE {g['landmark_rmse_aligned_m']:.3f} m after an "
          f"SE(2) fit to Landmark_Groundtruth.dat (target 0.05 m), mean NEES "
          f"{g['landmark_nees_aligned_mean']:.1f} (target 1 to 4); {g['landmark_rmse_m']:.3f} m in "
          f"the leader's frame\n")
    print("| # | t [s] | source | follower | overlap | selected method | accepted | "
          + " | ".join(f"{k} error" for k in METHODS) + " |")
    print("|---|---|---|---|---|---|---|" + "---|" * len(METHODS))
    for r in rows:
        if r["kind"] == "encounter":
            print(f"| {r['index']} | {r['time_s']:.1f} | {r['source']} | {r['follower']} | "
                  f"{r['overlap']} | {r['method']} | {r['accepted']} | "
                  + " | ".join(_err(r[k]) for k in METHODS) + " |")
    t = next(r for r in rows if r["kind"] == "timing")
    print(f"\nWall time {t['wall_s']:.1f} s (+ {t['load_s']:.1f} s loading) for "
          f"{t['recorded_s']:.0f} s of data: {t['speedup']:.0f}x faster than real time "
          f"(target 20x).\n")


def main() -> None:
    summary = []
    for est in ("smoother", "fastslam"):
        for dataset in (6, 1):
            rows = run(estimator=est, dataset=dataset)
            if dataset == 6:
                _tables(rows)
            g = next(r for r in rows if r["kind"] == "global_map")
            t = next(r for r in rows if r["kind"] == "timing")
            summary.append((est, dataset, g, t))
    print("### Both datasets: global map against Landmark_Groundtruth.dat (targets: RMSE <= "
          "0.05 m, mean NEES in [1, 4] after the fit and in the leader's frame (dataset 1 has "
          "no robot ground truth, so no leader frame), 0 duplicates)\n")
    print("| estimator | dataset | RMSE aligned [m] | NEES aligned | NEES leader frame "
          "| duplicates | robots merged | x real time |")
    print("|---|---|---|---|---|---|---|---|")
    for est, dataset, g, t in summary:
        lead = g.get("landmark_nees_mean")
        print(f"| {est} | {dataset} | {g['landmark_rmse_aligned_m']:.3f} | "
              f"{g['landmark_nees_aligned_mean']:.2f} | "
              f"{'-' if lead is None else f'{lead:.2f}'} | {g['duplicates']} | "
              f"{', '.join(str(r) for r in g['robots_merged'])} | {t['speedup']:.0f} |")


if __name__ == "__main__":
    main()
