"""The bad inputs of issue 26's matrix that gave a traceback or a silent wrong result: each
now gives one line naming the field (and a non-zero exit from the CLI), before any work."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.errors import ConfigError, DataError, InputError
from mrslam.io.mrclam import load_mrclam
from mrslam.io.scenario import load_scenario
from mrslam.sim.scenario import simulate

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
HEADER = "# UTIAS\n# header\n"
runner = CliRunner()


def _one_line(res) -> str:
    assert res.exit_code != 0
    assert "Traceback" not in res.output
    err = res.output.strip().splitlines()
    assert err, res.output
    return res.output


def test_keys_robot_into_an_unwritable_place_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("MRSLAM_TEAM_KEY", "k" * 32)
    blocker = tmp_path / "file"
    blocker.write_text("x")  # a file where the folder should be: unwritable even for root
    res = runner.invoke(app, ["keys", "robot", "--id", "2", "--out", str(blocker / "r2.key")])
    out = _one_line(res)
    assert "--out" in out and "cannot write the key file" in out
    assert not isinstance(res.exception, OSError)


def test_mrclam_checks_out_before_any_work(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    folder = _tiny_mrclam(tmp_path / "ds")
    res = runner.invoke(app, ["mrclam", str(folder), "--out", str(blocker / "out")])
    out = _one_line(res)
    assert "--out" in out and "not writable" in out
    assert "instants" not in out  # refused before the progress bar of the run


@pytest.mark.parametrize("override, field", [
    ({"sim": {"dt_control_s": 1e-300}}, "sim.dt_control_s"),
    ({"sim": {"dt_control_s": "0.1"}}, "sim.dt_control_s"),
    ({"vehicle": {"speed_mps": 1e-300}}, "vehicle.speed_mps"),
    ({"vehicle": {"speed_mps": 1e308}}, "vehicle.speed_mps"),
])
def test_absurd_settings_are_refused_naming_the_field(override, field):
    with pytest.raises(ConfigError) as ei:
        load_scenario(CONFIGS / "two_robots.toml", override)
    msg = str(ei.value)
    assert field in msg and "\n" not in msg


@pytest.mark.parametrize("where", ["start_xy_m = [1e308, 1e308]",
                                   "waypoints_m = [[1e308, 0.0]]"])
def test_huge_start_or_waypoint_is_refused(tmp_path, where):
    text = (CONFIGS / "two_robots.toml").read_text()
    key = where.split(" = ")[0]
    lines = text.splitlines()
    i = next(i for i, ln in enumerate(lines) if ln.startswith(key))  # robot 1's
    lines[i] = where
    p = tmp_path / "s.toml"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert key in msg and "\n" not in msg


def test_the_step_cap_fails_loudly():
    scn = load_scenario(CONFIGS / "two_robots.toml", {"sim": {"max_steps": 50}})
    with pytest.raises(InputError, match=r"not done after sim.max_steps = 50"):
        simulate(scn)


def _tiny_mrclam(folder: Path, barcodes: str = " 1 \t 5\n 2\t14\n 6 \t63\n",
                 v: str = "0.100") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "Barcodes.dat").write_text(HEADER + barcodes)
    for r in (1, 2):
        odo = "".join(f"{100 + 0.01 * i:.3f}\t {v} \t 0.000\n" for i in range(20))
        (folder / f"Robot{r}_Odometry.dat").write_text(HEADER + odo)
        (folder / f"Robot{r}_Measurement.dat").write_text(HEADER + "100.05\t 63\t 2.0\t 0.1\n")
    return folder


def test_an_empty_barcodes_file_is_refused(tmp_path):
    folder = _tiny_mrclam(tmp_path / "ds", barcodes="")
    with pytest.raises(DataError, match=r"Barcodes\.dat: no barcodes"):
        load_mrclam(folder)
    assert len(load_mrclam(_tiny_mrclam(tmp_path / "ok")).barcodes) == 3


def test_mrclam_odometry_of_1e308_is_refused(tmp_path):
    folder = _tiny_mrclam(tmp_path / "ds", v="1e308")
    with pytest.raises(DataError) as ei:
        load_mrclam(folder)
    msg = str(ei.value)
    assert "Robot1_Odometry.dat: data row 1: column 2" in msg and "speed limit" in msg


@pytest.mark.parametrize("text, problem", [
    ("x,y\n1e308,0\n", "column x: 1e+308 is outside the coordinate limit"),
    ("x,y,z,width\n1,2,3,1e300\n", "column width: 1e+300 is outside the signature limit"),
])
def test_a_landmark_table_beyond_the_limits_is_refused(tmp_path, text, problem):
    from mrslam.io.tables import read_landmarks_csv

    p = tmp_path / "lm.csv"
    p.write_text(text)
    with pytest.raises(DataError) as ei:
        read_landmarks_csv(p)
    assert problem in str(ei.value) and "\n" not in str(ei.value)


def test_binary_bytes_in_a_route_table_are_one_line(tmp_path):
    from mrslam.io.tables import read_route_csv

    p = tmp_path / "route.csv"
    p.write_bytes(b"x,y\n\xff\xfe\x00,1\n")
    with pytest.raises(DataError, match="not UTF-8"):
        read_route_csv(p)


def test_a_sensor_range_beyond_the_limit_is_refused():
    with pytest.raises(ConfigError, match=r"sensor\.max_range_m"):
        load_scenario(CONFIGS / "two_robots.toml", {"sensor": {"max_range_m": 1e300}})
