"""Unicycle CSV logs: real data (variable-rate wheel odometry, optional truth) brought as a log
and run through the same engine and scoring as an MRCLAM folder."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mrslam.config import RealDataConfig
from mrslam.errors import DataError, OutputError
from mrslam.events import (
    EventLog,
    Odometry,
    Scan,
    Sighting,
    TruePose,
    World,
    same_event,
    sorted_events,
)
from mrslam.experiments.mrclam import run_events, run_mrclam
from mrslam.io.csvlog import read_log, write_log
from mrslam.io.mrclam import load_mrclam, mrclam_events
from mrslam.scoring import score

UNTIL_S = 120.0
CFG = RealDataConfig(until_s=UNTIL_S, particles=30)



def _tiny_stream() -> EventLog:
    """Two robots with irregular odometry (a repeated time with a zero duration, a gap), a
    sighting of a robot the log has no odometry of, truth at other times, landmarks 6 and 9."""
    ev = [Odometry(1000.0, 1, 0.2, 0.1, 0.03, "unicycle"),
          Odometry(1000.03, 1, 0.2, 0.1, 0.0, "unicycle"),
          Odometry(1000.03, 1, 0.25, -0.05, 0.5, "unicycle"),
          Odometry(1001.7, 1, 0.0, 0.0, 0.2, "unicycle"),
          Odometry(1000.01, 2, 0.1, 0.0, 1.0 / 3.0, "unicycle"),
          Scan(1000.5, 1, np.array([6, 9]), np.array([[2.0, 0.1], [3.5, -0.2]]),
               np.array([[6.0, 0.0], [9.0, 0.0]])),
          Scan(1000.2, 2, np.array([9]), np.array([[1.5, 0.3]]), np.array([[9.0, 0.0]])),
          Sighting(1000.25, 2, 1, 1.2, 0.4), Sighting(1000.25, 2, 5, 3.0, -1.0),
          TruePose(999.99, 1, 0.1, 0.2, 0.3), TruePose(1001.0, 1, 0.3, 0.2, 0.35)]
    world = World(ids=np.array([9, 6]), xy=np.array([[1.0, 2.0], [-1.0, 0.5]]), z=np.zeros(2),
                  width=np.zeros(2))
    return EventLog(dt_s=None, robot_ids=(1, 2), events=sorted_events(ev), world=world,
                    source="tiny")


def test_a_unicycle_stream_reads_back_exactly(tmp_path: Path) -> None:
    mem = _tiny_stream()
    disk = read_log(write_log(tmp_path / "log", mem))
    assert "motion_model,unicycle" in (tmp_path / "log" / "meta.csv").read_text()
    assert disk.dt_s is None and disk.robot_ids == (1, 2)
    assert len(disk.events) == len(mem.events)
    assert all(same_event(a, b) for a, b in zip(mem.events, disk.events, strict=True))
    assert disk.world is not None and mem.world is not None
    np.testing.assert_array_equal(disk.world.ids, mem.world.ids)  # any ids, file order
    np.testing.assert_array_equal(disk.world.xy, mem.world.xy)
    assert disk.starts() == {1: 1000.0, 2: 1000.01}


def test_write_log_refuses_mixed_or_variable_rate_bicycle_streams(tmp_path: Path) -> None:
    s = _tiny_stream()
    mixed = EventLog(None, s.robot_ids, sorted_events(
        [*s.events, Odometry(1002.0, 2, 0.1, 0.0, 0.1, "bicycle")]))
    with pytest.raises(OutputError, match="bicycle controls at a fixed rate or unicycle"):
        write_log(tmp_path / "m", mixed)


UNICYCLE_META = "key,value\nformat,mrslam-log-1\nmotion_model,unicycle\n"
ODOMETRY = ("t_s,robot_id,v_mps,omega_radps,dt_s\n"
            "10.0,1,0.1,0.0,0.5\n10.5,1,0.1,0.1,0.25\n11.0,1,0.1,0.1,0.25\n")


def _log(folder: Path, meta: str = UNICYCLE_META, odometry: str = ODOMETRY) -> Path:
    folder.mkdir()
    (folder / "meta.csv").write_text(meta)
    (folder / "odometry.csv").write_text(odometry)
    (folder / "landmarks.csv").write_text(
        "t_s,robot_id,range_m,bearing_rad,landmark_id,width_m,height_m\n10.7,1,2.0,0.1,3,,\n")
    return folder


@pytest.mark.parametrize("name, line, column, odometry, problem", [
    ("odometry.csv", 3, "dt_s", ODOMETRY.replace("10.5,1,0.1,0.1,0.25", "10.5,1,0.1,0.1,-0.1"),
     "-0.1 is negative"),
    ("odometry.csv", 4, "t_s", ODOMETRY.replace("11.0,1", "10.4,1"),
     "is before its previous row's t_s 10.5 (row 3)"),
    ("odometry.csv", 3, "t_s", ODOMETRY.replace("10.5,1", "10.2,1"),
     "before its previous control ends (row 2"),
    ("odometry.csv", 2, "omega_radps", ODOMETRY.replace("10.0,1,0.1,0.0,", "10.0,1,0.1,,"),
     "is empty; a number is needed"),
    ("odometry.csv", 1, "omega_radps", ODOMETRY.replace("omega_radps,", "steer_rad,"),
     "missing from the header"),
    ("odometry.csv", 1, "dt_s", ODOMETRY.replace(",dt_s", "").replace(",0.5\n", "\n")
     .replace(",0.25\n", "\n"), "missing from the header"),
])
def test_a_malformed_unicycle_log_is_named_by_file_row_and_column(
        tmp_path: Path, name: str, line: int, column: str, odometry: str, problem: str) -> None:
    bad = _log(tmp_path / "bad", odometry=odometry)
    with pytest.raises(DataError) as exc:
        read_log(bad)
    msg = str(exc.value)
    assert msg.startswith(f"{bad / name}: row {line}, column {column}: "), msg
    assert problem in msg and "\n" not in msg


def test_meta_of_a_unicycle_log_is_checked(tmp_path: Path) -> None:
    good = read_log(_log(tmp_path / "good"))
    assert [e.dt_s for e in good.events if isinstance(e, Odometry)] == [0.5, 0.25, 0.25]
    assert {e.model for e in good.events if isinstance(e, Odometry)} == {"unicycle"}
    with pytest.raises(DataError, match=r"meta.csv: row 4, column key: a unicycle log has no "
                                        r"dt_s row"):
        read_log(_log(tmp_path / "a", meta=UNICYCLE_META + "dt_s,0.1\n"))
    with pytest.raises(DataError, match=r"meta.csv: row 3, column value: motion_model 'tank'"):
        read_log(_log(tmp_path / "b", meta=UNICYCLE_META.replace("unicycle", "tank")))
    # a bicycle log (the default) still needs its period
    with pytest.raises(DataError, match=r"no 'dt_s' row"):
        read_log(_log(tmp_path / "c", meta="key,value\nformat,mrslam-log-1\n"))
    with pytest.raises(DataError, match="needs unicycle or Ackermann odometry"):
        run_events(EventLog(0.1, (1,), (Odometry(0.0, 1, 0.1, 0.0, 0.1),)),
                   RealDataConfig(robots=(1,)))


# ---------------------------------------------------------------------- MRCLAM 6 as a log
@pytest.fixture(scope="module")
def dataset6(data_dir: Path):  # type: ignore[no-untyped-def]
    folder = data_dir / "mrclam" / "MRCLAM_Dataset6"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    return load_mrclam(folder)


@pytest.fixture(scope="module")
def log6(dataset6, tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    stream = mrclam_events(dataset6.until(UNTIL_S), CFG.max_odometry_hold_s)
    return write_log(tmp_path_factory.mktemp("log6"), stream)


def _without_timing(m: dict[str, object]) -> dict[str, object]:
    out = {k: v for k, v in m.items()
           if k not in ("name", "dataset", "wall_s", "speedup", "unknown_barcodes_dropped")}
    robots = json.loads(json.dumps(out["robots"]))
    for r in robots.values():
        r.pop("wall_s")
    out["robots"] = robots
    return json.loads(json.dumps(out))


def _finite(x: object) -> bool:
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, list | tuple):
        return all(_finite(v) for v in x)
    return not (isinstance(x, float) and not math.isfinite(x))


def test_mrclam6_as_a_csv_log_gives_the_same_map_and_metrics(dataset6, log6: Path) -> None:
    a = run_mrclam(dataset6, CFG)
    b = run_events(read_log(log6), CFG)
    ga, gb = a.global_map, b.global_map
    assert len(ga) == len(gb) > 0 and ga.robots == gb.robots
    np.testing.assert_array_equal(ga.map.ids, gb.map.ids)
    np.testing.assert_allclose(gb.map.means, ga.map.means, rtol=0, atol=1e-9)
    np.testing.assert_allclose(gb.map.covs, ga.map.covs, rtol=0, atol=1e-9)
    ma, mb = score(a, a.truth), score(b, b.truth)
    assert _without_timing(ma) == _without_timing(mb)
    gm = mb["global_map"]
    assert isinstance(gm, dict) and gm["landmark_rmse_aligned_m"] < 0.5
    assert "map_score" not in gm and mb["trajectory_error"].startswith("computed")  # type: ignore[union-attr]


def test_a_log_without_truth_runs_and_says_what_each_score_needs(log6: Path,
                                                                 tmp_path: Path) -> None:
    landmarks_only = tmp_path / "lm"
    shutil.copytree(log6, landmarks_only)
    (landmarks_only / "groundtruth.csv").unlink()
    cfg = RealDataConfig(robots=(1, 2, 3), until_s=60.0, particles=20)
    lm_run = run_events(read_log(landmarks_only), cfg)
    m = score(lm_run, lm_run.truth)
    assert "needs robot ground truth (groundtruth.csv)" in str(m["trajectory_error"])
    assert all("ate_rmse_m" not in r for r in m["robots"].values())  # type: ignore[attr-defined]
    gm = m["global_map"]
    assert isinstance(gm, dict) and gm["landmark_rmse_aligned_m"] > 0 and "map_score" not in gm
    assert _finite(m)
    none = tmp_path / "none"
    shutil.copytree(landmarks_only, none)
    (none / "landmarks_truth.csv").unlink()
    run = run_events(read_log(none), cfg)
    m = score(run, run.truth)
    gm = m["global_map"]
    assert isinstance(gm, dict) and "landmark_rmse_aligned_m" not in gm
    assert "need landmark ground truth (landmarks_truth.csv)" in str(gm["map_score"])
    assert len(run.global_map) > 0 and _finite(m)


def test_the_cli_runs_a_log_without_truth_and_prints_no_nan(log6: Path, tmp_path: Path) -> None:
    from mrslam.cli import app

    none = tmp_path / "none"
    shutil.copytree(log6, none)
    (none / "groundtruth.csv").unlink()
    (none / "landmarks_truth.csv").unlink()
    out = tmp_path / "res"
    res = CliRunner().invoke(app, ["mrclam", str(none), "--robots", "1,3", "--until", "60",
                                   "--particles", "20", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "nan" not in res.output.lower()
    assert "trajectory error: needs robot ground truth (groundtruth.csv)" in res.output
    assert "need landmark ground truth (landmarks_truth.csv)" in res.output
    assert (out / "metrics.json").is_file() and (out / "robot_3" / "trajectory_est.tum").is_file()
    assert not (out / "robot_3" / "trajectory_true.csv").exists()
    assert json.loads((out / "metrics.json").read_text())["robots_run"] == [1, 3]


def test_the_cli_runs_every_robot_of_a_log_without_robots_given(log6: Path, tmp_path: Path,
                                                                 monkeypatch) -> None:
    # the log is read once: its robots are the ones it holds, and that stream is what runs
    from mrslam.cli import app
    from mrslam.io import csvlog

    reads: list[Path] = []
    real = csvlog.read_log
    monkeypatch.setattr(csvlog, "read_log", lambda f: reads.append(Path(f)) or real(f))
    out = tmp_path / "res"
    res = CliRunner().invoke(app, ["mrclam", str(log6), "--until", "20", "--estimator",
                                   "fastslam", "--particles", "10", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "metrics.json").read_text())["robots_run"] == [1, 2, 3, 4, 5]
    assert reads == [log6]


def test_a_simulated_mission_points_a_unicycle_log_to_mrslam_mrclam(tmp_path: Path) -> None:
    from mrslam.io.scenario import load_scenario
    from mrslam.team.intake import mission_log

    scenario = load_scenario(Path(__file__).resolve().parents[2] / "configs" / "two_robots.toml")
    stream = read_log(write_log(tmp_path / "log", _tiny_stream()))
    with pytest.raises(DataError, match=r"variable-rate stream.*mrslam mrclam DIR"):
        mission_log(scenario, stream)
    with pytest.raises(DataError, match=r"no control steps.*mrslam mrclam DIR"):
        _ = stream.n_steps


def test_a_real_data_run_needs_every_landmark_id(tmp_path: Path) -> None:
    log = _log(tmp_path / "sig")
    (log / "landmarks.csv").write_text(
        "t_s,robot_id,range_m,bearing_rad,landmark_id,width_m,height_m\n10.7,1,2.0,0.1,,0.3,1.0\n")
    stream = read_log(log)  # a signature-only measurement is a valid log
    with pytest.raises(DataError, match=r"robot 1's scan at t_s 10.7 has a measurement without "
                                        r"a landmark_id"):
        run_events(stream, RealDataConfig(robots=(1,)))
