"""Scaling: FastSLAM step cost against map size, RANSAC and the tangent planner against
landmark count (process CPU time).

- step cost at M = 1,000 particles with 35 / 200 / 1,000 landmarks in the map and 8 of them
  observed per scan (one control step per scan, known association), with the peak memory of the
  steps (tracemalloc) against the particle state (the dense ``M x N`` landmark arrays);
- RANSAC alignment (sampled, and the paper's exhaustive search) and the tangent planner at
  35 / 200 / 1,000 / 3,000 landmarks.

Run ``python benchmarks/bench_scaling.py`` for Markdown tables, or ``run()`` for the rows.
"""

from __future__ import annotations

import math
import time
import tracemalloc

import numpy as np

from mrslam.slam import FastSlam2, FilterNoise
from mrslam.slam.models import h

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

    for _ in range(10):
        one_step()
    t = sum(one_step() for _ in range(steps))
    n_res = f.n_resamples
    tracemalloc.start()
    for _ in range(20):
        one_step()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    state = M * f.particles.capacity * SLOT_BYTES
    return {"workload": f"FastSLAM step, M={M}, {n_landmarks} landmarks, 8 observed",
            "ms_per_step": round(1e3 * t / steps, 3),
            "resamples": n_res,
            "peak_step_mem_mb": round(peak / 2**20, 2),
            "dense_state_mb": round(state / 2**20, 2),
            "live_blocks_pct": round(100.0 * f.particles.live_blocks
                                     / (M * f.particles.capacity / 8), 1)}


def run() -> list[dict[str, object]]:
    return [step_cost(1000, n) for n in (35, 200, 1000)]


def _cell(v: object) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def markdown(rows: list[dict[str, object]]) -> str:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    out = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    out += ["| " + " | ".join(_cell(r.get(k, "")) for k in keys) + " |" for r in rows]
    return "\n".join(out)


if __name__ == "__main__":
    print(markdown(run()))
