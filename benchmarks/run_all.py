"""Run every benchmark and write BENCHMARKS.md (``make bench``)."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from bench_fastslam import markdown  # noqa: E402


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    return (f"{cpu}, {os.cpu_count()} cores{mem}; Python {platform.python_version()}, "
            f"NumPy {np.__version__}, {platform.system()} {platform.release()}")


def accuracy_rows() -> list[dict[str, object]]:
    from mrslam.experiments.simulate import run_robot
    from mrslam.io.scenario import load_scenario
    from mrslam.sim.scenario import simulate_robot

    rows = []
    for cfg in ("webmap.toml", "uniform200.toml"):
        for assoc in ("known", "unknown"):
            vals = []
            for seed in range(5):
                scn = load_scenario(REPO / "configs" / cfg,
                                    {"seed": seed, "filter": {"association": assoc}})
                vals.append(run_robot(scn, simulate_robot(scn, 1)).metrics())
            rows.append({
                "scenario": cfg, "association": assoc, "seeds": 5,
                "pose_rmse_m (mean ± sd)": f"{np.mean([v['pose_rmse_m'] for v in vals]):.2f} ± "
                                           f"{np.std([v['pose_rmse_m'] for v in vals]):.2f}",
                "landmark_rmse_m": f"{np.mean([v['landmark_rmse_m'] for v in vals]):.2f} ± "
                                   f"{np.std([v['landmark_rmse_m'] for v in vals]):.2f}",
                "landmarks seen": f"{np.mean([v['landmarks_seen'] for v in vals]):.1f}",
                "duplicated": f"{np.mean([v['landmarks_duplicated'] for v in vals]):.1f}",
                "missing": f"{np.mean([v['landmarks_missing'] for v in vals]):.1f}",
            })
    return rows


def consistency_section(seeds: int) -> str:
    from mrslam.experiments.consistency import run_consistency

    out = REPO / "docs" / "figures"
    res = run_consistency(REPO / "configs" / "webmap.toml", ["known", "unknown"], seeds)
    from mrslam.io.results import save_figure
    from mrslam.viz.figures import nees_figure

    out.mkdir(parents=True, exist_ok=True)
    save_figure(nees_figure(res.times_s, res.curves, res.band, seeds,
                            f"webmap: mean pose NEES, {seeds} runs, M = 100"),
                out / "nees_webmap.png")
    s = res.summary()
    lines = [f"`mrslam experiment consistency configs/webmap.toml --seeds {seeds}`; band "
             f"[{res.band[0]:.2f}, {res.band[1]:.2f}] (two-sided 95%, 3 dof x {seeds} runs).", "",
             "| association | inside the band until [s] | scans inside | pose RMSE [m] | "
             "landmarks duplicated |", "|---|---|---|---|---|"]
    for mode, v in s["modes"].items():  # type: ignore[union-attr]
        lines.append(f"| {mode} | {v['inside_until_s']:.1f} | {100 * v['fraction_inside']:.0f}% | "
                     f"{v['pose_rmse_m_mean']:.2f} | {v['landmarks_duplicated_mean']:.1f} |")
    lines += ["", "![NEES](docs/figures/nees_webmap.png)"]
    return "\n".join(lines)


def mission_section(seeds: int) -> str:
    import bench_mission

    rv, gm = bench_mission.run(seeds, "two_robots.toml")
    rv4, gm4 = bench_mission.run(seeds, "four_robots.toml")
    return "\n".join([
        "## Leader/follower missions (sections VI.A and VI.B)", "",
        f"`python benchmarks/bench_mission.py --seeds {seeds}`: every seed runs the whole mission "
        "once per alignment strategy (the Fig. 3 selector, the fused estimate, and each method "
        "alone). Errors are against the true transform between the robots' frames; the paper's "
        "values are its single run.", "",
        "### configs/two_robots.toml (section VI.A)", "", markdown(rv), "", markdown(gm), "",
        "### configs/four_robots.toml (section VI.B: paper overlaps 14, 5, 19 -> data "
        "association, inter-robot, data association)", "", markdown(rv4), "", markdown(gm4)])


#: the mission seeds of the closed-loop planning experiment (issue 25 measures seeds 1-5)
PLANNING_SEEDS = (1, 2, 3, 4, 5)


def planning_section(pairs: int) -> str:
    import tempfile

    from mrslam.experiments.planning import MODES, PAIRS_OF, run_planning_experiment
    from mrslam.io.folders import read_mission_folder, write_run
    from mrslam.io.results import save_figure
    from mrslam.io.scenario import load_scenario
    from mrslam.team import run_mission
    from mrslam.viz.figures import planning_experiment_figure

    tables = []
    out = REPO / "docs" / "figures"
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        dirs: dict[int, list[str]] = {}
        for seed in PLANNING_SEEDS:
            for cfg in ("two_robots.toml", "four_robots.toml"):
                d = Path(tmp) / f"{cfg.removesuffix('.toml')}_{seed}"
                scn = load_scenario(REPO / "configs" / cfg, {"seed": seed})
                write_run(d, run_mission(scn).run(), "bench")
                dirs.setdefault(seed, []).append(str(d))
        first = read_mission_folder(Path(dirs[PLANNING_SEEDS[0]][0]))
        for mode in MODES:
            # closed loop (issue 25's measure) on every seed's missions, open loop on the first
            seeds = PLANNING_SEEDS if mode == "closed_loop" else PLANNING_SEEDS[:1]
            folders = [d for s in seeds for d in dirs[s]]
            exp = run_planning_experiment(folders, pairs, mode=mode)
            rows = []
            for subset in PAIRS_OF:
                rows += [{"mode": mode, "mission_seeds": ", ".join(map(str, seeds)),
                          "pairs_of": subset, "planner": k, **v}
                         for k, v in exp.summary(subset=subset).items()]
            tables.append(markdown(rows))
            if mode == "closed_loop":
                save_figure(planning_experiment_figure(exp.rows, exp.planners, first.true_xy,
                                                       first.true_widths),
                            out / "planning_experiment.png")
    return "\n".join([
        "## Path planning on the merged maps", "",
        f"`mrslam experiment planning <two_robots_S> <four_robots_S> ... --pairs {pairs} --mode "
        "MODE`: start/goal pairs uniform in the TRUE free space (sampler 'free'; 'clear' keeps "
        "to open space) on the global maps of configs/two_robots.toml and "
        "configs/four_robots.toml, mission seeds "
        f"{', '.join(map(str, PLANNING_SEEDS))} closed loop ({pairs} pairs per map) and "
        f"{PLANNING_SEEDS[0]} open loop, judged against the TRUE landmarks (bodies of radius "
        "width/2, robot radius 0.5 m). closed_loop: the robot drives in the true world "
        "with control noise, localising on the merged map (EKF) and tracking the plan (the safe "
        "planner's margins relative to the robot for the landmarks it has seen); "
        "open_loop: the plan is driven in the map's frame (the paper's reading). success_rate "
        "(the TRUE final position within 1.5 m of the true goal, no collision) is over the "
        "pairs reachable in the true world, and so are estimate_reached_rate (the robot's own "
        "stop rule) and no_path_reachable_rate; collision_rate and no_path_rate over all "
        "pairs. pairs_of: 'crowded', the pairs whose start or goal has at least 5 true "
        "landmarks within 10 m; 'unmapped_goal', those whose goal lies farther than the "
        "sensor's range (20 m) from every landmark of the merged map (the true world's parts "
        "no robot mapped: the robot arrives on its odometry and the landmarks it maps on the "
        "way), 'mapped_goal' the others.", "", *tables, "",
        "![planning](docs/figures/planning_experiment.png)"])


def tracking_section(pairs: int) -> str:
    from mrslam.experiments.tracking import run_tracking_experiment
    from mrslam.io.scenario import load_scenario

    rows = []
    for cfg in ("two_robots.toml", "four_robots.toml"):
        scn = load_scenario(REPO / "configs" / cfg)
        c = scn.config
        exp = run_tracking_experiment(scn.world, c.vehicle, c.sensor, pairs,
                                      observe_every=c.sim.observe_every)
        for part, crowded in (("all", False), ("crowded", True)):
            rows.append({"world": cfg, "pairs_of": part, **exp.summary(crowded_only=crowded)})
    return "\n".join([
        "## Tracking the plan without noise", "",
        f"`mrslam.experiments.tracking.run_tracking_experiment`, {pairs} start/goal pairs uniform "
        "in the true free space of each world (at least 30 m apart), the true landmarks as the "
        "map, the safe planner closed loop with no control or sensor noise and no initial "
        "error. tracking_deviation_m: the largest distance from a driven position to the plan "
        "that guided the robot there (pure pursuit goes on straight past a plan's end); issue "
        "25's target is 0.3 m worst. reached_rate is over the driven pairs (a pair the car "
        "cannot drive is refused, not driven); 'crowded': start or goal with at least 5 "
        "landmarks within 10 m.", "", markdown(rows)])


def _commit() -> tuple[str, bool]:
    """The short commit of the tree and whether it is clean: no edits to tracked files but the
    benchmarks' own outputs (BENCHMARKS.md, docs/figures)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO,
                             capture_output=True, text=True).stdout.strip() or "?"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":!BENCHMARKS.md", ":!docs/figures"],
                               cwd=REPO, capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?", False
    return rev, not dirty


def _sections(args: argparse.Namespace) -> list[tuple[str, Callable[[], str]]]:
    """Every section of BENCHMARKS.md in order: (key, function returning its Markdown)."""

    def fastslam() -> str:
        import bench_fastslam

        return "## FastSLAM 2.0 speed and memory\n\n" + markdown(bench_fastslam.run())

    def pythonrobotics() -> str:
        import bench_pythonrobotics

        return ("## FastSLAM 2.0 against PythonRobotics' fast_slam2 on its scenario\n\n"
                + bench_pythonrobotics.markdown_report(seeds=args.pr_seeds, steps=args.pr_steps))

    def scaling() -> str:
        import bench_scaling

        return ("## Scaling with map size (`python benchmarks/bench_scaling.py`)\n\n"
                + bench_scaling.markdown_report())

    def module(mod: str, title: str) -> Callable[[], str]:
        def section() -> str:
            return f"## {title}\n\n" + markdown(importlib.import_module(mod).run())
        return section

    def estimators() -> str:
        import bench_estimators

        return ("## Estimators: FastSLAM 2.0 against the GTSAM smoother\n\n"
                + bench_estimators.markdown_report(args.seeds))

    def fusion() -> str:
        import bench_fusion

        return ("## The global map: Kalman fusion or one joint graph (`python "
                "benchmarks/bench_fusion.py`)\n\n" + bench_fusion.markdown_report())

    def mrclam() -> str:
        import bench_mrclam

        return ("## Real data: MRCLAM dataset 6 (`python benchmarks/bench_mrclam.py`)\n\n"
                + bench_mrclam.markdown_report())

    def wait() -> str:
        import bench_wait

        return ("## Where users wait: the smoother's slope, the first run, a command's parts "
                "(`python benchmarks/bench_wait.py`)\n\n" + bench_wait.markdown_report())

    def victoria_park() -> str:
        import bench_victoria_park

        return ("## Real data without labels: Victoria Park (`python "
                "benchmarks/bench_victoria_park.py`)\n\n" + bench_victoria_park.markdown_report())

    def net() -> str:
        import bench_net

        return ("## Team messages over Zenoh on loopback (`python benchmarks/bench_net.py`)"
                "\n\n" + markdown(bench_net.run()))

    return [
        ("fastslam", fastslam),
        ("pythonrobotics", pythonrobotics),
        ("scaling", scaling),
        ("align", module("bench_align", "Alignment and merging")),
        ("planning_speed", module("bench_planning", "Path planning")),
        ("accuracy", lambda: "## Accuracy (pose and landmark RMSE)\n\n"
         + markdown(accuracy_rows())),
        ("missions", lambda: mission_section(args.seeds)),
        ("fusion", fusion),
        ("estimators", estimators),
        ("planning", lambda: planning_section(args.pairs)),
        ("tracking", lambda: tracking_section(2 * args.pairs)),
        ("consistency", lambda: "## Consistency (pose NEES)\n\n"
         + consistency_section(args.seeds)),
        ("mrclam", mrclam),
        ("victoria_park", victoria_park),
        ("wait", wait),
        ("net", net),
    ]


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def main() -> None:
    ap = argparse.ArgumentParser(description="Run every benchmark and write BENCHMARKS.md. Each "
                                 "section is kept under --cache as it finishes, so a run that "
                                 "stops can be resumed (--resume) at the same commit.")
    ap.add_argument("--out", default=str(REPO / "BENCHMARKS.md"))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--pairs", type=int, default=100)
    ap.add_argument("--pr-seeds", type=int, default=5,
                    help="full runs of PythonRobotics' scenario (each ~40 s of its filter)")
    ap.add_argument("--pr-steps", type=int, default=40,
                    help="ticks timed at M = 100 and 1,000 against PythonRobotics")
    ap.add_argument("--cache", default=str(REPO / ".bench_cache"),
                    help="folder for the finished sections (default .bench_cache)")
    ap.add_argument("--resume", action="store_true",
                    help="reuse sections finished earlier by a run with the same settings at the "
                    "same commit on a clean tree")
    args = ap.parse_args()
    rev, clean = _commit()
    settings = {"commit": rev, "seeds": args.seeds, "pairs": args.pairs,
                "pr_seeds": args.pr_seeds, "pr_steps": args.pr_steps}
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    stamp = cache / "settings.json"
    reusable = (args.resume and clean and stamp.exists()
                and json.loads(stamp.read_text()) == settings)
    if not reusable:
        for f in cache.glob("*.md"):
            f.unlink()
    _write_atomic(stamp, json.dumps(settings))
    t0 = time.time()
    sections = _sections(args)
    texts = []
    for i, (key, run) in enumerate(sections, 1):
        done = cache / f"{key}.md"
        if reusable and done.exists():
            print(f"[{i}/{len(sections)}] {key}: reused from {done}", file=sys.stderr, flush=True)
            texts.append(done.read_text())
            continue
        t = time.time()
        print(f"[{i}/{len(sections)}] {key} ...", file=sys.stderr, flush=True)
        text = run()
        _write_atomic(done, text)
        texts.append(text)
        print(f"[{i}/{len(sections)}] {key}: {time.time() - t:.0f} s (total "
              f"{time.time() - t0:.0f} s)", file=sys.stderr, flush=True)
    note = "" if clean else " (with uncommitted edits)"
    head = ["# Benchmarks", "",
            f"- Machine: {machine()}",
            "- Command: `make bench` (`python benchmarks/run_all.py`)",
            f"- Commit: {rev}{note}; written "
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, took {time.time() - t0:.0f} s"
            + (" (resumed)" if reusable else ""), ""]
    _write_atomic(Path(args.out), "\n".join(head) + "\n" + "\n\n".join(texts) + "\n")
    print(json.dumps({"written": args.out}))


if __name__ == "__main__":
    main()
