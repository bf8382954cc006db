"""The log's tools (issue 28): Ackermann logs and gps.csv read back exactly, ``mrslam log check``
summarises a log and names the file/row/column of a problem, ``mrslam log noise`` recovers the
noise a log was generated with, a mission file sets every noise and the car's geometry."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from synthetic_logs import two_robot_stream, write_two_robot_log
from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.errors import DataError
from mrslam.events import EventLog, Odometry, Scan, same_event, sorted_events
from mrslam.experiments.log_noise import estimate_log_noise
from mrslam.experiments.mrclam import log_truth
from mrslam.io.csvlog import read_gps, read_log, write_gps, write_log
from mrslam.io.logcheck import check_log
from mrslam.scoring.gps import GpsTruth


def _car_stream() -> EventLog:
    ev = [Odometry(10.0 + 0.025 * k, 1, 2.0, 0.05 * math.sin(k / 10), 0.025, "ackermann")
          for k in range(80)]
    ev += [Scan(10.5, 1, np.array([-1, -1]), np.array([[12.0, 0.3], [20.0, -0.4]]),
                np.array([[0.31, 0.0], [0.42, 0.0]]))]
    return EventLog(dt_s=None, robot_ids=(1,), events=sorted_events(ev), source="car")


def test_an_ackermann_log_and_its_gps_read_back_exactly(tmp_path: Path) -> None:
    mem = _car_stream()
    log = write_log(tmp_path / "car", mem)
    assert "motion_model,ackermann" in (log / "meta.csv").read_text()
    assert (log / "odometry.csv").read_text().startswith("t_s,robot_id,v_mps,steer_rad,dt_s\n")
    disk = read_log(log)
    assert all(same_event(a, b) for a, b in zip(mem.events, disk.events, strict=True))
    gps = GpsTruth.from_fixes([10.0, 11.0, 12.0], [[0.0, 0.0], [2.0, 0.1], [4.0, 0.3]])
    write_gps(log, {1: gps})
    back = read_gps(log, disk.robot_ids)[1]
    np.testing.assert_array_equal(back.t_s, gps.t_s)
    np.testing.assert_array_equal(back.xy, gps.xy)
    (log / "gps.csv").write_text("t_s,robot_id,x_m,y_m\n10.0,1,0,0\n9.0,1,1,1\n")
    with pytest.raises(DataError, match=r"gps.csv: row 3, column t_s: robot 1: 9.0 is not "
                                        r"after its previous fix"):
        read_gps(log, disk.robot_ids)


def test_log_check_summarises_a_log(tmp_path: Path) -> None:
    log = write_two_robot_log(tmp_path / "ids", ids=True, signatures=False)
    lines = (tmp_path / "ids" / "groundtruth.csv").read_text().splitlines()
    (tmp_path / "ids" / "groundtruth.csv").write_text(  # robot 1's truth 0.1 s late
        "\n".join([lines[0]] + [ln for ln in lines[1:] if ln.split(",")[1] == "2"
                                or float(ln.split(",")[0]) > 500.05]) + "\n")
    res = CliRunner().invoke(app, ["log", "check", str(log)])
    assert res.exit_code == 0, res.output
    out = res.output
    assert "unicycle odometry (variable rate)" in out and "robots: 1, 2" in out
    assert out.count("odometry: 1600 rows, 0.000 .. 80.000 s, 20 Hz; no gaps") == 2
    assert out.count("scans: 320 rows, 0.250 .. 80.000 s, 4 Hz; no gaps") == 2
    assert "start 0.100 s after the robot's first odometry row" in out
    assert "association: known: all" in out
    assert "maps against 15 true landmarks" in out
    assert "trajectories (ATE) of robot(s) [1, 2]" in out
    bare = check_log(write_two_robot_log(tmp_path / "bare", ids=False, signatures=False))
    assert any("matched by geometry alone" in s for s in bare)


def test_log_check_names_the_file_row_and_column(tmp_path: Path) -> None:
    log = write_two_robot_log(tmp_path / "bad")
    rows = (log / "landmarks.csv").read_text().splitlines()
    cells = rows[5].split(",")
    cells[3] = "4.1"
    rows[5] = ",".join(cells)
    (log / "landmarks.csv").write_text("\n".join(rows) + "\n")
    res = CliRunner().invoke(app, ["log", "check", str(log)])
    assert res.exit_code != 0
    assert "landmarks.csv: row 6, column bearing_rad: 4.1 is outside [-pi, pi]" in res.output
    assert "Traceback" not in res.output


def test_log_noise_recovers_the_generated_noise(tmp_path: Path) -> None:
    stream = read_log(write_log(tmp_path / "n", two_robot_stream(sigma_v=0.03, sigma_w=0.02,
                                                                 sigma_r=0.06, sigma_b=0.012)))
    est = estimate_log_noise(stream, log_truth(stream))
    for got, want in ((est.sigma_v_mps, 0.03), (est.sigma_w_radps, 0.02),
                      (est.sigma_range_m, 0.06), (est.sigma_bearing_rad, 0.012)):
        assert abs(got - want) < 0.15 * want, (got, want)
    assert math.isnan(est.robot_sigma_range_m) and est.n_robot_measurements == 0
    res = CliRunner().invoke(app, ["log", "noise", str(tmp_path / "n")])
    assert res.exit_code == 0, res.output
    assert "[mission]" in res.output and "sigma_range_m = 0.0" in res.output
    assert "# robot_sigma_range_m: not estimated" in res.output
    (tmp_path / "n" / "groundtruth.csv").unlink()
    res = CliRunner().invoke(app, ["log", "noise", str(tmp_path / "n")])
    assert res.exit_code != 0 and "needs true poses (groundtruth.csv)" in res.output


def test_a_mission_file_sets_every_noise_and_the_car(tmp_path: Path) -> None:
    write_two_robot_log(tmp_path / "log", ids=False, signatures=True)
    settings = {"sigma_v_mps": 0.031, "sigma_w_radps": 0.027, "sigma_range_m": 0.071,
                "sigma_bearing_rad": 0.013, "robot_sigma_range_m": 0.2,
                "robot_sigma_bearing_rad": 0.02, "sigma_steer_rad": 0.05,
                "sigma_diameter_m": 0.02}
    car = {"wheelbase_m": 2.5, "encoder_offset_m": 0.7, "laser_ahead_m": 3.0,
           "laser_left_m": 0.4}
    (tmp_path / "m.toml").write_text(
        'name = "mine"\n[source]\nkind = "csv"\npath = "log"\n[mission]\nrobots = [1, 2]\n'
        'estimator = "fastslam"\nassociation = "unknown"\nparticles = 10\n'
        + "".join(f"{k} = {v}\n" for k, v in settings.items())
        + "[mission.vehicle]\n" + "".join(f"{k} = {v}\n" for k, v in car.items()))
    res = CliRunner().invoke(app, ["run", str(tmp_path / "m.toml"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    cfg = json.loads((tmp_path / "o" / "config.json").read_text())
    flat = cfg.get("mission", cfg)
    for k, v in settings.items():
        assert flat[k] == v, k
    assert flat["vehicle"] == car


def test_log_noise_takes_a_unicycle_sensor_offset(tmp_path: Path) -> None:
    """Scans 0.3 m ahead of the point the odometry and true poses are of: given the offset, the
    landmark noise is the generated one; without it the offset's error inflates it; the
    odometry's windows are measured against the reference point either way."""
    log = write_log(tmp_path / "o", two_robot_stream(sigma_r=0.05, sigma_b=0.01,
                                                     sensor_ahead_m=0.3))
    stream = read_log(log)
    right = estimate_log_noise(stream, log_truth(stream), unicycle_sensor_m=(0.3, 0.0))
    wrong = estimate_log_noise(stream, log_truth(stream))
    assert abs(right.sigma_range_m - 0.05) < 0.15 * 0.05, right.sigma_range_m
    assert abs(right.sigma_bearing_rad - 0.01) < 0.15 * 0.01, right.sigma_bearing_rad
    assert wrong.sigma_bearing_rad > 1.5 * right.sigma_bearing_rad
    assert (right.sigma_v_mps, right.sigma_w_radps) == (wrong.sigma_v_mps, wrong.sigma_w_radps)
    res = CliRunner().invoke(app, ["log", "noise", str(log), "--sensor-ahead", "0.3"])
    assert res.exit_code == 0, res.output
    assert f"sigma_range_m = {right.sigma_range_m:.4g}\n" in res.output
    res = CliRunner().invoke(app, ["log", "noise", str(log), "--sensor-ahead", "21"])
    assert res.exit_code != 0 and "sensor_ahead_m" in res.output and "Traceback" not in res.output
