"""Filter consistency: mean pose NEES over Monte Carlo runs against the chi-square band.

As Bailey, Nieto and Nebot, "Consistency of the FastSLAM algorithm" (the paper's ref. 17): run
the same scenario with ``N`` seeds, average the pose NEES (3 dof) over the runs at each scan, and
compare with the two-sided 95% band of a chi-square with ``3 N`` dof divided by ``N``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.experiments.simulate import run_robot
from mrslam.io.scenario import load_scenario
from mrslam.scoring.metrics import nees_band
from mrslam.sim.scenario import simulate_robot


def _one_run(path: str, association: str, seed: int, robot_id: int | None
             ) -> tuple[FloatArray, FloatArray, dict[str, float | int]]:
    scn = load_scenario(path, {"seed": seed, "filter": {"association": association}})
    rid = scn.robot_ids[0] if robot_id is None else robot_id
    res = run_robot(scn, simulate_robot(scn, rid))
    return res.scan_times_s, res.nees, res.metrics()


def inside_until(times_s: FloatArray, mean_nees: FloatArray, band: tuple[float, float],
                 window: int = 5) -> float:
    """Time [s] until the mean NEES (moving average over ``window`` scans) first exceeds the
    band's upper bound: the filter has become over-confident from then on."""
    if mean_nees.size == 0:
        return 0.0
    k = min(window, mean_nees.size)
    smooth = np.convolve(mean_nees, np.ones(k) / k, mode="valid")
    above = np.flatnonzero(smooth > band[1])
    if above.size == 0:
        return float(times_s[-1])
    return float(times_s[above[0]])


@dataclass
class ConsistencyResult:
    scenario: str
    runs: int
    band: tuple[float, float]
    times_s: FloatArray
    curves: dict[str, FloatArray] = field(default_factory=dict)
    run_metrics: dict[str, list[dict[str, float | int]]] = field(default_factory=dict)

    def summary(self) -> dict[str, object]:
        modes = {}
        for mode, y in self.curves.items():
            inside = (y >= self.band[0]) & (y <= self.band[1])
            pm = self.run_metrics[mode]
            modes[mode] = {
                "inside_until_s": inside_until(self.times_s, y, self.band),
                "fraction_inside": float(np.mean(inside)),
                "pose_rmse_m_mean": float(np.mean([m["pose_rmse_m"] for m in pm])),
                "landmark_rmse_m_mean": float(np.mean([m["landmark_rmse_m"] for m in pm])),
                "landmarks_duplicated_mean": float(np.mean([m["landmarks_duplicated"]
                                                            for m in pm])),
                "landmarks_missing_mean": float(np.mean([m["landmarks_missing"] for m in pm])),
            }
        return {"scenario": self.scenario, "runs": self.runs, "band": list(self.band),
                "dof": 3, "modes": modes}


def run_consistency(scenario_path: str | Path, associations: list[str], seeds: int,
                    robot_id: int | None = None, workers: int | None = None,
                    executor: Executor | None = None, first_seed: int = 0,
                    progress: Callable[[int], None] | None = None) -> ConsistencyResult:
    """Run ``seeds`` Monte Carlo runs per association mode and average their pose NEES.

    ``progress(1)`` is called as each run finishes (in completion order).
    """
    if seeds < 2:
        raise InputError("seeds: need at least 2 runs")
    path = str(scenario_path)
    own = executor is None
    ex = executor or ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1)
    try:
        futures = {(a, s): ex.submit(_one_run, path, a, first_seed + s, robot_id)
                   for a in associations for s in range(seeds)}
        if progress is not None:
            for _ in as_completed(futures.values()):
                progress(1)
        results = {k: f.result() for k, f in futures.items()}
    finally:
        if own:
            ex.shutdown()
    name = Path(path).stem
    out = None
    for a in associations:
        runs = [results[(a, s)] for s in range(seeds)]
        n = min(len(r[1]) for r in runs)
        nees = np.stack([r[1][:n] for r in runs])
        if out is None:
            out = ConsistencyResult(name, seeds, nees_band(3, seeds), runs[0][0][:n])
        n = min(n, out.times_s.size)
        out.times_s = out.times_s[:n]
        out.curves = {k: v[:n] for k, v in out.curves.items()}
        out.curves[a] = nees[:, :n].mean(axis=0)
        out.run_metrics[a] = [r[2] for r in runs]
    assert out is not None
    return out
