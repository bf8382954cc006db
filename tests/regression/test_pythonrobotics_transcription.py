"""The PythonRobotics FastSLAM 2.0 transcription behind benchmarks/bench_pythonrobotics.py: its
resampling aliases particles (as the original does), the fixed variant does not, and both
track the circle scenario."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from mrslam.sim.circle import circle_stream
from pythonrobotics_fastslam2 import PythonRoboticsFastSlam2


def _run(fix: bool, steps: int = 60) -> tuple[PythonRoboticsFastSlam2, float, int]:
    s = circle_stream(0)
    pr = PythonRoboticsFastSlam2(10, 8, np.random.default_rng(0), fix_resampling=fix)
    sq, shared = 0.0, 0
    for t in range(steps):
        (v, w), (z, ids) = s.odometry[t], s.scans[t]
        est = pr.step(float(v), float(w), z, ids)
        sq += float(np.sum((est[:2] - s.truth[t, :2]) ** 2))
        shared = max(shared, pr.shared_maps())
    return pr, float(np.sqrt(sq / steps)), shared


def test_published_resampling_aliases_maps_and_fixed_does_not():
    pr, rmse, shared = _run(fix=False)
    assert shared > 0  # particles hold views of one another's landmark arrays
    ps = pr.particles
    pairs = [(a, b) for i, a in enumerate(ps) for b in ps[i + 1:]
             if np.shares_memory(a.lm, b.lm)]
    assert pairs  # the last resampling left some particles on one landmark array
    a, b = pairs[0]
    a.lm[0, 0] += 1.0  # so a landmark update of one is an update of the other
    assert b.lm[0, 0] == a.lm[0, 0]
    _, rmse_fixed, shared_fixed = _run(fix=True)
    assert shared_fixed == 0
    assert rmse < 3.0 and rmse_fixed < 3.0
