"""Truth that starts late, has gaps or misses the run (issue 28): the trajectory is scored where
the truth covers it, the rest is reported, and ``metrics.json`` claims nothing not computed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from synthetic_logs import write_two_robot_log

from mrslam.config import RealDataConfig
from mrslam.experiments.mrclam import run_events
from mrslam.io.csvlog import read_log
from mrslam.scoring import score

CFG = RealDataConfig(robots=(1, 2))


def _keep_truth(log: Path, keep: object) -> None:
    """Keep only the ``groundtruth.csv`` rows ``keep(t_s, robot_id)`` accepts."""
    path = log / "groundtruth.csv"
    lines = path.read_text().splitlines()
    out = [lines[0]] + [ln for ln in lines[1:]
                        if keep(float(ln.split(",")[0]), int(ln.split(",")[1]))]  # type: ignore[operator]
    path.write_text("\n".join(out) + "\n")


def _leaves(x: object) -> list[object]:
    if isinstance(x, dict):
        return [v for y in x.values() for v in _leaves(y)]
    if isinstance(x, list):
        return [v for y in x for v in _leaves(y)]
    return [x]


def test_late_and_gappy_truth_is_scored_where_it_covers_and_the_rest_reported(
        tmp_path: Path) -> None:
    log = write_two_robot_log(tmp_path / "late", ids=True, signatures=False)
    # robot 1's truth starts 0.1 s after its first odometry row (500 s); robot 2's has a gap
    _keep_truth(log, lambda t, r: not ((r == 1 and t < 500.05) or (r == 2 and 520.05 < t < 525.05)))
    run = run_events(read_log(log), CFG)
    m = score(run, run.truth)
    r1, r2 = m["robots"]["1"], m["robots"]["2"]  # type: ignore[index]
    t1, t2 = run.robots[1].times_s, run.robots[2].times_s
    # robot 1: scored on the instants from 500.1 s on, in no frame that needs its start pose
    assert math.isclose(r1["groundtruth_starts_late_s"], 0.1, abs_tol=1e-9)
    assert math.isclose(r1["groundtruth_coverage"], float(np.mean(t1 >= 500.1 - 1e-9)))
    assert 0.0 < r1["ate_rmse_m"] < 0.3
    assert "rmse_own_frame_m" not in r1 and "pose_rmse_m" not in r1
    assert "own_frame" in r1
    assert m["transforms"]["2"]["T_true"] is None  # type: ignore[index]
    # robot 2: nothing interpolated across the 5.1 s gap
    (a, b), = r2["groundtruth_gaps_s"]
    assert math.isclose(a, 20.0, abs_tol=1e-6) and math.isclose(b, 25.1, abs_tol=1e-6)
    inside = (t2 > 520.0 + 1e-9) & (t2 < 525.1 - 1e-9)
    assert math.isclose(r2["groundtruth_coverage"], 1.0 - float(np.mean(inside)))
    assert 0.0 < r2["rmse_own_frame_m"] < 0.5
    note = m["trajectory_error"]
    assert isinstance(note, str)
    assert (f"robot 1: scored {100 * r1['groundtruth_coverage']:.1f}% of the trajectory; "
            "truth starts 0.100 s late") in note
    assert "robot 2: scored" in note and "1 gap(s) in the truth" in note
    assert not any(isinstance(v, float) and not math.isfinite(v) for v in _leaves(m))


def test_truth_that_misses_the_run_is_not_claimed(tmp_path: Path) -> None:
    log = write_two_robot_log(tmp_path / "none", ids=True, signatures=False)
    path = log / "groundtruth.csv"  # robot 1's true poses: 100 s after its run ended
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0]] + [
        ln if ln.split(",")[1] == "2" else f"{float(ln.split(',')[0]) + 100.0!r},"
        + ln.split(",", 1)[1] for ln in lines[1:]]) + "\n")
    run = run_events(read_log(log), CFG)
    m = score(run, run.truth)
    r1 = m["robots"]["1"]  # type: ignore[index]
    assert "ate_rmse_m" not in r1 and r1["groundtruth_coverage"] == 0.0
    assert r1["trajectory"] == "not scored: its true poses cover 0 of its 321 instants"
    note = m["trajectory_error"]
    assert isinstance(note, str)
    assert note.startswith("computed for robot(s) 2 (ate_rmse_m)")
    assert "robot 1: not scored" in note
    assert "ate_rmse_m" in m["robots"]["2"]  # type: ignore[index]
