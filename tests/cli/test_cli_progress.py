"""Long commands say what they do before their first result: ``reproduce`` and ``experiment
planning`` print a status line and their plan before any run or pair is computed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.errors import MrSlamError

runner = CliRunner()


def test_reproduce_speaks_before_the_first_run(monkeypatch: pytest.MonkeyPatch,
                                               tmp_path: Path) -> None:
    calls: list[str] = []

    def fake(out: Path, experiments: Any, **kw: Any) -> Any:
        calls.append("reproduce")
        kw["on_start"](464, 3)
        raise MrSlamError("stopped before any run")

    monkeypatch.setattr("mrslam.experiments.reproduce.reproduce", fake)
    res = runner.invoke(app, ["reproduce", "--quick", "--out", str(tmp_path / "q")])
    assert calls == ["reproduce"] and res.exit_code == 1
    lines = res.output.splitlines()
    assert lines[0].startswith(f"reproduce: planning the runs into {tmp_path / 'q'}")
    assert lines[1].startswith("reproduce: 464 runs, 3 already done")


def test_planning_experiment_speaks_before_the_first_pair(monkeypatch: pytest.MonkeyPatch,
                                                          tmp_path: Path) -> None:
    def fake(*args: Any, progress: Any = None, **kw: Any) -> Any:
        assert progress is not None
        progress(0, 6)
        raise MrSlamError("stopped before any pair")

    monkeypatch.setattr("mrslam.experiments.planning.run_planning_experiment", fake)
    res = runner.invoke(app, ["experiment", "planning", str(tmp_path), "--pairs", "6",
                              "--out", str(tmp_path / "pl")])
    assert res.exit_code == 1
    assert res.output.splitlines()[0].startswith(
        "planning experiment: 6 start/goal pairs on each of 1 map(s)")
