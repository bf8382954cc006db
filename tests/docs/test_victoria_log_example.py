"""The worked example of docs/log_format.md: Victoria Park's first 120 s converted to a CSV log by
docs/examples/victoria_to_log.py, checked, run and scored; the same run as the Victoria Park
source's (the conversion loses nothing)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.experiments.sources import run_source
from mrslam.io.scenario import load_mission_file
from mrslam.scoring import score

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "victoria_to_log.py"


def test_victoria_park_as_a_log_runs_end_to_end(vp_dir: Path, tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("victoria_to_log", EXAMPLE)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mission = mod.convert(vp_dir, tmp_path, 120.0)
    check = CliRunner().invoke(app, ["log", "check", str(tmp_path / "log")])
    assert check.exit_code == 0, check.output
    assert "ackermann odometry" in check.output and "40 Hz" in check.output
    assert "matched by signature" in check.output
    assert "against GPS positions after an SE(2) fit" in check.output
    res = CliRunner().invoke(app, ["run", str(mission), "--out", str(tmp_path / "result")])
    assert res.exit_code == 0, res.output
    got = json.loads((tmp_path / "result" / "metrics.json").read_text())
    r1 = got["robots"]["1"]
    assert 0.0 < r1["gps_rmse_m"] < r1["odometry_gps_rmse_m"]  # better than dead reckoning
    # the Victoria Park source with the same settings gives the same run
    cfg = load_mission_file(mission)[0].mission.with_(until_s=120.0)
    run = run_source("victoria_park", vp_dir, cfg)
    want = score(run, run.truth)
    assert want["robots"]["1"]["gps_rmse_m"] == r1["gps_rmse_m"]  # type: ignore[index]
    assert want["global_map"]["landmarks"] == got["global_map"]["landmarks"]  # type: ignore[index]
