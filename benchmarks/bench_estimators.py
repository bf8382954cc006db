"""FastSLAM 2.0 (100 and 1,000 particles) against the GTSAM smoother, same logs, same seeds.

Scenarios: configs/webmap.toml (one robot), configs/two_robots.toml and configs/four_robots.toml
(whole missions: the global map in the leader's frame), MRCLAM dataset 6 (first ``until_s``
seconds, or all of it with ``--mrclam-until all``; all five robots). Per run: ATE after the
SE(2) fit and the pose RMSE in the robot's own frame (mean over robots), the map's landmark RMSE
and mean landmark NEES in its own frame and after the SE(2) fit to the truth, wall and CPU time.
Cells report the median over seeds and the 25-75 % range.

Two findings are derived from the same runs: which estimator meets the default-estimator targets
on the two missions (:func:`decision`, checked against what ``configs/two_robots.toml`` and
``configs/four_robots.toml`` set), and how long each estimator's pose NEES on webmap stays inside
the chi-square band (:func:`consistency`).

``python benchmarks/bench_estimators.py [--seeds 20] [--scenarios two_robots,four_robots]
[--estimators fastslam-100,smoother] [--mrclam-until 300|all] [--workers 2] [--json out.json]``
prints Markdown; ``run()`` returns the summary rows and every run.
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
        "landmark_nees_aligned_mean", "landmark_nees_mean", "wall_s", "cpu_s")
#: the issue's 20 seeds per cell, every cell, MRCLAM 6's first 300 s (the smoother is
#: deterministic there: one run)
DEFAULT_SEEDS = 20
DEFAULT_MRCLAM_UNTIL_S = 300.0
#: the default estimator's targets on the two missions (issue 16): median mean landmark NEES of
#: the global map <= 6 in the leader's frame and after alignment; aligned map RMSE no worse than
#: FastSLAM's 0.20-0.30 m measured when the issue was filed
TARGET_NEES = 6.0
TARGET_RMSE_ALIGNED_M = 0.30
DECISION_SCENARIOS = ("two_robots", "four_robots")
DECISION_ESTIMATORS = ("fastslam-100", "smoother")


def _map_keys(m: dict[str, object]) -> dict[str, float]:
    return {k: float(m.get(k, float("nan"))) for k in  # type: ignore[arg-type]
            ("landmark_rmse_aligned_m", "landmark_rmse_m", "landmark_nees_aligned_mean",
             "landmark_nees_mean")}


def _one(args: tuple[str, str, int, float | None]) -> dict[str, object]:
    scenario, label, seed, until_s = args
    kind, particles = ESTIMATORS[label]
    t0, c0 = time.perf_counter(), time.process_time()
    out: dict[str, object] = {"scenario": scenario, "estimator": label, "seed": seed}
    try:
        if scenario == "mrclam6":
            from mrslam.config import RealDataConfig
            from mrslam.experiments.mrclam import run_mrclam
            from mrslam.io.mrclam import load_mrclam
            from mrslam.scoring import score
            from mrslam.settings import data_dir

            ds = load_mrclam(data_dir() / "mrclam" / "MRCLAM_Dataset6")
            r = run_mrclam(ds, RealDataConfig(particles=particles, seed=seed, until_s=until_s,
                                            estimator=kind))  # type: ignore[arg-type]
            m = score(r, r.truth)
            robots = m["robots"].values()  # type: ignore[union-attr]
            out.update(_map_keys(m["global_map"]))  # type: ignore[arg-type]
        else:
            from mrslam.io.scenario import load_scenario

            scn = load_scenario(REPO / "configs" / f"{scenario}.toml",
                                {"seed": seed,
                                 "filter": {"estimator": kind, "particles": particles}})
            if scenario == "webmap":
                from mrslam.experiments.simulate import run_simulation

                rr = run_simulation(scn).robots[1]
                rm = rr.metrics()
                robots = [rm]
                out["scan_times_s"] = rr.scan_times_s.tolist()
                out["pose_nees"] = rr.nees.tolist()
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
           until_s: float | None) -> list[tuple[str, str, int, float | None]]:
    jobs = []
    for sc in scenarios:
        for est in estimators:
            n = 1 if sc == "mrclam6" and est == "smoother" else seeds  # deterministic
            jobs += [(sc, est, s, until_s) for s in range(n)]
    # the longest first, so that the last worker does not run alone at the end
    cost = {"fastslam-1000": 3, "smoother": 2, "fastslam-100": 1}
    return sorted(jobs, key=lambda j: -(cost.get(j[1], 1) * (2 if j[0] == "mrclam6" else 1)))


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
        until_s: float | None = DEFAULT_MRCLAM_UNTIL_S,
        workers: int | None = None) -> tuple[list[dict[str, object]], list[dict[str, object]]]:
    """Run the cells in ``workers`` processes (default: one per core); returns (summary rows,
    every run)."""
    jobs = _cells(scenarios, estimators, seeds, until_s)
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as ex:
        runs = list(ex.map(_one, jobs))
    return summarise(runs), runs


def configured_default() -> dict[str, str]:
    """The estimator each mission's scenario file sets (what ``make run`` uses)."""
    from mrslam.io.scenario import load_scenario

    return {sc: load_scenario(REPO / "configs" / f"{sc}.toml").config.filter.estimator
            for sc in DECISION_SCENARIOS}


def decision(runs: list[dict[str, object]]) -> tuple[str | None, str]:
    """The default estimator the runs support, and the Markdown that says why.

    An estimator meets a mission's targets when, over its seeds, the median mean landmark NEES
    of the global map is <= ``TARGET_NEES`` in the leader's frame and after alignment and the
    median aligned map RMSE is <= ``TARGET_RMSE_ALIGNED_M``. The pick is the estimator meeting
    the most targets over both missions, then the lower worst median NEES.
    """
    lines = ["| scenario | estimator | seeds | median NEES (leader's frame) | median NEES "
             "(aligned) | median map RMSE aligned [m] | median wall [s] | targets met |",
             "|---|---|---|---|---|---|---|---|"]
    met: dict[str, int] = {}
    checked: dict[str, int] = {}
    worst: dict[str, float] = {}
    for est in DECISION_ESTIMATORS:
        for sc in DECISION_SCENARIOS:
            ok = [r for r in runs if r["scenario"] == sc and r["estimator"] == est
                  and "error" not in r]
            if not ok:
                continue
            med = {k: float(np.median([float(r[k]) for r in ok]))  # type: ignore[arg-type]
                   for k in ("landmark_nees_mean", "landmark_nees_aligned_mean",
                             "landmark_rmse_aligned_m", "wall_s")}
            checks = (med["landmark_nees_mean"] <= TARGET_NEES,
                      med["landmark_nees_aligned_mean"] <= TARGET_NEES,
                      med["landmark_rmse_aligned_m"] <= TARGET_RMSE_ALIGNED_M)
            met[est] = met.get(est, 0) + sum(checks)
            checked[est] = checked.get(est, 0) + len(checks)
            worst[est] = max(worst.get(est, 0.0), med["landmark_nees_mean"],
                             med["landmark_nees_aligned_mean"])
            marks = ", ".join(f"{name} {'yes' if c else 'NO'}" for name, c in
                              zip(("NEES", "NEES aligned", "RMSE"), checks, strict=True))
            lines.append(f"| {sc} | {est} | {len(ok)} | {med['landmark_nees_mean']:.3g} | "
                         f"{med['landmark_nees_aligned_mean']:.3g} | "
                         f"{med['landmark_rmse_aligned_m']:.3f} | {med['wall_s']:.2f} | "
                         f"{marks} |")
    if not met:
        return None, "No mission runs: no decision."
    best = max(met, key=lambda e: (met[e], -worst[e]))
    pick = ESTIMATORS[best][0]
    if met[best] == checked[best]:
        verdict = f"`{best}` meets every target it was measured on."
    else:
        verdict = (f"No estimator meets every target: `{best}` meets {met[best]} of "
                   f"{checked[best]} (" + ", ".join(
                       f"`{e}` {met[e]} of {checked[e]}" for e in met if e != best)
                   + "), so it is the better default, not a consistent one.")
    conf = configured_default()
    agree = all(v == pick for v in conf.values())
    lines += ["", f"Targets: median NEES <= {TARGET_NEES:g} both ways, median aligned map RMSE "
              f"<= {TARGET_RMSE_ALIGNED_M:.2f} m. {verdict} `filter.estimator` in the scenario "
              "files: " + ", ".join(f"{k}.toml `{v}`" for k, v in conf.items()) + " ("
              + ("as measured)." if agree else f"**not what the measurement picks: `{pick}`**).")]
    return pick, "\n".join(lines)


def consistency(runs: list[dict[str, object]]) -> str:
    """Markdown: per estimator, how long the mean pose NEES over the webmap seeds stays inside
    the two-sided 95 % chi-square band (3 dof; moving average over 5 scans), with the final
    map's median landmark NEES."""
    from mrslam.experiments.consistency import inside_until
    from mrslam.scoring.metrics import nees_band

    lines = ["| estimator | seeds | pose NEES inside the band until [s] (of) | scans inside | "
             "median final landmark NEES (own frame) |", "|---|---|---|---|---|"]
    for est in ESTIMATORS:
        ok = [r for r in runs if r["scenario"] == "webmap" and r["estimator"] == est
              and "error" not in r and "pose_nees" in r]
        if len(ok) < 2:
            continue
        n = min(len(r["pose_nees"]) for r in ok)  # type: ignore[arg-type]
        t = np.asarray(ok[0]["scan_times_s"], dtype=float)[:n]  # type: ignore[arg-type]
        y = np.mean([np.asarray(r["pose_nees"], dtype=float)[:n]  # type: ignore[arg-type]
                     for r in ok], axis=0)
        band = nees_band(3, len(ok))
        inside = float(np.mean((y >= band[0]) & (y <= band[1])))
        lm = float(np.median([float(r["landmark_nees_mean"]) for r in ok]))  # type: ignore[arg-type]
        lines.append(f"| {est} | {len(ok)} | {inside_until(t, y, band):.0f} ({t[-1]:.0f}) | "
                     f"{inside:.0%} | {lm:.3g} |")
    return "\n".join(lines)


def report(rows: list[dict[str, object]], runs: list[dict[str, object]], seeds: int,
           until_s: float | None, workers: int, elapsed_s: float) -> str:
    """The Markdown of a run: the side-by-side table, the default-estimator decision and the
    webmap consistency table (each only when its cells were run)."""
    from bench_fastslam import markdown

    fails = sorted({f"{r['scenario']} {r['estimator']} seed {r['seed']}: {r['error']}"
                    for r in runs if "error" in r})
    cpu = float(np.sum([float(r["cpu_s"]) for r in runs]))  # type: ignore[arg-type]
    lines = [
        f"`python benchmarks/bench_estimators.py --seeds {seeds} --mrclam-until "
        f"{'all' if until_s is None else f'{until_s:g}'}` "
        f"({len(runs)} runs in {workers} worker processes: {elapsed_s / 60:.1f} min wall, "
        f"{cpu / 60:.1f} min CPU; the smoother is deterministic on MRCLAM 6, one run). Median "
        "over seeds (25-75 %). Maps: webmap the robot's map, the missions and MRCLAM the "
        "leader's global map. `aligned`: after the least-squares SE(2) fit (Umeyama, no scale) "
        "to the truth (MRCLAM: the surveyed landmarks). NEES: mean over the map's landmarks "
        "(2 dof; an honest estimator gives about 2). wall_s: one run's wall time while the "
        "other workers run.", "", markdown(rows)]
    if fails:
        lines += ["", "Failed runs: " + "; ".join(fails)]
    if any(r["scenario"] in DECISION_SCENARIOS for r in runs):
        lines += ["", "### Which estimator `make run` uses", "", decision(runs)[1]]
    table = consistency(runs)
    if table.count("\n") > 1:
        lines += ["", "### How long each estimator stays consistent (webmap)", "",
                  "Mean pose NEES over the seeds at every scan against the two-sided 95 % "
                  "chi-square band (3 dof; the first time its 5-scan moving average exceeds "
                  "the upper bound), same runs as above:", "", table]
    return "\n".join(lines)


def markdown_report(seeds: int = DEFAULT_SEEDS,
                    until_s: float | None = DEFAULT_MRCLAM_UNTIL_S,
                    workers: int | None = None) -> str:
    """Run every cell and return the Markdown (``make bench``'s section)."""
    n = workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    rows, runs = run(seeds, until_s=until_s, workers=n)
    return report(rows, runs, seeds, until_s, n, time.perf_counter() - t0)


def main() -> None:
    import sys

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, help="seeds per cell")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--estimators", default=",".join(ESTIMATORS))
    ap.add_argument("--mrclam-until", default=f"{DEFAULT_MRCLAM_UNTIL_S:g}",
                    help="MRCLAM 6: process the first this many seconds ('all': the whole log)")
    ap.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    ap.add_argument("--json", type=Path, default=None, help="also write every run here")
    a = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    for name, allowed in ((a.scenarios, SCENARIOS), (a.estimators, tuple(ESTIMATORS))):
        bad = [x for x in name.split(",") if x not in allowed]
        if bad:
            sys.exit(f"unknown {bad}: choose from {', '.join(allowed)}")
    try:
        until = None if a.mrclam_until == "all" else float(a.mrclam_until)
    except ValueError:
        sys.exit(f"--mrclam-until: seconds or 'all', got {a.mrclam_until!r}")
    n = a.workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    rows, runs = run(a.seeds, tuple(a.scenarios.split(",")), tuple(a.estimators.split(",")),
                     until, n)
    elapsed = time.perf_counter() - t0
    if a.json is not None:
        a.json.write_text(json.dumps({"rows": rows, "runs": runs}, indent=1))
    print(report(rows, runs, a.seeds, until, n, elapsed))


if __name__ == "__main__":
    main()
