"""Victoria Park through the one mission (data-gated: skips without
``$MRSLAM_DATA/victoria_park``, fails under CI): unlabelled trees mapped by FastSLAM 2.0's
per-particle association with their diameters, the Ackermann car, the GPS as the only truth; and
the drive cut into two robots that only map alignment can merge."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from mrslam.config import MissionFileConfig, RealDataConfig
from mrslam.errors import InputError
from mrslam.experiments.sources import run_source
from mrslam.scoring import score

REPO = Path(__file__).resolve().parents[2]


def _mission(**changes: object) -> RealDataConfig:
    cfg = MissionFileConfig.model_validate(
        tomllib.loads((REPO / "configs" / "victoria_park.toml").read_text()))
    return cfg.mission.with_(**changes)


def _finite(x: object) -> bool:
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, list):
        return all(_finite(v) for v in x)
    return not (isinstance(x, float) and not math.isfinite(x))


def test_the_first_two_minutes_track_the_gps_far_better_than_dead_reckoning(
        vp_dir, tmp_path: Path) -> None:
    from dataclasses import replace

    from mrslam.scoring.gps import GpsTruth
    from mrslam.scoring.score import robot_gps_fits
    from mrslam.viz.run_figures import run_figures

    run = run_source("victoria_park", vp_dir, _mission(until_s=120.0))
    m = score(run, run.truth)
    r = m["robots"]["1"]  # type: ignore[index]
    # measured at 1.03 m (dead reckoning 1.50 m) on the 120 s; GPS noise alone is ~0.4 m
    assert r["gps_rmse_m"] < 2.0 and r["gps_rmse_m"] < r["odometry_gps_rmse_m"]
    assert r["gps_fixes_used"] > 300 and r["scans"] > 500
    gm = m["global_map"]
    # trees, not every detection; the spurious ones dropped (measured: 111 trees, 143 without
    # the drop, at the same 1.03 m)
    assert isinstance(gm, dict) and 80 < gm["landmarks"] < 130
    assert "duplicates" not in gm and "surveyed trees" in str(gm["map_score"])
    assert "GPS" in str(m["trajectory_error"]) and _finite(m)
    # the figure over the GPS, its error curve the score's
    assert tmp_path / "gps.png" in run_figures(tmp_path, run, per_robot=True)
    assert robot_gps_fits(run)[1].rmse_m == pytest.approx(r["gps_rmse_m"], rel=1e-12)
    # GPS fixes that no estimate meets in time: no GPS figure, and no error either
    late = {i: GpsTruth.from_fixes(g.t_s + 1e5, g.xy) for i, g in run.truth.gps.items()}
    off = replace(run, truth=replace(run.truth, gps=late))
    assert not robot_gps_fits(off) and (tmp_path / "off" / "gps.png") not in run_figures(
        tmp_path / "off", off)


@pytest.mark.slow
def test_the_drive_cut_into_two_robots_is_merged_by_map_alignment(vp_dir) -> None:
    # the robots never see each other: only RANSAC on the trees (with their diameters) can
    # merge them; both trajectories keep to the GPS
    run = run_source("victoria_park", vp_dir, _mission(until_s=400.0, robots=(1, 2)))
    m = score(run, run.truth)
    assert run.global_map.robots == (1, 2)
    first = next(a for a in run.arrivals if a.accepted)
    assert first.method == "data_association" and first.overlap >= 10
    for r in ("1", "2"):
        rm = m["robots"][r]  # type: ignore[index]
        assert rm["gps_rmse_m"] < 3.0 < rm["odometry_gps_rmse_m"]


def test_victoria_park_settings_are_checked(vp_dir) -> None:
    with pytest.raises(InputError, match="drop_misses needs association 'unknown' and "
                                         "estimator 'fastslam'"):
        _mission(estimator="smoother")
    with pytest.raises(InputError, match="global_map: 'joint' needs estimator 'smoother' and "
                                         "association 'known'"):
        _mission(estimator="smoother", drop_misses=0, global_map="joint")
    assert _mission(estimator="smoother", drop_misses=0).map_fusion == "intersection"
    with pytest.raises(InputError, match=r"robots: a Victoria Park drive cut into 1 robot"):
        run_source("victoria_park", vp_dir, _mission(robots=(2,), leader_id=2, until_s=10.0))
