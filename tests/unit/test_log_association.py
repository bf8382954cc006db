"""Logs as a user brings them (issue 28): labelled logs with empty signature columns merge,
unlabelled logs run with unknown association (by signature, or by geometry alone)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from synthetic_logs import write_two_robot_log

from mrslam.config import RealDataConfig
from mrslam.errors import DataError, InputError
from mrslam.experiments.mrclam import run_events
from mrslam.io.csvlog import read_log
from mrslam.scoring import score
from mrslam.team.result import MissionRun

FASTSLAM = {"estimator": "fastslam", "particles": 30}


def _assert_merged_right(run: MissionRun) -> None:
    """Both robots in the global map, every transform accepted close to the true one, 15
    landmarks in the global map (the world's 15: no duplicates)."""
    assert run.global_map.robots == (1, 2)
    assert len(run.global_map.map) == 15
    assert run.arrivals and all(a.success for a in run.arrivals)
    for a in run.arrivals:
        err = a.error
        assert err is not None
        assert err[0] < 0.3 and err[1] < 0.3 and err[2] < 0.05, (a.reason, err)


@pytest.mark.parametrize("estimator", ["smoother", "fastslam"])
def test_a_labelled_log_with_empty_signature_columns_merges(tmp_path: Path,
                                                            estimator: str) -> None:
    log = write_two_robot_log(tmp_path / "ids", ids=True, signatures=False)
    assert ",,\n" in (log / "landmarks.csv").read_text()  # the signature cells are empty
    cfg = RealDataConfig(robots=(1, 2), estimator=estimator, particles=30)
    run = run_events(read_log(log), cfg)
    _assert_merged_right(run)
    # the overlap is counted by id: what the record's own true overlap says
    assert all(a.overlap == a.overlap_true for a in run.arrivals)
    m = score(run, run.truth)
    gm = m["global_map"]
    assert isinstance(gm, dict)
    assert gm["duplicates"] == 0 and gm["true_landmarks_mapped"] == 15
    assert gm["landmark_rmse_aligned_m"] < 0.15


@pytest.mark.parametrize("estimator", ["smoother", "fastslam"])
def test_a_signatures_only_log_runs_with_unknown_association(tmp_path: Path,
                                                             estimator: str) -> None:
    log = write_two_robot_log(tmp_path / "sig", ids=False, signatures=True)
    stream = read_log(log)
    assert all(np.all(e.ids < 0) for e in stream if hasattr(e, "ids"))
    cfg = RealDataConfig(robots=(1, 2), association="unknown", sigma_diameter_m=0.02,
                         estimator=estimator, particles=30)
    run = run_events(stream, cfg)
    _assert_merged_right(run)
    assert any(a.overlap >= cfg.overlap_threshold for a in run.arrivals)  # by signature


@pytest.mark.parametrize("estimator", ["smoother", "fastslam"])
def test_a_log_without_labels_or_signatures_merges_by_geometry(tmp_path: Path,
                                                               estimator: str) -> None:
    log = write_two_robot_log(tmp_path / "bare", ids=False, signatures=False)
    stream = read_log(log)  # a row with neither a label nor a signature is valid
    cfg = RealDataConfig(robots=(1, 2), association="unknown", estimator=estimator,
                         particles=30)
    run = run_events(stream, cfg)
    _assert_merged_right(run)
    # every landmark looks alike: the signature overlap says nothing, RANSAC on geometry decides
    assert all(a.overlap <= 1 and a.method == "data_association" for a in run.arrivals)


def test_an_unlabelled_known_run_says_how(tmp_path: Path) -> None:
    # the joint global map (one graph of the robots' smoothers) needs the landmarks' ids
    with pytest.raises(InputError, match=r"global_map"):
        RealDataConfig(association="unknown", estimator="smoother", global_map="joint")
    stream = read_log(write_two_robot_log(tmp_path / "sig", ids=False))
    with pytest.raises(DataError, match=r"without a landmark_id; association 'known' needs every "
                                        r"landmark_id.*association = 'unknown'"):
        run_events(stream, RealDataConfig(robots=(1, 2)))


def test_a_labelled_log_run_unlabelled_is_scored_by_its_labels(tmp_path: Path) -> None:
    """Unknown association on a labelled log: the filters never see a label (not even to thin
    by), the labels score the maps afterwards; an unlabelled log's maps are not scored."""
    cfg = RealDataConfig(robots=(1, 2), association="unknown", sigma_diameter_m=0.02, **FASTSLAM)
    run = run_events(read_log(write_two_robot_log(tmp_path / "l", ids=True)), cfg)
    assert all(np.all(r.map.ids >= 0) for r in run.robots.values())
    gm = score(run, run.truth)["global_map"]
    assert isinstance(gm, dict)
    assert gm["duplicates"] == 0 and gm["true_landmarks_mapped"] == 15
    assert gm["without_truth"] == 0 and gm["landmark_rmse_aligned_m"] < 0.15
    bare = run_events(read_log(write_two_robot_log(tmp_path / "u", ids=False)), cfg)
    gm = score(bare, bare.truth)["global_map"]
    assert isinstance(gm, dict)
    assert gm["without_truth"] == 15 and "duplicates" not in gm
    assert "landmark_rmse_aligned_m" not in gm and "landmark_rmse_m" not in gm
