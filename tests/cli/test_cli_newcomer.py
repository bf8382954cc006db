"""What a newcomer meets first: --version, help texts, error messages, exit codes."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest
import typer
from typer.core import TyperGroup, TyperOption
from typer.testing import CliRunner

from mrslam import __version__
from mrslam.cli import EXIT_RENDEZVOUS_FAILED, app
from mrslam.cli_common import plural

runner = CliRunner()



def _commands(group: TyperGroup, prefix: tuple[str, ...] = ()):
    for name, cmd in group.commands.items():
        path = (*prefix, name)
        yield path, cmd
        if isinstance(cmd, TyperGroup):
            yield from _commands(cmd, path)


ROOT = typer.main.get_command(app)
assert isinstance(ROOT, TyperGroup)
ALL = list(_commands(ROOT))


def test_version():
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.output.strip() == f"mrslam {__version__}"


def test_experiment_help_lists_only_commands_that_exist():
    res = runner.invoke(app, ["experiment", "--help"], env={"COLUMNS": "120"})
    assert res.exit_code == 0
    group = ROOT.commands["experiment"]
    assert isinstance(group, TyperGroup)
    listed = re.findall(r"^  (\w[\w-]*)\s", res.output.split("Commands:")[1], flags=re.M)
    assert listed and set(listed) == set(group.commands)
    assert "accuracy" not in res.output


@pytest.mark.parametrize("path", [p for p, _ in ALL], ids=" ".join)
def test_help_shows_no_bool_type_and_every_out_has_help(path):
    res = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "160"})
    assert res.exit_code == 0, res.output
    assert "<bool>" not in res.output
    cmd = dict(ALL)[path]
    for p in cmd.params:
        if isinstance(p, TyperOption) and "--out" in p.opts:
            assert p.help, f"mrslam {' '.join(path)} --out has no help"


def test_a_validation_error_lists_every_problem(tmp_path, data_dir):
    scn = tmp_path / "bad.toml"
    scn.write_text('name = "x"\nbogus = 1\n[world]\nlandmarks_csv = "bailey/example_webmap_lm.csv"'
                   '\n[[robots]]\nid = 0\nroute_csv = "a.csv"\n[sensor]\nsigma_range_m = -1\n')
    res = runner.invoke(app, ["simulate", str(scn), "--out", str(tmp_path / "o")])
    assert res.exit_code == 1
    err = res.output.strip()
    assert err.count("\n") == 0 and "more problem" not in err
    for field in ("robots[0].id", "sensor.sigma_range_m", "bogus"):
        assert f"field '{field}'" in err, err
    # the failed robot is reported, not the consequence that the robot list is empty
    assert "field 'robots':" not in err


def test_plural():
    assert [plural(n, "collision") for n in (0, 1, 2)] == ["0 collisions", "1 collision",
                                                            "2 collisions"]
    assert plural(1, "rendezvous", "rendezvous") == "1 rendezvous"


@pytest.mark.slow
def test_a_failed_rendezvous_exits_non_zero(configs_dir, tmp_path, monkeypatch):
    import mrslam.team

    real = mrslam.team.run_mission

    def one_fails(*args, **kwargs):
        res = real(*args, **kwargs)
        rv = res.rendezvous[0]
        res.rendezvous[0] = dataclasses.replace(rv, success=False, reason="no transform (test)")
        return res

    monkeypatch.setattr(mrslam.team, "run_mission", one_fails)
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(configs_dir / "two_robots.toml"), "--out", str(out),
                              "--particles", "10"])
    assert res.exit_code == EXIT_RENDEZVOUS_FAILED != 0, res.output
    assert "no transform: no transform (test)" in res.output
    assert "1 rendezvous gave no transform (rendezvous 1)" in res.output
    assert "overlap = " in res.output and "shared landmark" in res.output
    assert json.loads((out / "rendezvous.json").read_text())[0]["success"] is False


def test_plain_progress_lines_without_a_terminal():
    import io

    from mrslam.cli_common import PlainProgress

    buf = io.StringIO()
    with PlainProgress("runs", every_s=0.0, stream=buf) as bar:
        task = bar.add_task("consistency", total=3)
        for _ in range(3):
            bar.advance(task, 1)
        other = bar.add_task("open-ended")
        bar.advance(other, 2)
    lines = buf.getvalue().splitlines()
    assert all(ln.strip() for ln in lines)  # no blank lines
    assert lines[0].startswith("consistency: 1/3 runs (33%)")
    assert lines[2].startswith("consistency: 3/3 runs (100%)")
    assert sum("3/3" in ln for ln in lines) == 1  # the end is reported once
    assert lines[-1].startswith("open-ended: 2 runs")
    quiet = io.StringIO()
    with PlainProgress("steps", every_s=3600.0, stream=quiet) as bar:
        task = bar.add_task("long", total=1000)
        for _ in range(999):
            bar.advance(task, 1)
    # nothing periodic within the hour; the unfinished task still gets its line at the end
    assert quiet.getvalue().splitlines() == [ln for ln in quiet.getvalue().splitlines()
                                             if ln.startswith("long: 999/1000")]


def test_plain_progress_takes_richs_update_with_fields():
    """``mrslam reproduce`` sets the total once the sweep is planned and counts failures."""
    import io

    from mrslam.cli_common import PlainProgress

    buf = io.StringIO()
    with PlainProgress("runs", every_s=0.0, stream=buf) as bar:
        task = bar.add_task("reproduce", total=None, failed=0)
        bar.update(task, total=4, completed=2)  # two runs reused: no line yet
        bar.update(task, advance=1, failed=0)
        bar.update(task, advance=1, failed=1)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("reproduce: 3/4 runs (75%), 0 failed")
    assert lines[-1].startswith("reproduce: 4/4 runs (100%), 1 failed")
    assert len(lines) == 2


def test_a_pipe_gets_plain_progress_on_stderr_and_clean_stdout(tmp_path, data_dir,
                                                                small_scenario):
    import subprocess
    import sys

    scn = small_scenario(particles=10)
    proc = subprocess.run([sys.executable, "-m", "mrslam.cli", "simulate", str(scn), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("robot 1:") and "\n\n" not in proc.stdout
    assert "\x1b" not in proc.stdout + proc.stderr  # no terminal control codes
    assert re.search(r"^FastSLAM 2\.0 on small: (\d+)/\1 steps \(100%\)", proc.stderr, re.M)


def test_consistency_reports_progress(tmp_path, data_dir, small_scenario):
    import subprocess
    import sys

    scn = small_scenario(particles=10)
    proc = subprocess.run([sys.executable, "-m", "mrslam.cli", "experiment", "consistency",
                           str(scn), "--seeds", "2", "--workers", "1", "--associations", "known",
                           "--out", str(tmp_path / "c")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "consistency of small.toml: 2/2 runs (100%)" in proc.stderr
    assert "\n\n" not in proc.stdout
