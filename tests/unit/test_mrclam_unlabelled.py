"""``mrslam mrclam PATH --association unknown``: no estimator, thinning or leader sees MRCLAM's
barcodes (neither as ids nor as the signatures ``(subject, 0)`` they also are under known
association); the barcodes reach the scoring only, through ``SourceTruth.measurement_ids``, as an
unlabelled CSV log's labels do."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.config import RealDataConfig
from mrslam.events import EventLog, Scan
from mrslam.experiments.sources import open_source, run_source
from mrslam.scoring import score
from mrslam.team import engine

DATASET = "MRCLAM_Dataset1"
ROBOTS = (1, 2)
UNTIL_S = 200.0


@pytest.fixture(scope="module")
def folder(data_dir: Path) -> Path:
    f = data_dir / "mrclam" / DATASET
    if not (f / "Robot1_Odometry.dat").is_file():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{f} is missing under CI (set MRSLAM_DATA)")
        pytest.skip(f"{f} not found")
    return f


@pytest.fixture
def engine_streams(monkeypatch: pytest.MonkeyPatch) -> list[EventLog]:
    """Every stream the mission engine runs (:func:`mrslam.team.engine.run_engine` wrapped)."""
    seen: list[EventLog] = []
    real = engine.run_engine

    def spy(stream: EventLog, *args: object, **kwargs: object) -> None:
        seen.append(stream)
        real(stream, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(engine, "run_engine", spy)
    return seen


def _scans(stream: EventLog) -> list[Scan]:
    return [e for e in stream if isinstance(e, Scan)]


def _labels_in_order(stream: EventLog) -> dict[int, np.ndarray]:
    """Each robot's measurement labels from its time origin on, in the order it made them."""
    starts = stream.starts()
    return {r: np.concatenate([e.ids for e in _scans(stream)
                               if e.robot_id == r and e.t_s >= starts[r]])
            for r in stream.robot_ids}


@pytest.mark.parametrize("estimator", ["fastslam", "smoother"])
def test_unknown_association_hides_the_barcodes_and_scores_with_them(
        folder: Path, engine_streams: list[EventLog], estimator: str) -> None:
    cfg = RealDataConfig(robots=ROBOTS, until_s=UNTIL_S, association="unknown",
                         estimator=estimator, particles=30)
    run = run_source("mrclam", folder, cfg)
    (seen,) = engine_streams
    scans = _scans(seen)
    assert len(scans) > 500
    assert not any(np.any(s.ids >= 0) for s in scans)
    assert not any(np.any(s.signatures != 0) for s in scans)
    # the same dataset under known association carries them (the check above can fail)
    known, _ = open_source("mrclam", folder, cfg.with_(association="known"))
    k_scans = _scans(known)
    assert [(s.t_s, s.robot_id) for s in k_scans] == [(s.t_s, s.robot_id) for s in scans]
    assert all(np.array_equal(a.z, b.z) for a, b in zip(k_scans, scans, strict=True))
    assert all(np.all(s.ids >= 0) and np.array_equal(s.signatures[:, 0], s.ids)
               for s in k_scans)
    # the barcodes go to the scoring only: each robot's, in the order it measured
    labels = _labels_in_order(known)
    assert set(run.truth.measurement_ids) == set(ROBOTS)
    for r in ROBOTS:
        assert np.array_equal(run.truth.measurement_ids[r], labels[r])
    assert not run.ids_are_labels
    assert np.all(run.global_map.map.signatures == 0)  # the leader got no signature either

    # the run completed and its maps are scored against the surveyed landmarks
    m = score(run, run.truth)
    gm = m["global_map"]
    assert gm["robots_merged"] == [1, 2]
    assert gm["without_truth"] == 0  # every landmark traced to a surveyed one by its labels
    assert gm["true_landmarks_mapped"] >= 10
    assert math.isfinite(gm["landmark_rmse_aligned_m"])
    for r in ("1", "2"):
        mp = m["robots"][r]["map"]
        assert mp["without_truth"] == 0 and mp["true_landmarks_mapped"] >= 8
        # measured (200 s): robot 1 0.27 m (FastSLAM) / 0.26 m (smoother); robot 2 1.6 / 0.84 m
        assert 0.0 < mp["landmark_rmse_aligned_m"] < 2.5


def test_the_cli_runs_mrclam_unlabelled(folder: Path, engine_streams: list[EventLog],
                                       tmp_path: Path) -> None:
    out = tmp_path / "res"
    res = CliRunner().invoke(app, [
        "mrclam", str(folder), "--robots", "1,2", "--until", "150", "--association", "unknown",
        "--estimator", "fastslam", "--particles", "30", "--no-figures", "--out", str(out)])
    assert res.exit_code == 0, res.output
    (seen,) = engine_streams
    scans = _scans(seen)
    assert scans and not any(np.any(s.ids >= 0) or np.any(s.signatures != 0) for s in scans)
    assert json.loads((out / "config.json").read_text())["association"] == "unknown"
    m = json.loads((out / "metrics.json").read_text())
    gm = m["global_map"]
    assert gm["without_truth"] == 0 and gm["true_landmarks_mapped"] >= 8
    assert math.isfinite(gm["landmark_rmse_aligned_m"])
    assert "RMSE" in res.output and "vs the surveyed landmarks" in res.output
