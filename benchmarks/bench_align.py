"""Speed of RANSAC alignment (with refinement) and of map merging on 35, 200 and 1,000 landmarks.

Each size draws a world with one landmark per 25 m^2 and random signatures (width in [0.2, 2] m,
z in [0, 3] m), and two maps of ``N`` landmarks each that share 60 % of them, with 0.1 m position
noise and 0.05 m signature noise; the second map is moved by a known transform. The table gives
the median wall time over a few repeats and the accuracy of the result.

Targets: RANSAC under 0.1 s, 1 s and 10 s for 35, 200 and 1,000 landmarks.

    python benchmarks/bench_align.py          # prints a Markdown table
    from bench_align import run; rows = run() # rows as dicts, for a collecting script
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from mrslam.align import RansacConfig, ransac_align
from mrslam.align.synthetic import make_map_pair
from mrslam.geometry import transform_points
from mrslam.merge import MapMerger

SIZES = (35, 200, 1000)
TARGETS_S = {35: 0.1, 200: 1.0, 1000: 10.0}
REPEATS = {35: 7, 200: 5, 1000: 3}
SHARED_FRACTION = 0.6
T_TRUE = (42.0, -37.5, 0.35)


def _timed(fn, repeats: int):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def run(sizes: tuple[int, ...] = SIZES, seed: int = 2024) -> list[dict]:
    """Benchmark rows, one per map size."""
    rows: list[dict] = []
    config = RansacConfig()
    for n in sizes:
        rng = np.random.default_rng(seed + n)
        n_shared = round(SHARED_FRACTION * n)
        pair = make_map_pair(rng, n_shared, n - n_shared, n - n_shared, T_TRUE,
                             position_sigma_m=0.1, signature_sigma_m=0.05)
        t_ransac, res = _timed(lambda p=pair: ransac_align(p.map_self, p.map_other, config),
                               REPEATS[n])
        shared_o = pair.map_other.means[pair.shared[:, 1]]
        err_m = float(np.max(np.linalg.norm(
            transform_points(res.T, shared_o) - transform_points(pair.T_self_other, shared_o),
            axis=1))) if res.success else float("nan")

        def merge(p=pair, r=res):
            merger = MapMerger(p.map_self)
            return merger.update_follower(p.map_other, r.T, r.cov)

        t_merge, gm = _timed(merge, REPEATS[n])
        rows.append({
            "landmarks": n,
            "shared": n_shared,
            "hypotheses": res.n_hypotheses,
            "supports": res.score,
            "ransac_s": t_ransac,
            "target_s": TARGETS_S.get(n, float("nan")),
            "met": t_ransac < TARGETS_S.get(n, float("inf")),
            "max_landmark_error_m": err_m,
            "merge_s": t_merge,
            "fused": gm.kinds().count("fused"),
            "global_landmarks": len(gm),
        })
    return rows


def to_markdown(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    head = ("| landmarks | shared | hypotheses | supports | RANSAC [s] | target [s] | met | "
            "max landmark error [m] | merge [s] | fused | global landmarks |")
    sep = "|" + "---|" * 11
    lines = [head, sep]
    for r in rows:
        lines.append(
            f"| {r['landmarks']} | {r['shared']} | {r['hypotheses']} | {r['supports']} | "
            f"{r['ransac_s']:.4f} | {r['target_s']:g} | {'yes' if r['met'] else 'NO'} | "
            f"{r['max_landmark_error_m']:.3f} | {r['merge_s']:.4f} | {r['fused']} | "
            f"{r['global_landmarks']} |"
        )
    return "\n".join(lines)


def main() -> str:
    """Run the benchmark and return the Markdown table."""
    return to_markdown(run())


if __name__ == "__main__":
    print(main())
