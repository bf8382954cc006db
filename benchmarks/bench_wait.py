"""Where users wait (issue 24): the smoother's per-scan cost against trajectory length, the
first run in a fresh clone (Numba's compile included) and a command's time split into
import / compute / write / figures. Every figure is process CPU time (``time.process_time``
in process, ``resource.getrusage(RUSAGE_CHILDREN)`` for a child), not wall time: the machine
may be shared.

Targets (BENCHMARKS.md): the smoother's per-scan cost in the 6th webmap loop <= 1.3x the 1st;
a fresh clone's first ``mrslam simulate configs/webmap.toml`` <= 5 s CPU, warm <= 1.5 s;
``mrslam --help`` <= 0.15 s CPU.

    python benchmarks/bench_wait.py [--only smoother|chain|first_run|split] [--loops 6]
    [--relinearize-skip N]
    from bench_wait import run; rows = run() # rows as dicts, for a collecting script
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
WEBMAP = REPO / "configs" / "webmap.toml"
# the data folder whatever the working directory (its default is relative to it)
os.environ.setdefault("MRSLAM_DATA", str(REPO.parent / "shared" / "data"))


class _TimedISAM2:
    """An ``ISAM2`` that adds up the CPU its ``update`` calls take (every other call passes)."""

    def __init__(self, isam: object):
        self._isam = isam
        self.update_cpu = 0.0

    def update(self, *args: object) -> object:
        c0 = time.process_time()
        out = self._isam.update(*args)  # type: ignore[attr-defined]
        self.update_cpu += time.process_time() - c0
        return out

    def __getattr__(self, name: str) -> object:
        return getattr(self._isam, name)


def smoother_scaling(loops: int = 6, smoother: dict[str, object] | None = None
                     ) -> list[dict[str, object]]:
    """The smoother on webmap driven ``loops`` times: mean CPU per scan in each loop (the
    control steps in between included: :meth:`RobotRunner.step`), and the part of it inside
    GTSAM's ``ISAM2.update``; ``smoother``: overrides of the ``[smoother]`` table (e.g.
    ``{"relinearize_skip": 50}``)."""
    from mrslam.experiments.simulate import rng_for
    from mrslam.io.scenario import load_scenario
    from mrslam.sim.scenario import simulate_robot
    from mrslam.slam.runner import RobotRunner, make_filter

    scn = load_scenario(WEBMAP, {"sim": {"loops": loops}, "filter": {"estimator": "smoother"},
                                 "smoother": dict(smoother or {})})
    log = simulate_robot(scn, 1)
    cfg, rc = scn.config, scn.robot(1)
    slam = make_filter(cfg.filter, cfg.vehicle_for(rc), cfg.sensor_for(rc),
                       rng_for(cfg.seed, "filter", 1), cfg.smoother)
    timed = _TimedISAM2(slam._isam)  # type: ignore[attr-defined]
    slam._isam = timed  # type: ignore[attr-defined]
    runner = RobotRunner(log, slam)
    per_loop = log.controls.shape[0] // loops
    cpu: list[list[float]] = [[] for _ in range(loops)]
    step_cpu = [0.0] * loops
    update_cpu = [0.0] * loops
    while not runner.done:
        k = runner.step_index
        u0 = timed.update_cpu
        c0 = time.process_time()
        scanned = runner.step()
        dc = time.process_time() - c0
        i = min(k // per_loop, loops - 1)
        step_cpu[i] += dc
        update_cpu[i] += timed.update_cpu - u0
        if scanned:
            cpu[i].append(dc)
    c0 = time.process_time()
    slam.handoff_map(cfg.map, 1)
    handoff = time.process_time() - c0
    first = float(np.mean(cpu[0]))
    rows = []
    for i, c in enumerate(cpu):
        rows.append({"loop": i + 1, "scans": len(c), "keyframes so far":
                     (i + 1) * (slam.n_keyframes // loops),  # type: ignore[attr-defined]
                     "CPU per scan [ms]": 1e3 * float(np.mean(c)),
                     "CPU per control step and scan, all [ms]": 1e3 * step_cpu[i] / len(c),
                     "of which ISAM2.update [ms]": 1e3 * update_cpu[i] / len(c),
                     "vs loop 1": float(np.mean(c)) / first})
    rows.append({"loop": "handoff map (marginals) at the end", "CPU per scan [ms]":
                 1e3 * handoff})
    return rows


def isam2_chain_floor(poses: int = 6000, every: int = 1000) -> list[dict[str, object]]:
    """GTSAM's own floor: a bare pose chain (one ``BetweenFactorPose2`` and one new pose per
    ``ISAM2.update``, iSAM2's default parameters, no landmarks), mean CPU per update in each
    block of ``every`` poses, and of one ``ISAM2.treeNnz()`` (every 10th pose). GTSAM 4.3.0's
    update is linear in the trajectory even here (also with relinearisation off): it walks the
    whole Bayes tree after every update to fill ``ISAM2Result::treeNnz``, whether or not
    anything reads it (borglab/gtsam#2708 says so; #2800, merged upstream in September 2026,
    computes it only when ``enableDetailedResults`` or ``enableAdaptiveReorder`` is set, and
    is in no PyPI release yet). ``treeNnz()`` is that walk alone; its growth is the update's."""
    import gtsam

    X = gtsam.symbol_shorthand.X
    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    noise = gtsam.noiseModel.Isotropic.Sigma(3, 0.01)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), noise))
    values.insert(X(0), gtsam.Pose2())
    isam.update(graph, values)
    step, pose = gtsam.Pose2(0.1, 0.0, 0.01), gtsam.Pose2()
    cpu = np.zeros(poses)
    walk = np.full(poses, np.nan)
    for k in range(1, poses + 1):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), step, noise))
        pose = pose.compose(step)
        values.insert(X(k), pose)
        c0 = time.process_time()
        isam.update(graph, values)
        cpu[k - 1] = time.process_time() - c0
        if k % 10 == 0:
            c0 = time.process_time()
            isam.treeNnz()
            walk[k - 1] = time.process_time() - c0
    first = float(np.mean(cpu[:every]))
    return [{"poses": f"{i + 1}-{min(i + every, poses)}",
             "CPU per ISAM2.update [ms]": 1e3 * float(np.mean(cpu[i:i + every])),
             "vs first block": float(np.mean(cpu[i:i + every])) / first,
             "CPU per ISAM2.treeNnz() [ms]": 1e3 * float(np.nanmean(walk[i:i + every]))}
            for i in range(0, poses, every)]


def _child_cpu(cmd: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float, str]:
    """CPU (user + system) and wall time of one child process, and its stderr's last line."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {p.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    lines = [ln.strip() for ln in p.stderr.splitlines() if ln.strip()]
    said = next((ln for ln in lines if "compil" in ln), lines[-1] if lines else "")
    return cpu, wall, said


def _fresh_copy(dest: Path) -> Path:
    """The source tree and configs as a clone has them: no ``__pycache__`` (no Numba cache), no
    ahead-of-time kernels (``_kernels_aot*``, which the set-up step builds)."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "_kernels_aot*")
    shutil.copytree(REPO / "src", dest / "src", ignore=ignore)
    shutil.copytree(REPO / "configs", dest / "configs", ignore=ignore)
    return dest


def first_run() -> list[dict[str, object]]:
    """A fresh copy's first ``simulate configs/webmap.toml`` (compiling the kernels), the same
    command again (warm), and the other road: the set-up step ``python -m mrslam.compile_kernels``
    and the package's bytecode (what ``make run`` does once) in a second fresh copy, then the
    command."""
    data = os.environ["MRSLAM_DATA"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for road in ("no set-up", "set-up first"):
            root = _fresh_copy(Path(tmp) / road.replace(" ", "_"))
            env = {**os.environ, "PYTHONPATH": str(root / "src"), "MRSLAM_DATA": data}
            env.pop("NUMBA_CACHE_DIR", None)
            env.pop("MRSLAM_KERNELS", None)
            sim = [sys.executable, "-m", "mrslam", "simulate", "configs/webmap.toml",
                   "--out", str(root / "out")]
            if road == "set-up first":
                cpu, wall, msg = _child_cpu([sys.executable, "-m", "mrslam.compile_kernels"],
                                            env, root)
                rows.append({"step": "set-up: python -m mrslam.compile_kernels",
                             "CPU [s]": cpu, "wall [s]": wall, "said": msg})
                cpu, wall, _ = _child_cpu([sys.executable, "-m", "compileall", "-q",
                                           str(root / "src" / "mrslam")], env, root)
                rows.append({"step": "set-up: python -m compileall -q src/mrslam",
                             "CPU [s]": cpu, "wall [s]": wall, "said": ""})
            for run in ("first", "second (warm)"):
                cpu, wall, msg = _child_cpu(sim, env, root)
                rows.append({"step": f"{road}: simulate webmap, {run} run", "CPU [s]": cpu,
                             "wall [s]": wall, "said": msg[:100]})
    return rows


def split() -> list[dict[str, object]]:
    """``mrslam --help`` and the import of the CLI as children; ``simulate webmap`` in process:
    load and simulate, the filter, writing the results, the figures."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    rows = []
    for label, cmd in (("python -c pass (the interpreter)", ["-c", "pass"]),
                       ("import mrslam.cli", ["-c", "import mrslam.cli"]),
                       ("mrslam --help", ["-m", "mrslam", "--help"])):
        cpus = sorted(_child_cpu([sys.executable, *cmd], env, REPO)[0] for _ in range(3))
        rows.append({"part": label, "CPU [s]": cpus[1]})
    from mrslam.experiments.simulate import run_simulation
    from mrslam.io.folders import write_simulation
    from mrslam.io.results import save_figure
    from mrslam.io.scenario import load_scenario
    from mrslam.sim.scenario import simulate
    from mrslam.viz.figures import robot_map_figure
    from mrslam.viz.style import close

    c0 = time.process_time()
    scn = load_scenario(WEBMAP)
    sim = simulate(scn)
    c1 = time.process_time()
    result = run_simulation(scn, sim)
    c2 = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        write_simulation(Path(tmp), result, "bench_wait")
        c3 = time.process_time()
        for rid, rr in result.robots.items():
            fig = robot_map_figure(rid, result.sim.landmarks_in_frame(rid), rr.map,
                                   rr.true_pose, rr.est_pose)
            save_figure(fig, Path(tmp) / f"robot_{rid}.png")
            close(fig)
        c4 = time.process_time()
    rows += [{"part": "simulate webmap: load + simulate the truth", "CPU [s]": c1 - c0},
             {"part": "simulate webmap: the estimator (FastSLAM, warm kernels)",
              "CPU [s]": c2 - c1},
             {"part": "simulate webmap: write the results", "CPU [s]": c3 - c2},
             {"part": "simulate webmap: the figures (matplotlib import included)",
              "CPU [s]": c4 - c3}]
    return rows


def run(only: str | None = None, loops: int = 6,
        smoother: dict[str, object] | None = None) -> list[dict[str, object]]:
    """Every part's rows (or ``only`` one), each tagged with its part; ``smoother``: the
    smoother part's ``[smoother]`` overrides."""
    parts = {"smoother": lambda: smoother_scaling(loops, smoother),
             "chain": isam2_chain_floor,
             "first_run": first_run, "split": split}
    rows: list[dict[str, object]] = []
    for name, fn in parts.items():
        if only is None or only == name:
            rows += [{"bench": name, **r} for r in fn()]
    return rows


def markdown_report(loops: int = 6) -> str:
    from bench_fastslam import markdown

    out = [f"Load average at the start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
           "process CPU throughout.", "",
           f"### The smoother's per-scan cost, webmap driven {loops} times", "",
           markdown(smoother_scaling(loops)), "",
           "GTSAM's floor: a bare pose chain, one pose per `ISAM2.update` (GTSAM 4.3.0's update "
           "is linear in the trajectory even here: after every update it walks the whole Bayes "
           "tree to count its nonzeros, `ISAM2Result::treeNnz`, which nothing here reads; "
           "`ISAM2.treeNnz()` is that walk alone. Upstream computes it only on request since "
           "borglab/gtsam#2800, in no PyPI release yet)", "",
           markdown(isam2_chain_floor()), "",
           "### The first run in a fresh clone (no Numba cache)", "",
           "The set-up is what `make run` does before its first command (the kernels once, the "
           "bytecode brought up to date). " + (
               "This Python writes no bytecode of its own (PYTHONDONTWRITEBYTECODE is set): "
               "without the set-up every run compiles each mrslam module again."
               if os.environ.get("PYTHONDONTWRITEBYTECODE") else
               "This Python writes the bytecode itself at the first run."), "",
           markdown(first_run()), "",
           "### Where a command's time goes", "", markdown(split())]
    return "\n".join(out)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("smoother", "chain", "first_run", "split"))
    ap.add_argument("--loops", type=int, default=6)
    ap.add_argument("--relinearize-skip", type=int, default=None,
                    help="the smoother part with this smoother.relinearize_skip")
    a = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_fastslam import markdown

    print(f"load average {os.getloadavg()[0]:.1f}")
    over = None if a.relinearize_skip is None else {"relinearize_skip": a.relinearize_skip}
    print(markdown(run(a.only, a.loops, over)))
