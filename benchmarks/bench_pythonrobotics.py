"""mrslam's FastSLAM 2.0 side by side with PythonRobotics' ``fast_slam2`` on its own scenario.

Both filters are fed the same stream, :func:`mrslam.sim.circle.circle_stream` (PythonRobotics'
8 landmarks, its noise and its filter noise, every landmark in view, known ids, one control step
then one scan every 0.1 s for 50 s). The systems alternate tick by tick inside one run, so both
see the same machine load; each tick's cost is the process CPU time of one predict + update (+
resample) and the weighted mean pose. PythonRobotics is the transcription in
``pythonrobotics_fastslam2.py`` (its resampling aliases particles; ``fixed`` rows copy them).

- ``accuracy``: ``seeds`` full runs at ``M = 100`` (PythonRobotics' default): ms/step, pose RMSE
  and failures (an exception or a non-finite estimate), for PythonRobotics as published, with its
  resampling fixed, and mrslam's default and relinearised proposals;
- ``speed``: per-tick cost at ``M = 100`` and ``1,000`` on the first ``steps`` ticks of seed 0,
  with the speed-up over PythonRobotics;
- ``failures``: mrslam's default proposal over 100 seeds at ``M = 100`` (target: 0).

Run ``python benchmarks/bench_pythonrobotics.py [--seeds N] [--steps N]`` for Markdown tables.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_fastslam import markdown  # one table writer for every benchmark
from mrslam.sim.circle import FILTER_OBS_COV, FILTER_ODOM_COV, CircleStream, circle_stream
from mrslam.slam import FastSlam2, FilterNoise
from pythonrobotics_fastslam2 import PythonRoboticsFastSlam2

NOISE = FilterNoise(FILTER_ODOM_COV, FILTER_OBS_COV, 1.0)
#: name -> whether it is PythonRobotics (and fixed), or mrslam's proposal
SYSTEMS = {
    "PythonRobotics fast_slam2 (as published)": ("pr", False),
    "PythonRobotics fast_slam2 (resampling fixed)": ("pr", True),
    "mrslam FastSlam2 (default proposal)": ("mrslam", False),
    "mrslam FastSlam2 (relinearise=True)": ("mrslam", True),
}

Step = Callable[[float, float, np.ndarray, np.ndarray], np.ndarray]


def _make(system: str, M: int, seed: int) -> Step:
    kind, flag = SYSTEMS[system]
    rng = np.random.default_rng(seed + 1000)
    if kind == "pr":
        return PythonRoboticsFastSlam2(M, 8, rng, fix_resampling=flag).step
    f = FastSlam2(M, NOISE, rng, relinearise=flag)

    def step(v: float, w: float, z: np.ndarray, ids: np.ndarray) -> np.ndarray:
        f.predict_unicycle(v, w, 0.1)
        f.update(z, ids=ids)
        return f.pose_estimate()[0]

    return step


def _alternate(systems: list[str], M: int, stream: CircleStream, seed: int, steps: int
               ) -> dict[str, dict[str, float]]:
    """Run ``systems`` tick by tick on ``stream``: CPU seconds, position RMSE, failure."""
    _warm_up(systems, M, stream)
    steppers = {s: _make(s, M, seed) for s in systems}
    cpu = dict.fromkeys(systems, 0.0)
    sq = dict.fromkeys(systems, 0.0)
    failed: dict[str, bool] = dict.fromkeys(systems, False)
    n = min(steps, len(stream.scans))
    for t in range(n):
        (v, w), (z, ids) = stream.odometry[t], stream.scans[t]
        for s in systems:
            if failed[s]:
                continue
            t0 = time.process_time()
            try:
                est = steppers[s](float(v), float(w), z, ids)
            except Exception:
                failed[s] = True
                continue
            finally:
                cpu[s] += time.process_time() - t0
            if not np.all(np.isfinite(est)):
                failed[s] = True
                continue
            sq[s] += float(np.sum((est[:2] - stream.truth[t, :2]) ** 2))
    return {s: {"ms_per_step": 1e3 * cpu[s] / n, "rmse_m": math.sqrt(sq[s] / n),
                "failed": float(failed[s])} for s in systems}


def _warm_up(systems: list[str], M: int, stream: CircleStream, ticks: int = 3) -> None:
    """A few untimed ticks of every system on throw-away filters, so that one-time costs
    (imports, loading mrslam's compiled kernels: see ``first_use``) stay out of the per-tick
    figures."""
    for s in systems:
        step = _make(s, M, 10**6)
        for t in range(ticks):
            (v, w), (z, ids) = stream.odometry[t], stream.scans[t]
            step(float(v), float(w), z, ids)


def first_use() -> dict[str, object]:
    """The one-time cost, in a fresh process, of mrslam's first filter tick (loading the
    compiled kernels: the ahead-of-time module the set-up step builds, else Numba and its
    cache) against its third tick: wall seconds."""
    import subprocess

    code = ("import time; t0 = time.perf_counter(); import numpy as np; "
            "from mrslam.sim.circle import circle_stream, FILTER_ODOM_COV, FILTER_OBS_COV; "
            "from mrslam.slam import FastSlam2, FilterNoise; s = circle_stream(0); "
            "f = FastSlam2(100, FilterNoise(FILTER_ODOM_COV, FILTER_OBS_COV, 1.0), "
            "np.random.default_rng(0)); t1 = time.perf_counter(); ts = []\n"
            "for t in range(3):\n"
            "    a = time.perf_counter(); (v, w), (z, i) = s.odometry[t], s.scans[t]; "
            "f.predict_unicycle(float(v), float(w), 0.1); f.update(z, ids=i); "
            "f.pose_estimate(); ts.append(time.perf_counter() - a)\n"
            "print(t1 - t0, ts[0], ts[2])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    imports, first, third = (float(x) for x in out)
    return {"what": "mrslam FastSlam2, M = 100, fresh process", "import_s": round(imports, 3),
            "first_tick_s": round(first, 3), "third_tick_ms": round(1e3 * third, 3)}


def accuracy(seeds: int = 5, M: int = 100) -> list[dict[str, object]]:
    """Full runs of the scenario, every system on the same stream per seed."""
    names = list(SYSTEMS)
    res: dict[str, list[dict[str, float]]] = {s: [] for s in names}
    for seed in range(seeds):
        stream = circle_stream(seed)
        for s, r in _alternate(names, M, stream, seed, len(stream.scans)).items():
            res[s].append(r)
    ref = np.mean([r["ms_per_step"] for r in res[names[0]]])
    rows: list[dict[str, object]] = []
    for s in names:
        ok = [r for r in res[s] if not r["failed"]]
        rm = [r["rmse_m"] for r in ok]
        ms = float(np.mean([r["ms_per_step"] for r in res[s]]))
        rows.append({"system": s, "particles": M, "seeds": seeds,
                     "failures": int(sum(r["failed"] for r in res[s])),
                     "pose_rmse_m (mean ± sd)": (f"{np.mean(rm):.2f} ± {np.std(rm):.2f}"
                                                 if rm else "-"),
                     "ms_per_step": round(ms, 3), "speed-up": f"{ref / ms:.0f}x"})
    return rows


def speed(Ms: tuple[int, ...] = (100, 1000), steps: int = 40) -> list[dict[str, object]]:
    """Per-tick cost on the first ``steps`` ticks of seed 0, PythonRobotics as published against
    mrslam's two proposals."""
    names = [n for n in SYSTEMS if n != "PythonRobotics fast_slam2 (resampling fixed)"]
    stream = circle_stream(0)
    rows: list[dict[str, object]] = []
    for M in Ms:
        r = _alternate(names, M, stream, 0, steps)
        ref = r[names[0]]["ms_per_step"]
        for s in names:
            rows.append({"system": s, "particles": M, "ticks": steps,
                         "ms_per_step": round(r[s]["ms_per_step"], 3),
                         "speed-up": f"{ref / r[s]['ms_per_step']:.0f}x"})
    return rows


def failures(seeds: int = 100, M: int = 100) -> dict[str, object]:
    """mrslam's default proposal over ``seeds`` full runs: failures and warnings logged."""
    name = "mrslam FastSlam2 (default proposal)"
    counter = _Count()
    log = logging.getLogger("mrslam.slam.fastslam2")
    log.addHandler(counter)
    try:
        runs = [_alternate([name], M, circle_stream(seed), seed, 10**9)[name]
                for seed in range(seeds)]
    finally:
        log.removeHandler(counter)
    rm = [r["rmse_m"] for r in runs if not r["failed"]]
    return {"system": name, "particles": M, "seeds": seeds,
            "failures": int(sum(r["failed"] for r in runs)), "warnings": counter.n,
            "pose_rmse_m (mean ± sd)": f"{np.mean(rm):.2f} ± {np.std(rm):.2f}",
            "worst_rmse_m": round(max(rm), 2),
            "ms_per_step": round(float(np.mean([r["ms_per_step"] for r in runs])), 3)}


class _Count(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.n = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.n += 1


def markdown_report(seeds: int = 5, steps: int = 40, failure_seeds: int = 100) -> str:
    return "\n".join([
        f"`python benchmarks/bench_pythonrobotics.py --seeds {seeds} --steps {steps}`: "
        "PythonRobotics' `SLAM/FastSLAM2/fast_slam2.py` (transcribed in "
        "benchmarks/pythonrobotics_fastslam2.py, MIT) and mrslam fed the same stream of its "
        "circle scenario (8 landmarks, all in view, known ids, one control step per scan), "
        "alternating tick by tick; ms_per_step is process CPU time of one tick (predict, "
        "update, resample, mean pose). PythonRobotics' resampling copies the particle list "
        "but not the particles and gives resampled particles views of one landmark array, so "
        "shared maps are updated once per sharer; the fixed rows copy them.", "",
        f"### Full runs, M = 100, {seeds} seeds", "", markdown(accuracy(seeds)), "",
        f"### Per-step cost, first {steps} ticks of seed 0", "", markdown(speed(steps=steps)),
        "", f"### mrslam's default proposal over {failure_seeds} seeds (target 0 failures)", "",
        markdown([failures(failure_seeds)]), "",
        "### One-time cost of the compiled kernels", "",
        "Every system gets three untimed ticks first (above). In a fresh process mrslam's "
        "first tick also loads its compiled kernels (built once per machine by the set-up "
        "step, `python -m mrslam.compile_kernels`, into `src/mrslam/slam/_kernels_aot*`; "
        "without that build, Numba and its cache):", "",
        markdown([first_use()])])


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--failure-seeds", type=int, default=100)
    a = ap.parse_args()
    print(markdown_report(a.seeds, a.steps, a.failure_seeds))
