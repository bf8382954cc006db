"""Scaling: FastSLAM step cost against map size, and RANSAC against landmark count (process CPU
time).

- step cost at M = 1,000 particles with 35 / 200 / 1,000 landmarks in the map and 8 of them
  observed per scan (one control step per scan, known association), with the peak memory of the
  steps (tracemalloc) against the particle state (the dense ``M x N`` landmark arrays);
- RANSAC alignment (the default ``search="auto"``, which samples above the paper's map sizes, and
  the paper's exhaustive search up to 1,000 landmarks) at 35 / 200 / 1,000 / 3,000 landmarks,
  two maps of ``N`` landmarks sharing 60 % of them (as ``bench_align.py``).

Targets: at M = 1,000 the step cost at 1,000 landmarks within 1.3x of 35 landmarks and the peak
memory of the steps at most 2x the particle state; RANSAC on 3,000 landmarks under 2 s.

Run ``python benchmarks/bench_scaling.py`` for Markdown tables, or ``run()`` for the rows.
"""

from __future__ import annotations

import math
import time
import tracemalloc

import numpy as np

from bench_fastslam import markdown  # one table writer for every benchmark
from mrslam.align import RansacConfig, ransac_align
from mrslam.align.synthetic import make_map_pair
from mrslam.geometry import transform_points
from mrslam.slam import FastSlam2, FilterNoise

# FastSLAM's compiled kernels are loaded (the ahead-of-time module, else Numba's cache) before
# anything is measured: that one-time cost is reported on its own (bench_pythonrobotics.first_use)
from mrslam.slam.aot import kernels as _kernels
from mrslam.slam.models import h

_kernels()
NOISE = FilterNoise(np.diag([0.1, math.radians(3.0)]) ** 2,
                    np.diag([0.2, math.radians(1.0)]) ** 2, 1.0)
#: bytes of one landmark slot in a particle: mean 2, cov 4, signature 2 floats, count and id
SLOT_BYTES = 8 * (2 + 4 + 2 + 1 + 1)


def _world(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` landmarks on a jittered grid, 4 m apart, centred on the origin."""
    side = math.ceil(math.sqrt(n))
    g = (np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
         - (side - 1) / 2) * 4.0
    return g + rng.uniform(-1, 1, g.shape)


def step_cost(M: int, n_landmarks: int, steps: int = 100, n_obs: int = 8
              ) -> dict[str, object]:
    """CPU time of one predict + update at ``M`` particles with ``n_landmarks`` mapped."""
    rng = np.random.default_rng(0)
    lm = _world(n_landmarks, rng)
    tracemalloc.start()  # the whole run's peak: mapping, then steps
    f = FastSlam2(M, NOISE, np.random.default_rng(1))
    f.update(h(np.zeros(3), lm), ids=np.arange(n_landmarks))  # map every landmark at once
    pose = np.zeros(3)
    v, w, dt = 1.0, 0.2, 0.1
    R = np.sqrt(np.diag(NOISE.range_bearing_cov))
    odo_sd = np.sqrt(np.diag(NOISE.motion_cov))

    def one_step() -> float:
        nonlocal pose
        pose = pose + dt * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])
        near = np.argsort(np.hypot(*(lm - pose[:2]).T))[:n_obs]
        z = h(pose, lm[near]) + R * rng.standard_normal((near.size, 2))
        u = np.array([v, w]) + odo_sd * rng.standard_normal(2)
        t0 = time.process_time()
        f.predict_unicycle(u[0], u[1], dt)
        f.update(z, ids=near)
        return time.process_time() - t0

    for _ in range(20):
        one_step()
    _, peak_total = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    for _ in range(20):
        one_step()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    t = sum(one_step() for _ in range(steps))
    n_res = f.n_resamples
    ps = f.particles
    state = M * ps.capacity * SLOT_BYTES
    kernel = _kernel_buffer_bytes(M, n_obs, ps._table.shape[1])
    return {"workload": f"FastSLAM step, M={M}, {n_landmarks} landmarks, 8 observed",
            "ms_per_step": round(1e3 * t / steps, 3),
            "resamples": n_res,
            "peak_step_mem_mb": round(peak / 2**20, 2),
            "peak_total_mb": round(peak_total / 2**20, 2),
            "dense_state_mb": round(state / 2**20, 2),
            "kernel_buffers_mb": round(kernel / 2**20, 2),
            "peak_total_vs_state": f"{(peak_total + kernel) / state:.2f}x",
            "live_blocks_pct": round(100.0 * f.particles.live_blocks
                                     / (M * f.particles.capacity / 8), 1)}


def _kernel_buffer_bytes(M: int, K: int, table_cols: int) -> int:
    """The most the compiled kernels hold at once outside tracemalloc's sight (Numba allocates
    through its own runtime): a scan's positions, proposal terms, samples, weights and reset
    covariances, or a resampling's new pose, covariance, landmark counts and table."""
    scan = 8 * (2 * K * M + 11 * M + 3 * M + M + 9 * M + 2 * M) + M
    resample = 8 * (3 * M + 9 * M + M + M * table_cols)
    return max(scan, resample)


def run() -> list[dict[str, object]]:
    rows = [step_cost(1000, n) for n in (35, 200, 1000)]
    base = float(rows[0]["ms_per_step"])
    for r in rows:
        r["vs_35_landmarks"] = f"{float(r['ms_per_step']) / base:.2f}x"
    return rows


def ransac_cost(n: int, search: str, seed: int = 2024) -> dict[str, object]:
    """CPU time of :func:`ransac_align` on two maps of ``n`` landmarks sharing 60 %."""
    rng = np.random.default_rng(seed + n)
    n_shared = round(0.6 * n)
    pair = make_map_pair(rng, n_shared, n - n_shared, n - n_shared, (42.0, -37.5, 0.35),
                         position_sigma_m=0.1, signature_sigma_m=0.05)
    t0 = time.process_time()
    res = ransac_align(pair.map_self, pair.map_other, RansacConfig(search=search))
    t = time.process_time() - t0
    shared_o = pair.map_other.means[pair.shared[:, 1]]
    err = (float(np.max(np.linalg.norm(transform_points(res.T, shared_o)
                                       - transform_points(pair.T_self_other, shared_o), axis=1)))
           if res.success else float("nan"))
    return {"workload": f"RANSAC, {n} landmarks, search={search}", "cpu_s": round(t, 3),
            "hypotheses": res.n_hypotheses, "supports": res.score, "shared": n_shared,
            "max_landmark_error_m": round(err, 3)}


def run_ransac() -> list[dict[str, object]]:
    ransac_cost(35, "auto")  # (untimed: the first call's lazy imports)
    rows = [ransac_cost(n, "auto") for n in (35, 200, 1000, 3000)]
    rows += [ransac_cost(n, "exhaustive") for n in (35, 200, 1000)]
    return rows


def markdown_report() -> str:
    return "\n".join([
        "Process CPU time. FastSLAM: M = 1,000 particles, the map filled with N landmarks at "
        "once, then 100 steps (one unicycle control step and a scan of the 8 nearest "
        "landmarks, known ids); peak_step_mem_mb is tracemalloc's peak over 20 steps, "
        "peak_total_mb over the whole run (creation, mapping, 40 steps), dense_state_mb the "
        "M x C landmark slots of the particle state (what a per-particle copy holds); "
        "tracemalloc does not see the compiled kernels' own buffers, so kernel_buffers_mb "
        "bounds them (the most a scan or a resampling holds at once) and peak_total_vs_state "
        "is (peak_total_mb + kernel_buffers_mb) / dense_state_mb.", "",
        markdown(run()), "", markdown(run_ransac())])


if __name__ == "__main__":
    print(markdown_report())
