"""``mrslam run FILE`` runs any source: a real-data mission file (``[source]``, ``[mission]``)
gives the same run as ``mrslam mrclam`` with the same settings, and its errors name the field."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.config import MissionFileConfig, RealDataConfig

REPO = Path(__file__).resolve().parents[2]
TIMING = {"wall_s", "speedup", "dataset"}


def _untimed(x: object) -> object:
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items() if k not in TIMING}
    return x


def test_the_mrclam6_file_states_the_real_data_defaults() -> None:
    cfg = MissionFileConfig.model_validate(tomllib.loads(
        (REPO / "configs" / "mrclam6.toml").read_text()))
    assert cfg.source.kind == "mrclam" and cfg.source.path == "mrclam/MRCLAM_Dataset6"
    assert cfg.mission == RealDataConfig()


def _mission_file(folder: Path, data_dir: Path, **mission: object) -> Path:
    text = (REPO / "configs" / "mrclam6.toml").read_text()
    data = tomllib.loads(text)
    data["source"]["path"] = str(data_dir / "mrclam" / "MRCLAM_Dataset6")
    data["mission"].update(mission)
    lines = [f'name = "{data["name"]}"', "[source]"]
    lines += [f"{k} = {json.dumps(v)}" for k, v in data["source"].items()]
    lines += ["[mission]"] + [f"{k} = {json.dumps(v)}" for k, v in data["mission"].items()]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "mission.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_run_of_a_mission_file_is_the_mrclam_command(data_dir: Path, tmp_path: Path) -> None:
    f = _mission_file(tmp_path, data_dir, robots=[1, 2, 3], until_s=60.0)
    a, b = tmp_path / "a", tmp_path / "b"
    res = CliRunner().invoke(app, ["run", str(f), "--out", str(a)])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(app, ["mrclam", str(data_dir / "mrclam" / "MRCLAM_Dataset6"),
                                   "--robots", "1,2,3", "--until", "60", "--out", str(b)])
    assert res.exit_code == 0, res.output
    ma = json.loads((a / "metrics.json").read_text())
    mb = json.loads((b / "metrics.json").read_text())
    assert _untimed(ma) == _untimed(mb) and ma["robots_run"] == [1, 2, 3]
    ga, gb = np.load(a / "global_map.npz"), np.load(b / "global_map.npz")
    assert set(ga.files) == set(gb.files)
    for k in ga.files:
        np.testing.assert_array_equal(ga[k], gb[k])
    # the command line's overrides apply to the file's settings
    c = tmp_path / "c"
    res = CliRunner().invoke(app, ["run", str(f), "--estimator", "fastslam", "--particles", "10",
                                   "--out", str(c)])
    assert res.exit_code == 0, res.output
    cfg = json.loads((c / "config.json").read_text())
    assert cfg["estimator"] == "fastslam" and cfg["particles"] == 10


@pytest.mark.parametrize("source, mission, text", [
    ('kind = "mrclam"', "", "source.path"),
    ('kind = "mrclam"\npath = "no/such/folder"', "", "folder 'no/such/folder' not found"),
    ('kind = "tape"\npath = "mrclam/MRCLAM_Dataset6"', "", "unknown source 'tape'"),
    ('kind = "mrclam"\npath = "mrclam/MRCLAM_Dataset6"', "particle = 5", "mission.particle"),
    ('kind = "mrclam"\npath = "mrclam/MRCLAM_Dataset6"', "sigma_v_mps = -1.0",
     "mission.sigma_v_mps"),
    ('kind = "mrclam"\npath = "mrclam/MRCLAM_Dataset6"', "leader_id = 7",
     "leader 7 is not among the robots"),
])
def test_a_bad_mission_file_is_one_line_naming_the_field(tmp_path: Path, data_dir: Path,
                                                         source: str, mission: str,
                                                         text: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(f'name = "bad"\n[source]\n{source}\n[mission]\n{mission}\n')
    res = CliRunner().invoke(app, ["run", str(f), "--out", str(tmp_path / "o")])
    assert res.exit_code == 1, res.output
    assert text in res.output and res.output.strip().count("\n") == 0, res.output


def test_simulation_flags_are_refused_for_a_mission_file(tmp_path: Path, data_dir: Path) -> None:
    f = _mission_file(tmp_path, data_dir)
    res = CliRunner().invoke(app, ["run", str(f), "--association", "unknown"])
    assert res.exit_code == 1 and "--association: a simulated mission's option" in res.output


def test_the_schema_of_a_mission_file() -> None:
    res = CliRunner().invoke(app, ["config", "schema", "--real-data"])
    assert res.exit_code == 0
    schema = json.loads(res.output)
    assert set(schema["properties"]) == {"name", "source", "mission"}
    assert "landmark_interval_s" in schema["$defs"]["RealDataConfig"]["properties"]


@pytest.mark.parametrize("command", [["leader"], ["robot", "--id", "2"],
                                     ["team", "run", "--processes"]])
@pytest.mark.parametrize("file", ["mrclam6.toml", "victoria_park.toml"])
def test_the_networked_team_refuses_a_log_beside_a_mission_file(
        command: list[str], file: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # a mission file's [source] names its data: a --log beside it is refused in one line that
    # names the option and the file, before any transport or data is touched
    monkeypatch.setenv("MRSLAM_TEAM_KEY", "ab" * 32)
    path = REPO / "configs" / file
    args = [*command[:2], str(path), *command[2:]] if command[0] == "team" else [
        command[0], str(path), *command[1:]]
    args += ["--log", str(tmp_path)]
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "o")] if command[0] != "robot"
                             else args)
    assert res.exit_code == 1, res.output
    assert f"--log: {path} is a real-data mission file" in res.output
    assert res.output.strip().count("\n") == 0, res.output
    assert not (tmp_path / "o").exists()


def test_the_smoother_on_the_victoria_park_file_runs_without_fastslams_drop(
        vp_dir: Path, tmp_path: Path) -> None:
    """``configs/victoria_park.toml`` is tuned for FastSLAM (drop_misses = 5, FastSLAM's
    spurious-landmark drop); ``--estimator smoother`` runs it without the drop and says so,
    instead of refusing the file it was given."""
    text = (REPO / "configs" / "victoria_park.toml").read_text()
    text = text.replace('path = "victoria_park"', f'path = "{vp_dir}"')
    text = text.replace("[mission]\n", "[mission]\nuntil_s = 15.0\n", 1)
    f = tmp_path / "vp.toml"
    f.write_text(text)
    res = CliRunner().invoke(app, ["run", str(f), "--estimator", "smoother", "--no-figures",
                                   "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert "drop_misses = 5 is FastSLAM's spurious-landmark drop" in res.output
    cfg = json.loads((tmp_path / "out" / "config.json").read_text())
    assert cfg["estimator"] == "smoother" and cfg["drop_misses"] == 0
