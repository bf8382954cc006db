"""Victoria Park cut into robots that only map alignment can merge, every merge scored against
the GPS (data-gated: skips without ``$MRSLAM_DATA/victoria_park``, fails under CI).

The park's trees stand in rows: two maps with no tree in common still give RANSAC a transform
that a handful of trees "support", and the support test passes it (its supports agree with it by
construction). Without the leader's evidence check (``merge_min_supports = 20``,
``merge_min_support_fraction = 0.25`` in configs/victoria_park.toml) the whole drive cut into 2
robots merged robot 2 146.5 m / 61 deg off the GPS at 60 s, and cut into 4, robots 2 and 3 about
80 m off. Measured (:func:`merge_scores`; the whole drive cut into 2 and 4, and the first 400 s
cut into 2) the wrong transforms have 5-11 supports, 0.09-0.17 of the signature overlap, and
lie 39.5-164 m off the GPS-implied transform; the right ones 28-118 supports, 0.33-1.10 of the
overlap.

The GPS-implied transform (``T_gps_leader^-1 T_gps_follower``, each robot's whole trajectory
fitted to the GPS) is itself only good to a few metres and degrees: each robot's map and path
bend, and the whole-path fit averages the bend. Robot 4's merges (56-95 supports, median
residual 0.26-0.40 m) are 5.2-5.4 m / 3.8-4.0 deg from it, but 1.0-1.5 m / 0.2-0.4 deg from the
transform implied by fitting only the poses where the two paths overlap. Hence the tolerance
here, :data:`TOL_M` and :data:`TOL_DEG`, far from every wrong transform.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from mrslam.config import MissionFileConfig
from mrslam.experiments.sources import run_source
from mrslam.experiments.victoria_park import MergeScore, merge_scores, merged_gps_rmse
from mrslam.scoring.gps import implied_transform, transform_offset
from mrslam.team.result import MissionRun

REPO = Path(__file__).resolve().parents[2]
#: an accepted merge is at most this far from the GPS-implied transform (measured: 5.43 m and
#: 5.36 deg at worst, on the whole drive cut into 2 and 4)
TOL_M, TOL_DEG = 6.0, 6.0
#: a transform refused for too little evidence is a wrong one: at least this far (measured 39.5 m)
WRONG_M = 30.0


def _run(vp_dir: Path, robots: tuple[int, ...], until_s: float | None = None) -> MissionRun:
    cfg = MissionFileConfig.model_validate(
        tomllib.loads((REPO / "configs" / "victoria_park.toml").read_text()))
    mission = cfg.mission.with_(robots=robots, until_s=until_s)
    assert mission.merge_min_supports == 20 and mission.merge_min_support_fraction == 0.25
    return run_source("victoria_park", vp_dir, mission)


def _weak(s: MergeScore) -> bool:
    return s.check.startswith("refused: too little evidence for a data association transform")


def _check_scores(run: MissionRun, scores: list[MergeScore]) -> None:
    accepted = [s for s in scores if s.accepted]
    assert accepted and len(scores) == len(run.arrivals)
    for s in accepted:
        assert s.error_m < TOL_M and s.error_deg < TOL_DEG, s.line()
    for s in filter(_weak, scores):
        # refused by the evidence check alone: it passed the support test before it
        assert s.method == "data_association" and s.error_m > WRONG_M, s.line()
    # the transforms in use at the end, each robot's whole trajectory fitted to the GPS
    assert run.truth is not None and run.truth.gps
    fits = {r: run.truth.gps[r].fit(tr.times_s, tr.est_pose[:, :2]).T_gps_est
            for r, tr in run.robots.items()}
    assert set(run.transforms) == set(run.robots) - {run.leader_id}
    for f, T in run.transforms.items():
        m, deg = transform_offset(T, implied_transform(fits[run.leader_id], fits[f]))
        assert m < TOL_M and deg < TOL_DEG, (f, m, deg)


@pytest.mark.slow
def test_the_drive_cut_into_four_merges_every_robot_and_refuses_the_wrong_transforms(
        vp_dir: Path) -> None:
    # the whole drive (1,549 s) as 4 robots of 387 s (about 90 s wall on one core)
    run = _run(vp_dir, (1, 2, 3, 4))
    scores = merge_scores(run)
    _check_scores(run, scores)
    assert run.global_map.robots == (1, 2, 3, 4)
    # measured: robot 2 refused at 60 and 120 s (78.5 m, 166 deg off), robot 3 at 60-240 s
    # (40-80 m off); robot 4 never (it starts where robot 1 does: 56 supports at 60 s)
    weak = {f: sum(1 for s in scores if _weak(s) and s.follower_id == f) for f in (2, 3, 4)}
    assert weak == {2: 2, 3: 4, 4: 0}
    first = {f: min(s.time_s for s in scores if s.accepted and s.follower_id == f)
             for f in (2, 3, 4)}
    assert first == {2: pytest.approx(180.0, abs=1.0), 3: pytest.approx(300.0, abs=1.0),
                     4: pytest.approx(60.0, abs=1.0)}
    # trees the robots share are fused: the global map (measured 897 trees) is well below the
    # robots' maps together
    n_robots = sum(len(tr.map) for tr in run.robots.values())
    assert 800 < len(run.global_map) < 0.9 * n_robots
    # the merged trajectories fitted to the GPS at once (measured 4.91 m: robot 4's bend)
    assert merged_gps_rmse(run) < 6.0


@pytest.mark.slow
def test_a_shortened_drive_cut_into_two_keeps_the_right_merge(vp_dir: Path) -> None:
    # the first 400 s as 2 robots of 200 s (about 15 s wall): right at 60 s (28 supports,
    # 0.73 m, 1.87 deg), a chance alignment at 120 s (8 supports, 42 m, 106 deg off) that
    # replaced it without the check, right again at 180 s (92 supports)
    run = _run(vp_dir, (1, 2), until_s=400.0)
    scores = merge_scores(run)
    _check_scores(run, scores)
    assert [(round(s.time_s), s.accepted, _weak(s)) for s in scores] == [
        (60, True, False), (120, False, True), (180, True, False)]
    assert run.global_map.robots == (1, 2)
    # the final transform meets the target (1.0 m, 2 deg; measured 0.35 m, 0.88 deg)
    assert scores[-1].error_m < 1.0 and scores[-1].error_deg < 2.0
    assert merged_gps_rmse(run) < 2.5
