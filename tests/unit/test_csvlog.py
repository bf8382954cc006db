"""The CSV mission log: one event stream from the simulator or from disk, validated input."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from mrslam.errors import DataError
from mrslam.events import (
    Odometry,
    Scan,
    Sighting,
    TruePose,
    same_event,
)
from mrslam.io.csvlog import read_log, write_log
from mrslam.io.scenario import load_scenario
from mrslam.sim.events import simulation_events
from mrslam.sim.scenario import simulate
from mrslam.team import run_mission
from mrslam.team.intake import mission_log

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(REPO / "configs" / "two_robots.toml", {"filter": {"particles": 10}})


@pytest.fixture(scope="module")
def sim(scenario):
    return simulate(scenario)


@pytest.fixture(scope="module")
def log_dir(sim, tmp_path_factory):
    return write_log(tmp_path_factory.mktemp("log"), simulation_events(sim))



def test_the_log_reads_back_the_simulators_stream_exactly(sim, log_dir):
    mem = simulation_events(sim)
    disk = read_log(log_dir)
    assert disk.dt_s == mem.dt_s and disk.robot_ids == mem.robot_ids == (1, 2)
    assert len(disk.events) == len(mem.events)
    assert all(same_event(a, b) for a, b in zip(mem.events, disk.events, strict=True))
    # every kind is there, empty scans included
    kinds = {type(e) for e in disk.events}
    assert kinds == {Odometry, Scan, Sighting, TruePose}
    assert any(isinstance(e, Scan) and e.ids.size == 0 for e in disk.events)
    assert disk.world is not None and mem.world is not None
    np.testing.assert_array_equal(disk.world.xy, mem.world.xy)
    np.testing.assert_array_equal(disk.world.width, mem.world.width)


def test_the_intake_rebuilds_the_simulated_logs(scenario, sim, log_dir):
    got = mission_log(scenario, read_log(log_dir))
    for rid, lg in sim.robots.items():
        g = got.robots[rid]
        np.testing.assert_array_equal(g.controls, lg.controls)
        np.testing.assert_array_equal(g.obs_steps, lg.obs_steps)
        np.testing.assert_array_equal(g.true_pose_world, lg.true_pose_world)
        assert len(g.scans) == len(lg.scans)
    assert [(o.step, o.robot_i, o.robot_j) for o in got.inter_robot] == \
        [(o.step, o.robot_i, o.robot_j) for o in sim.inter_robot]
    np.testing.assert_array_equal(np.array([o.z_ji for o in got.inter_robot]),
                                  np.array([o.z_ji for o in sim.inter_robot]))


@pytest.mark.slow
def test_simulator_and_its_csv_log_give_the_same_global_map(scenario, sim, log_dir):
    a = run_mission(scenario, sim)
    b = run_mission(scenario, events=read_log(log_dir))
    assert a.global_map is not None and b.global_map is not None
    assert len(a.global_map) == len(b.global_map) > 0
    np.testing.assert_array_equal(a.global_map.map.means, b.global_map.map.means)
    np.testing.assert_array_equal(a.global_map.map.covs, b.global_map.map.covs)
    assert [(r.follower_id, r.step, r.method, r.accepted) for r in a.rendezvous] == \
        [(r.follower_id, r.step, r.method, r.accepted) for r in b.rendezvous]
    assert a.global_map_error() == b.global_map_error()


def _edit(src: Path, dst: Path, name: str, line: int, column: str, value: str) -> Path:
    """A copy of the log with one cell of ``name`` (file line ``line``) replaced."""
    shutil.copytree(src, dst)
    lines = (dst / name).read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    (dst / name).write_text("\n".join(lines) + "\n")
    return dst


@pytest.mark.parametrize("name, line, column, value, problem", [
    ("landmarks.csv", 5, "bearing_rad", "4.1", "outside [-pi, pi]"),
    ("landmarks.csv", 3, "range_m", "-1.0", "negative"),
    ("landmarks.csv", 4, "range_m", "abc", "'abc' is not a number"),
    ("landmarks.csv", 2, "robot_id", "7", "robot 7 has no odometry"),
    ("landmarks.csv", 2, "landmark_id", "100000", "not among the"),
    ("landmarks.csv", 2, "t_s", "0.2123", "not a multiple of dt_s"),
    ("landmarks.csv", 2, "width_m", "", "give both or none"),
    ("odometry.csv", 6, "t_s", "100.0", "where step 2"),
    ("odometry.csv", 3, "v_mps", "nan", "not a finite number"),
    ("sightings.csv", 2, "observed_id", "1", "cannot sight itself"),
    ("landmarks_truth.csv", 3, "landmark_id", "0", "given twice"),
    ("meta.csv", 3, "value", "0", "must be positive"),
    # finite but absurd (issue 26: GTSAM raised deep inside its solver on these)
    ("odometry.csv", 3, "v_mps", "1e308", "outside the speed limit"),
    ("odometry.csv", 4, "v_mps", "-1e6", "outside the speed limit"),
    ("landmarks.csv", 3, "range_m", "1e300", "outside the range limit"),
    ("groundtruth.csv", 3, "x_m", "1e308", "outside the coordinate limit"),
])
def test_a_bad_cell_is_named_by_file_row_and_column(log_dir, tmp_path, name, line, column,
                                                    value, problem):
    bad = _edit(log_dir, tmp_path / "bad", name, line, column, value)
    with pytest.raises(DataError) as exc:
        read_log(bad)
    msg = str(exc.value)
    assert msg.startswith(f"{bad / name}: row {line}, column {column}: "), msg
    assert problem in msg and "\n" not in msg


def test_binary_bytes_in_a_csv_give_one_line(log_dir, tmp_path):
    bad = tmp_path / "binary"
    shutil.copytree(log_dir, bad)
    with open(bad / "odometry.csv", "ab") as fh:
        fh.write(b"\x00\xff\xfe\x81garbage,\x9c\n")
    with pytest.raises(DataError) as exc:
        read_log(bad)
    msg = str(exc.value)
    assert msg.startswith(f"{bad / 'odometry.csv'}: row ") and "not UTF-8 CSV text" in msg
    assert "\n" not in msg


def test_missing_files_and_columns_are_named(log_dir, tmp_path):
    a = tmp_path / "a"
    shutil.copytree(log_dir, a)
    (a / "odometry.csv").unlink()
    with pytest.raises(DataError, match=r"odometry.csv: missing; a log needs"):
        read_log(a)
    b = tmp_path / "b"
    shutil.copytree(log_dir, b)
    text = (b / "sightings.csv").read_text().replace("bearing_rad", "bearing_deg", 1)
    (b / "sightings.csv").write_text(text)
    with pytest.raises(DataError, match=r"sightings.csv: row 1, column bearing_rad: missing"):
        read_log(b)


def test_a_measurement_outside_the_listed_scans_is_refused(log_dir, tmp_path):
    c = tmp_path / "c"
    shutil.copytree(log_dir, c)
    t, robot = (c / "landmarks.csv").read_text().splitlines()[1].split(",")[:2]
    lines = [ln for ln in (c / "scans.csv").read_text().splitlines() if ln != f"{t},{robot}"]
    (c / "scans.csv").write_text("\n".join(lines) + "\n")  # drop that measurement's scan
    with pytest.raises(DataError, match=r"landmarks.csv: row 2, column t_s: robot \d has no "
                                        r"scan at t_s"):
        read_log(c)


def test_without_scans_csv_the_scans_are_the_measurement_instants(log_dir, tmp_path):
    d = tmp_path / "d"
    shutil.copytree(log_dir, d)
    (d / "scans.csv").unlink()
    full, got = read_log(log_dir), read_log(d)
    scans = [e for e in full.events if isinstance(e, Scan) and e.ids.size]
    assert [(e.t_s, e.robot_id) for e in got.events if isinstance(e, Scan)] == \
        [(e.t_s, e.robot_id) for e in scans]


def test_a_log_without_ground_truth_runs_the_same_mission_and_says_what_it_cannot_score(
        scenario, sim, log_dir, tmp_path):
    # running never needs the truth: without groundtruth.csv and landmarks_truth.csv the
    # mission is the same (same transforms, same global map); only the scoring shrinks
    e = tmp_path / "e"
    shutil.copytree(log_dir, e)
    (e / "groundtruth.csv").unlink()
    (e / "landmarks_truth.csv").unlink()
    stream = read_log(e)
    assert not any(isinstance(ev, TruePose) for ev in stream.events) and stream.world is None
    got = mission_log(scenario, stream)
    assert len(got.scenario.world) == 0  # never the scenario's own (invented) world
    a = run_mission(scenario, sim)
    b = run_mission(scenario, events=stream)
    assert a.global_map is not None and b.global_map is not None
    np.testing.assert_array_equal(a.global_map.map.means, b.global_map.map.means)
    np.testing.assert_array_equal(a.global_map.map.covs, b.global_map.map.covs)
    for ra, rb in zip(a.rendezvous, b.rendezvous, strict=True):
        np.testing.assert_array_equal(ra.T, rb.T)
    m = b.metrics()
    assert "needs robot ground truth (groundtruth.csv)" in str(m["trajectory_error"])
    gm = m["global_map"]
    assert isinstance(gm, dict) and "landmark_rmse_aligned_m" not in gm
    assert "landmarks_truth.csv" in str(gm["map_score"])
    assert all("ate_rmse_m" not in r for r in m["robots"].values())  # type: ignore[attr-defined]
    assert all(t["T_true"] is None for t in m["transforms"].values())  # type: ignore[attr-defined]
    with_truth = a.metrics()["global_map"]
    assert isinstance(with_truth, dict) and with_truth["landmark_rmse_aligned_m"] < 1.0
    from mrslam.io.folders import read_mission_folder, write_run

    write_run(tmp_path / "out", b.run(), "test")
    assert not (tmp_path / "out" / "robot_1" / "trajectory_true.csv").exists()
    with pytest.raises(DataError, match="no ground truth for the leader"):
        read_mission_folder(tmp_path / "out")


def test_some_but_not_all_true_poses_of_a_robot_are_refused(scenario, log_dir, tmp_path):
    e = tmp_path / "e"
    shutil.copytree(log_dir, e)
    lines = (e / "groundtruth.csv").read_text().splitlines()
    (e / "groundtruth.csv").write_text("\n".join(lines[:-5]) + "\n")
    with pytest.raises(DataError, match="true poses"):
        mission_log(scenario, read_log(e))


def test_the_log_must_fit_the_scenario(scenario, log_dir):
    stream = read_log(log_dir)
    with pytest.raises(DataError, match="not the scenario's"):
        mission_log(scenario, dataclasses.replace(stream, robot_ids=(1,)))
    with pytest.raises(DataError, match=r"sim\.dt_control_s"):
        mission_log(scenario, dataclasses.replace(stream, dt_s=0.05))


@pytest.mark.slow
def test_cli_simulate_log_out_then_run_log_gives_the_simulated_missions_map(tmp_path):
    from typer.testing import CliRunner

    from mrslam.cli import app

    scn = str(REPO / "configs" / "two_robots.toml")
    runner = CliRunner()
    res = runner.invoke(app, ["simulate", scn, "--particles", "10", "-o", str(tmp_path / "s"),
                              "--log-out", str(tmp_path / "log")])
    assert res.exit_code == 0, res.output
    assert f"CSV log in {tmp_path / 'log'}/" in res.output
    outs = {}
    for name, extra in (("sim", []), ("from_log", ["--log", str(tmp_path / "log")])):
        res = runner.invoke(app, ["run", scn, "--particles", "10", "-o", str(tmp_path / name),
                                  *extra])
        assert res.exit_code == 0, res.output
        outs[name] = res.output
    assert (tmp_path / "sim" / "global_map.json").read_text() == \
        (tmp_path / "from_log" / "global_map.json").read_text()
    # the same rendezvous, transforms and global map score, line for line
    def report(out: str) -> list[str]:
        return [ln for ln in out.splitlines() if ln.startswith(("rendezvous", "    ", "global"))]

    assert len(report(outs["sim"])) > 3
    assert report(outs["sim"]) == report(outs["from_log"])


def test_cli_run_log_errors_are_one_line(tmp_path, log_dir):
    from typer.testing import CliRunner

    from mrslam.cli import app

    bad = _edit(log_dir, tmp_path / "bad", "odometry.csv", 3, "steer_rad", "x")
    res = CliRunner().invoke(app, ["run", str(REPO / "configs" / "two_robots.toml"), "-o",
                                   str(tmp_path / "o"), "--log", str(bad)])
    assert res.exit_code == 1
    err = [ln for ln in res.output.splitlines() if ln.strip()]
    assert err[-1].endswith("odometry.csv: row 3, column steer_rad: 'x' is not a number"), err
