"""Pinned outputs: the global maps and metrics of six runs, fingerprinted.

The restructuring of the house (one mission for every source, pluggable estimators and motion
models) must not change a result: the same inputs give bit-identical global maps and metrics.
``pinned.json`` beside this file holds the fingerprints taken at 6b7d143, before the restructuring
began; ``test_pinned_outputs.py`` recomputes them. Regenerate only when a change of results is
intended and explained in its commit: ``python tests/regression/pinned.py --write``.

Re-pinned once, on purpose: ``two_robots_fastslam``'s metrics, when the simulated mission's runner
began to take the estimator's own pose estimate after a scan (FastSLAM's compiled pose
statistics, which the real-data road always used) instead of a NumPy copy of the same sums:
robot 2's ATE moved by one ulp (0.4691349030755662 -> 0.4691349030755661 m); its global map and
every other run are unchanged.

Re-pinned a second time, on purpose: every metrics digest, when both roads began to give one
result (``mrslam.team.result.MissionRun``) scored by one function (``mrslam.scoring.score``):
``metrics.json`` has one layout for every source. Checked leaf by leaf against the previous code
on all six runs: every value the old metrics held is in the new ones, bit-identical, at the same
key, but four keys of the simulated road, renamed to the real-data road's names (``scenario`` ->
``name``, ``rendezvous`` -> ``map_messages``, ``robots/<id>/control_steps`` -> ``instants`` - 1,
``robots/<id>/landmarks`` -> ``robots/<id>/map/landmarks``); the new keys are the real-data
road's (aligned map scores per robot, ``T_implied``, counts, notes on what the truth cannot
score) for the simulated runs and ``name``/``estimator``/``seed``/``strategy`` for all. Every
global map digest is unchanged.

Re-pinned a third time, on purpose (issue 24, the smoother used as iSAM2 is meant): the smoother
no longer back-substitutes iSAM2's whole delta at every scan to read the latest pose (it reads the
keyframe's pose from its own marginal, exact to rounding); iSAM2 then refreshes the delta
(wildfire) only when its relinearisation check needs it, every 10th update, so which variables are
relinearised when differs a little, and the handed-off map's means come from the full
back-substitution rather than the wildfire-thresholded one. Bicycle steps and short odometry runs
are composed in scalar arithmetic (equal to rounding). Measured against the previous code (max
difference of the global maps' means / covariances, and of any metric):
``two_robots`` 0.59 mm / 2.3e-5, metrics <= 7.5e-4 (NEES); ``four_robots_seed2`` 0.39 mm / 7.4e-6,
metrics <= 8.4e-4; ``bicycle_csv_log_seed3`` 1.41 mm / 2.0e-4, robot 2's transform 0.43 mm;
``mrclam6_smoother`` 0.037 mm / 3.4e-6, robot 2's own map: landmark RMSE 0.6695 -> 0.6574 m and
NEES mean 6.70 -> 6.56 (the same change with the wildfire estimate: it is the relinearisation
timing); ``mrclam6_fastslam_unicycle_log`` 4.4e-13 m / 3.1e-14, metrics <= 5.2e-11 (rounding, the
scalar odometry path); ``two_robots_fastslam`` unchanged (bit-identical).

Checked, not re-pinned: the re-earned merges of issues 23/26 (a refused map merged only under a
transform it supports, a contradicting follower taken out, same-id fusion gated, unverified
landmark transforms needing a second method) leave all six fingerprints bit-identical: no pinned
run merged a refused map under an older transform, nor fused a same-id pair beyond the gate.

Re-pinned a fourth time, on purpose (issue 23, branch merge23, measured on its own base before the
merge with issue 24's smoother; the pin is of both together): RANSAC's refinement weighs by
the maps' shape covariances (gauge removed) and keeps a refined transform only if it explains the
hypothesis' supports no worse; the verify gate uses the shape covariances; a rival method vetoes
only on its own evidence; maps carry shape covariances and the aligned NEES uses them. Every run
changed; measured (global map, before -> after; RMSE in m, leader frame / aligned):

- ``two_robots``: RMSE 1.986 / 0.228 -> 2.023 / 0.136; NEES 7.75 / 0.24 -> 11.55 / 3.80.
- ``two_robots_fastslam``: RMSE 4.679 / 0.195 -> 4.594 / 0.220; NEES 26417 / 30.0 -> 26121 /
  52.1 (FastSLAM maps have no shape covariances: the change is the refinement's acceptance and
  support rules alone).
- ``four_robots_seed2``: RMSE 0.758 / 0.413 -> 0.719 / 0.349; NEES 1.93 / 1.95 -> 2.36 / 29.0
  (the aligned figure now uses the global map's shape covariances, which leave out how the
  global fit spreads one robot's placement error over the others' landmarks).
- ``bicycle_csv_log_seed3``: RMSE 1.500 / 0.367 -> 1.672 / 0.145; NEES 1.36 / 0.10 -> 1.63 / 2.87.
- ``mrclam6_smoother`` (240 s): RMSE 0.2230 / 0.0548 -> 0.2215 / 0.0548; NEES 3.96 / 0.23 ->
  4.04 / 7.08 (the joint map's exact shape covariance: its 15 landmarks' shape is about 1.9x
  overconfident on real data, which the frame covariance's drift hid).
- ``mrclam6_fastslam_unicycle_log``: RMSE 0.6267 / 0.0813 -> 0.6265 / 0.0805; NEES 6.98 / 0.233
  -> 6.92 / 0.230.

Re-pinned a fifth time, on purpose (issue 23, the smoother's NEES): only ``mrclam6_smoother``,
when the smoother's default landmark noise on real data went from the measured 0.131 m / 0.0083
rad to 0.8 m / 0.08 rad (a landmark's errors are correlated over the minutes a robot sees it:
``mrslam.config.RealDataConfig``). Global map (240 s), leader frame / aligned: RMSE 0.2215 /
0.0548 -> 0.2453 / 0.0458 m; NEES 4.04 / 7.08 -> 1.16 / 0.44. The other five are bit-identical.

Re-pinned a sixth time, on purpose (issue 23, the joint global map for every mission): a
simulated mission whose robots run the smoother with known association builds its final global map
as one factor graph of the robots' smoothers when ``team.global_map`` is unset (it was Kalman
fusion; ``mrslam.config.ScenarioConfig.map_fusion``), as the real-data missions already did. The
three smoother runs of the simulated road changed, leader frame / aligned, before -> after:

- ``two_robots``: RMSE 2.023 / 0.136 -> 4.137 / 0.134 m; NEES 11.55 / 3.80 -> 6.16 / 3.04.
- ``four_robots_seed2``: RMSE 0.719 / 0.349 -> 0.420 / 0.058 m; NEES 2.36 / 28.97 -> 0.74 / 1.31.
- ``bicycle_csv_log_seed3``: RMSE 1.672 / 0.145 -> 0.505 / 0.091 m; NEES 1.63 / 2.87 -> 0.94 /
  1.31.

The same robots merged and the same landmark counts; ``two_robots_fastslam`` and both MRCLAM runs
are bit-identical.

A fingerprint is the SHA-256 of the global map's arrays (ids, means, covariances, signatures,
counts, sources) and of the metrics as canonical JSON without wall-clock times, plus a few
readable figures for the diff when one changes.

Portable since a9f427c: the last bits of a run depend on the machine (Numba compiles the kernels
for its CPU, OpenBLAS picks its kernels by it): on an AMD EPYC, a9f427c's own code reproduced
only ``mrclam6_smoother`` of the digests pinned on the previous machine, the others differing in
the global map's mean-coordinate sum by 8e-15 (MRCLAM with FastSLAM) to 9.7e-5 m (two_robots, the
smoother: iSAM2's relinearisation decisions amplify the last bits). So the record also keeps the
global map's arrays and every metric, and ``machine`` says where it was taken: on that machine
the test demands the digests bit for bit, on any other the same landmarks, counts and sources
exactly and every mean, covariance and metric to rounding (``test_pinned_outputs.TOLERANCE``).
Re-pinned on the AMD EPYC from a9f427c's code, unchanged.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
PINNED = Path(__file__).with_name("pinned.json")
#: MRCLAM runs use the first seconds of dataset 6 only (the pin runs in the default test suite)
MRCLAM_UNTIL_S = 240.0
#: keys of the metrics that are wall-clock times or depend on them
TIMING_KEYS = frozenset({"wall_s", "speedup", "realtime_factor", "dataset"})


def data_dir() -> Path:
    return Path(os.environ.get("MRSLAM_DATA", ROOT.parent / "shared" / "data"))


def _without_timing(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _without_timing(v) for k, v in x.items() if k not in TIMING_KEYS}
    if isinstance(x, list | tuple):
        return [_without_timing(v) for v in x]
    if isinstance(x, np.ndarray):
        return _without_timing(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    return x


def _float_text(x: Any) -> Any:
    """Floats as their exact hex, so that the JSON digest is bit-exact."""
    if isinstance(x, dict):
        return {k: _float_text(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_float_text(v) for v in x]
    if isinstance(x, float):
        return x.hex()
    return x


def _flat(x: Any, path: str = "") -> dict[str, Any]:
    """A nested record's leaves by path (``/robots/1/ate_rmse_m``)."""
    if isinstance(x, dict):
        return {p: v for k, val in x.items() for p, v in _flat(val, f"{path}/{k}").items()}
    if isinstance(x, list):
        return {p: v for i, val in enumerate(x) for p, v in _flat(val, f"{path}/{i}").items()}
    return {path: x}


def machine() -> dict[str, str]:
    """What a run's last bits depend on besides the code: the CPU (Numba compiles for it,
    OpenBLAS picks its kernels by it: LLVM's name for it) and the numerical libraries'
    versions."""
    import platform
    from importlib.metadata import version

    from llvmlite import binding

    cpu = f"{platform.machine()} {binding.get_host_cpu_name()}"
    return {"cpu": cpu, **{lib: version(lib) for lib in ("numpy", "scipy", "gtsam", "numba")}}


def fingerprint(global_map: Any, metrics: dict[str, Any]) -> dict[str, Any]:
    """The pinned record of one run: digests of its global map and metrics (bit-exact, for the
    machine it was pinned on), the map's arrays and the metrics' leaves (compared to rounding on
    any other machine), and a summary."""
    m = global_map.map
    h = hashlib.sha256()
    for arr in (m.ids, m.means, m.covs, m.signatures, m.counts):
        a = np.ascontiguousarray(arr)
        h.update(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    h.update(json.dumps([sorted(dict(s).items()) for s in global_map.sources]).encode())
    clean = _without_timing(metrics)
    text = json.dumps(_float_text(clean), sort_keys=True)
    gm = clean.get("global_map", {})
    return {
        "global_map_sha256": h.hexdigest(),
        "metrics_sha256": hashlib.sha256(text.encode()).hexdigest(),
        "landmarks": len(m.ids),
        "robots": list(global_map.robots),
        "mean_xy_sum_m": float(np.sum(m.means)),
        "landmark_rmse_m": gm.get("landmark_rmse_m", gm.get("landmark_rmse_aligned_m")),
        "ids": np.asarray(m.ids).tolist(),
        "counts": np.asarray(m.counts).tolist(),
        "sources": [sorted(dict(s).items()) for s in global_map.sources],
        "means_m": np.asarray(m.means).tolist(),
        "covs_m2": np.asarray(m.covs).reshape(len(m.ids), -1).tolist(),
        "metrics": _flat(clean),
    }


# ---------------------------------------------------------------------- the runs
def _mission(config: str, overrides: dict[str, Any] | None = None) -> tuple[Any, Any]:
    from mrslam.io.scenario import load_scenario
    from mrslam.team import run_mission

    r = run_mission(load_scenario(CONFIGS / config, overrides or {}))
    return r.global_map, r.metrics()


def two_robots() -> tuple[Any, Any]:
    return _mission("two_robots.toml")


def two_robots_fastslam() -> tuple[Any, Any]:
    return _mission("two_robots.toml", {"filter": {"estimator": "fastslam"}})


def four_robots() -> tuple[Any, Any]:
    return _mission("four_robots.toml", {"seed": 2})


def bicycle_csv_log() -> tuple[Any, Any]:
    """two_robots written as a CSV mission log and run from disk."""
    from mrslam.io.csvlog import read_log, write_log
    from mrslam.io.scenario import load_scenario
    from mrslam.sim.events import simulation_events
    from mrslam.sim.scenario import simulate
    from mrslam.team import run_mission

    scenario = load_scenario(CONFIGS / "two_robots.toml", {"seed": 3})
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_log(Path(tmp) / "log", simulation_events(simulate(scenario)))
        r = run_mission(scenario, events=read_log(folder))
    return r.global_map, r.metrics()


def _mrclam6() -> Any:
    from mrslam.io.mrclam import load_mrclam

    return load_mrclam(data_dir() / "mrclam" / "MRCLAM_Dataset6")


def mrclam6_smoother() -> tuple[Any, Any]:
    from mrslam.config import RealDataConfig
    from mrslam.experiments.mrclam import run_mrclam
    from mrslam.scoring import score

    run = run_mrclam(_mrclam6(), RealDataConfig(until_s=MRCLAM_UNTIL_S))
    return run.global_map, score(run, run.truth)


def mrclam6_fastslam_unicycle_log() -> tuple[Any, Any]:
    """MRCLAM 6 written as a unicycle CSV log, run with FastSLAM 2.0 from disk."""
    from mrslam.config import RealDataConfig
    from mrslam.experiments.mrclam import run_events
    from mrslam.io.csvlog import read_log, write_log
    from mrslam.io.mrclam import mrclam_events
    from mrslam.scoring import score

    cfg = RealDataConfig(until_s=MRCLAM_UNTIL_S, estimator="fastslam", particles=30)
    with tempfile.TemporaryDirectory() as tmp:
        stream = mrclam_events(_mrclam6().until(MRCLAM_UNTIL_S), cfg.max_odometry_hold_s)
        folder = write_log(Path(tmp) / "log", stream)
        run = run_events(read_log(folder), cfg)
    return run.global_map, score(run, run.truth)


CASES: dict[str, Callable[[], tuple[Any, Any]]] = {
    "two_robots": two_robots,
    "two_robots_fastslam": two_robots_fastslam,
    "four_robots_seed2": four_robots,
    "bicycle_csv_log_seed3": bicycle_csv_log,
    "mrclam6_smoother": mrclam6_smoother,
    "mrclam6_fastslam_unicycle_log": mrclam6_fastslam_unicycle_log,
}
MRCLAM_CASES = frozenset({"mrclam6_smoother", "mrclam6_fastslam_unicycle_log"})


def compute(name: str) -> dict[str, Any]:
    gm, metrics = CASES[name]()
    return fingerprint(gm, metrics)


def record() -> dict[str, Any]:
    """Every case's fingerprint and the machine they were taken on."""
    return {"machine": machine(), "cases": {n: compute(n) for n in CASES}}


if __name__ == "__main__":
    if "--write" not in sys.argv:
        print(json.dumps(record(), indent=1))
    else:
        PINNED.write_text(json.dumps(record(), indent=1) + "\n")
        print(f"wrote {PINNED}")
