"""FastSLAM 2.0 speed and memory: the webmap run, the 8-landmark step workload, and steps/s.

Targets (issue 15): the webmap filter at most 2 s of process CPU time, ``mrslam simulate
configs/webmap.toml`` at most 3 s wall on an idle machine. Step timings are process CPU time.

Run ``python benchmarks/bench_fastslam.py`` for a Markdown table, or ``run()`` for the rows.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from mrslam.experiments.simulate import run_robot
from mrslam.io.scenario import load_scenario
from mrslam.sim.scenario import simulate_robot
from mrslam.slam import FastSlam2, FilterNoise

# FastSLAM's compiled kernels are loaded (the ahead-of-time module, else Numba's cache) before
# anything is measured: that one-time cost is reported on its own (bench_pythonrobotics.first_use)
from mrslam.slam.aot import kernels as _kernels

REPO = Path(__file__).resolve().parents[1]
_kernels()
NOISE = FilterNoise(np.diag([0.3**2, math.radians(3) ** 2]),
                    np.diag([0.1**2, math.radians(1) ** 2]), 4.0)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def webmap_run(association: str = "known", repeats: int = 3) -> dict[str, object]:
    """The whole configs/webmap.toml run: simulation plus filter (wall), and the filter alone
    (process CPU time), best of ``repeats``."""
    best = best_cpu = math.inf
    metrics = {}
    for _ in range(repeats):
        t0 = time.perf_counter()
        scn = load_scenario(REPO / "configs" / "webmap.toml",
                            {"filter": {"association": association}})
        log = simulate_robot(scn, 1)
        c0 = time.process_time()
        res = run_robot(scn, log)
        best_cpu = min(best_cpu, time.process_time() - c0)
        best = min(best, time.perf_counter() - t0)
        metrics = res.metrics()
    return {"workload": f"webmap.toml, {association} association",
            "control_steps": metrics["control_steps"], "wall_s": round(best, 3),
            "filter_cpu_s": round(best_cpu, 3),
            "pose_rmse_m": round(float(metrics["pose_rmse_m"]), 3),
            "landmark_rmse_m": round(float(metrics["landmark_rmse_m"]), 3)}


def simulate_command(repeats: int = 3) -> dict[str, object]:
    """Wall time of ``mrslam simulate configs/webmap.toml`` in a fresh interpreter (imports,
    simulation, filter, results folder and figure), best of ``repeats``."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    best = math.inf
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "mrslam", "simulate",
                            str(REPO / "configs" / "webmap.toml"), "--out", tmp],
                           check=True, capture_output=True, env=env)
            best = min(best, time.perf_counter() - t0)
    return {"workload": "mrslam simulate configs/webmap.toml (fresh process)",
            "wall_s": round(best, 3)}


def step_workload(M: int, n_landmarks: int = 8, fov_all_around: bool = True,
                  range_m: float = 20.0, max_obs: int = 6, steps: int = 400,
                  association: str = "known") -> dict[str, object]:
    """Mean time of one filter step (predict + update with ~6 observations)."""
    rng = np.random.default_rng(0)
    # the robot circles (radius 8 m, full 30 degree steering) around the centre of the world
    V, G, dt = 3.0, math.radians(30), 0.025
    centre = np.array([0.0, 4.0 / math.sin(G)])
    if n_landmarks == 8:  # a ring of 8 landmarks, all within 18 m of the circle
        ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        lm = centre + np.column_stack([10 * np.cos(ang), 10 * np.sin(ang)])
    else:
        lm = centre + rng.uniform(-60, 60, size=(n_landmarks, 2))
    f = FastSlam2(M, NOISE, np.random.default_rng(1), association=association)
    pose = np.zeros(3)
    n_obs = []

    def scan(p):
        d = lm - p[:2]
        r = np.hypot(d[:, 0], d[:, 1])
        vis = np.flatnonzero(r < range_m)[:max_obs]
        b = np.arctan2(d[vis, 1], d[vis, 0]) - p[2]
        z = np.column_stack([r[vis] + 0.1 * rng.standard_normal(vis.size),
                             _wrap(b + math.radians(1) * rng.standard_normal(vis.size))])
        return z, vis

    def move(p):
        return p + [V * dt * math.cos(p[2] + G), V * dt * math.sin(p[2] + G),
                    V * dt * math.sin(G) / 4.0]

    for _ in range(50):  # warm up and populate the map
        pose = move(pose)
        f.predict(V, G, dt)
        z, ids = scan(pose)
        f.update(z, np.zeros((len(ids), 2)), ids)
    tracemalloc.start()
    t = 0.0
    for _ in range(steps):
        pose = move(pose)
        z, ids = scan(pose)
        n_obs.append(len(ids))
        t0 = time.process_time()
        f.predict(V, G, dt)
        f.update(z, np.zeros((len(ids), 2)), ids)
        t += time.process_time() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # timing above ran under tracemalloc; time again without it
    t = 0.0
    for _ in range(steps):
        pose = move(pose)
        z, ids = scan(pose)
        t0 = time.process_time()
        f.predict(V, G, dt)
        f.update(z, np.zeros((len(ids), 2)), ids)
        t += time.process_time() - t0
    ms = 1e3 * t / steps
    return {"workload": f"{n_landmarks} landmarks, {association}, M={M}",
            "particles": M, "landmarks": n_landmarks,
            "obs_per_step": round(float(np.mean(n_obs)), 1),
            "ms_per_step": round(ms, 3), "steps_per_s": round(1e3 / ms, 1),
            "peak_mem_mb": round(peak / 2**20, 2)}


def run() -> list[dict[str, object]]:
    rows = [webmap_run("known"), webmap_run("unknown", repeats=1), simulate_command()]
    rows += [step_workload(100), step_workload(1000)]
    for M in (100, 1000):
        for N in (35, 200):
            rows.append(step_workload(M, N, range_m=30.0, max_obs=100, steps=200))
    return rows


def _cell(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def markdown(rows: list[dict[str, object]]) -> str:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    out = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        out.append("| " + " | ".join(_cell(r.get(k, "")) for k in keys) + " |")
    return "\n".join(out)


if __name__ == "__main__":
    print(markdown(run()))
