"""MRCLAM loader, unicycle motion model, ATE alignment and a short end-to-end run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from mrslam.cli_mrclam import mrclam
from mrslam.config import RealDataConfig
from mrslam.errors import DataError, InputError
from mrslam.events import Odometry, Scan, Sighting, TruePose
from mrslam.geometry import compose
from mrslam.io.mrclam import (
    OdometrySegments,
    load_mrclam,
    mrclam_events,
    read_table,
)
from mrslam.motion.unicycle import (
    unicycle_f,
    unicycle_F_u,
    unicycle_F_x,
    unicycle_increment,
)
from mrslam.scoring.metrics import absolute_trajectory_error, umeyama_se2
from mrslam.scoring.truth import interpolate_pose
from mrslam.slam.fastslam2 import FastSlam2
from mrslam.slam.models import FilterNoise
from mrslam.team.engine import find_encounters

HEADER = "# UTIAS\n# header\n"


@pytest.fixture(scope="module")
def dataset6(data_dir: Path):
    folder = data_dir / "mrclam" / "MRCLAM_Dataset6"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    return load_mrclam(folder, [1, 3, 4])


def _write_tiny(folder: Path, groundtruth: bool = True, bad: str | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "Barcodes.dat").write_text(HEADER + " 1 \t 5\n 2\t14\n 6 \t63\n 7\t81\n")
    (folder / "Landmark_Groundtruth.dat").write_text(
        HEADER + " 6\t1.0\t2.0\t0.001\t0.001\n 7 \t -1.0 \t 0.5 \t 0.001 \t 0.001\n")
    for r in (1, 2):
        odo = "".join(f"{100 + 0.01 * i:.3f}\t 0.100 \t 0.000\n" for i in range(200))
        (folder / f"Robot{r}_Odometry.dat").write_text(HEADER + odo)
        (folder / f"Robot{r}_Measurement.dat").write_text(
            HEADER + "100.500\t 63\t 2.0\t 0.1\n100.500\t 99\t 3.0\t 0.0\n"
                     f"100.200\t 81\t 1.5\t -0.3\n101.000\t {14 if r == 1 else 5}\t 1.0\t "
                     f"{0.0 if r == 1 else 0.2}\n")
        if groundtruth:
            (folder / f"Robot{r}_Groundtruth.dat").write_text(
                HEADER + "99.0\t0.0\t0.0\t0.0\n103.0\t0.4\t0.0\t0.0\n")
    if bad is not None:
        p = folder / "Robot2_Measurement.dat"
        p.write_text(p.read_text() + bad)
    return folder


# ---------------------------------------------------------------------- loader
def test_loader_on_dataset6(dataset6) -> None:
    ds = dataset6
    assert sorted(ds.robots) == [1, 3, 4]
    assert ds.barcodes[5] == 1 and ds.barcodes[63] == 6 and ds.barcodes[25] == 20
    assert ds.landmark_ids.tolist() == list(range(6, 21))
    r1, r3, r4 = ds.robots[1], ds.robots[3], ds.robots[4]
    # 61,789 lines minus 4 headers; measurements minus headers minus unknown barcodes
    assert r1.odometry.shape == (61785, 3)
    assert r1.measurements.shape[0] == 1942 - 1 and r1.unknown_barcodes == (43,)
    assert r3.n_unknown_barcodes == 2 and r3.unknown_barcodes == (34,)
    assert r4.n_unknown_barcodes == 3 and r4.unknown_barcodes == (50,)
    assert ds.n_unknown_barcodes == 6
    for r in ds.robots.values():
        for arr in (r.odometry, r.measurements, r.groundtruth):
            assert arr is not None and np.all(np.diff(arr[:, 0]) >= 0)
        subj = r.subjects
        assert set(subj.tolist()) <= set(range(1, 21)) and r.robot_id not in subj
    # the mission's stream: every odometry sample, landmark measurement, robot sighting and
    # true pose, in time order
    stream = mrclam_events(ds)
    assert stream.dt_s is None and stream.robot_ids == (1, 3, 4)
    assert all(a.t_s <= b.t_s for a, b in zip(stream.events, stream.events[1:], strict=False))
    for rid, r in ds.robots.items():
        mine = [e for e in stream if getattr(e, "robot_id", getattr(e, "observer_id", 0)) == rid]
        assert sum(isinstance(e, Odometry) and e.model == "unicycle" for e in mine) == \
            r.odometry.shape[0]
        assert sum(isinstance(e, Sighting) for e in mine) == int(r.is_robot.sum())
        assert sum(e.ids.size for e in mine if isinstance(e, Scan)) == int((~r.is_robot).sum())
        assert r.groundtruth is not None
        assert sum(isinstance(e, TruePose) for e in mine) == r.groundtruth.shape[0]
    # the first measurement of robot 1 is barcode 14 = robot 2 at 3.787 m
    assert r1.measurements[0, 3] == 2 and r1.measurements[0, 1] == pytest.approx(3.787)
    # robot 1's ground truth ends about 128 s before its odometry
    assert r1.odometry[-1, 0] - r1.groundtruth[-1, 0] == pytest.approx(128, abs=2)


def test_event_stream_and_barcodes_on_tiny_folder(tmp_path: Path) -> None:
    ds = load_mrclam(_write_tiny(tmp_path / "d"))
    r = ds.robots[1]
    assert r.n_unknown_barcodes == 1 and r.unknown_barcodes == (99,)
    assert r.measurements[:, 3].tolist() == [7, 6, 2]  # sorted by time, mapped to subjects
    stream = mrclam_events(ds, max_hold_s=1.1)
    mine = [e for e in stream if getattr(e, "robot_id", getattr(e, "observer_id", 0)) == 1]
    # landmark scans by subject (the signature is the subject), the unknown barcode 99 gone
    scans = [e for e in mine if isinstance(e, Scan)]
    assert [(e.t_s, e.ids.tolist()) for e in scans] == [(100.2, [7]), (100.5, [6])]
    np.testing.assert_array_equal(scans[1].signatures, [[6.0, 0.0]])
    np.testing.assert_array_equal(scans[1].z, [[2.0, 0.1]])
    # the robot-to-robot measurement is a sighting of robot 2
    assert [(e.t_s, e.observed_id, e.range_m) for e in mine if isinstance(e, Sighting)] == \
        [(101.0, 2, 1.0)]
    # each odometry sample is held until the next one; the last ends at its own time
    odo = [e for e in mine if isinstance(e, Odometry)]
    assert len(odo) == 200 and odo[0].t_s == 100.0 and odo[0].dt_s == pytest.approx(0.01)
    assert odo[-1].dt_s == 0.0
    assert stream.starts()[1] == 100.0
    # at one time what was measured comes before the control issued then
    at = [type(e) for e in mine if e.t_s == 100.5]
    assert at.index(Scan) < at.index(Odometry)


@pytest.mark.parametrize("bad, what", [
    ("100.9\t 63\t 2.0\n", "expected 4 columns"),
    ("100.9\t 63\t abc\t 0.1\n", "not a number"),
    ("100.9\t 63\t nan\t 0.1\n", "non-finite"),
])
def test_malformed_line_names_file_and_line(tmp_path: Path, bad: str, what: str) -> None:
    folder = _write_tiny(tmp_path / "d", bad=bad)
    with pytest.raises(DataError) as info:
        load_mrclam(folder)
    msg = str(info.value)
    assert "Robot2_Measurement.dat" in msg and "line 7" in msg and what in msg


def test_read_table_reports_line(tmp_path: Path) -> None:
    p = tmp_path / "t.dat"
    p.write_text("# h\n1 2 3\n\n4 5 6\n7 8\n")
    with pytest.raises(DataError, match=r"t\.dat, line 5: expected 3 columns"):
        read_table(p, 3)
    p.write_text("# h\n1\t 2  3\n 4 5\t6\n")
    assert read_table(p, 3).tolist() == [[1, 2, 3], [4, 5, 6]]


def test_missing_groundtruth_allowed(tmp_path: Path) -> None:
    ds = load_mrclam(_write_tiny(tmp_path / "d", groundtruth=False))
    assert all(r.groundtruth is None for r in ds.robots.values())
    assert not ds.has_groundtruth


def test_missing_folder_and_unknown_robot(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not found"):
        load_mrclam(tmp_path / "nope")
    with pytest.raises(DataError, match=r"robot\(s\) \[7\]"):
        load_mrclam(_write_tiny(tmp_path / "d"), [1, 7])


# ---------------------------------------------------------------------- motion model
def _numerical(f, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = eps
        d = f(x + e) - f(x - e)
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        cols.append(d / (2 * eps))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("v, w, dt", [(0.2, 0.6, 0.1), (0.1, -1.5, 0.5), (0.3, 0.0, 0.2),
                                      (0.3, 1e-9, 0.2), (0.0, 0.4, 1.0)])
def test_unicycle_jacobians_match_numerical(v: float, w: float, dt: float) -> None:
    x0 = np.array([0.4, -1.2, 2.9])
    Fx = unicycle_F_x(x0, v, w, dt)
    Fu = unicycle_F_u(x0, v, w, dt)
    Nx = _numerical(lambda x: unicycle_f(x, v, w, dt), x0)
    Nu = _numerical(lambda u: unicycle_f(x0, u[0], u[1], dt), np.array([v, w]))
    np.testing.assert_allclose(Fx, Nx, atol=1e-7)
    np.testing.assert_allclose(Fu, Nu, atol=1e-7)


def test_unicycle_exact_arc() -> None:
    # a quarter circle of radius 2 m
    p = unicycle_f(np.zeros(3), 2.0 * math.pi / 2, math.pi / 2, 1.0)
    np.testing.assert_allclose(p, [2.0, 2.0, math.pi / 2], atol=1e-12)


def test_predict_unicycle_composed_equals_sequential() -> None:
    rng = np.random.default_rng(3)
    K = 40
    v, w, dt = rng.uniform(0, 0.3, K), rng.uniform(-1, 1, K), rng.uniform(0.005, 0.03, K)
    Q = np.diag([0.05**2, 0.1**2])
    noise = FilterNoise(Q, np.eye(2) * 0.01, 1.0)
    a = FastSlam2(4, noise, np.random.default_rng(0))
    b = FastSlam2(4, noise, np.random.default_rng(0))
    start = rng.normal(size=(4, 3))
    P0 = np.tile(np.diag([0.01, 0.02, 0.03]), (4, 1, 1))
    for f in (a, b):
        f.particles.pose[:] = start
        f.particles.pose_cov[:] = P0
    a.predict_unicycle(v, w, dt)
    for i in range(K):
        b.predict_unicycle(v[i], w[i], dt[i])
    np.testing.assert_allclose(a.particles.pose, b.particles.pose, atol=1e-12)
    np.testing.assert_allclose(a.particles.pose_cov, b.particles.pose_cov, atol=1e-12)
    # one step equals the textbook EKF prediction with F_x and F_u
    c = FastSlam2(1, noise, np.random.default_rng(0))
    x0 = np.array([0.1, 0.2, 0.3])
    c.particles.pose[:] = x0
    c.particles.pose_cov[:] = P0[0]
    c.predict_unicycle(0.2, 0.5, 0.1, motion_cov=2 * Q)
    Fx, Fu = unicycle_F_x(x0, 0.2, 0.5, 0.1), unicycle_F_u(x0, 0.2, 0.5, 0.1)
    np.testing.assert_allclose(c.particles.pose_cov[0], Fx @ P0[0] @ Fx.T + Fu @ (2 * Q) @ Fu.T,
                               atol=1e-14)
    np.testing.assert_allclose(c.particles.pose[0], unicycle_f(x0, 0.2, 0.5, 0.1), atol=1e-14)


def test_odometry_segments_hold_and_clip() -> None:
    odo = np.array([[0.0, 1.0, 0.0], [0.5, 2.0, 0.0], [3.0, 1.0, 0.0]])
    seg = OdometrySegments.from_odometry(odo, max_hold_s=1.0)
    v, _, dt = seg.steps(0.25, 3.5)
    # 0.25 s of v=1, 1.0 s (held, capped) of v=2, the last sample ends at its own time
    assert v.tolist() == [1.0, 2.0] and dt.tolist() == pytest.approx([0.25, 1.0])
    d, _ = unicycle_increment(v, np.zeros(2), dt, np.zeros((2, 2)))
    assert d[0] == pytest.approx(2.25)


# ---------------------------------------------------------------------- evaluation
def test_umeyama_recovers_known_se2_transform() -> None:
    rng = np.random.default_rng(7)
    pts = rng.uniform(-5, 5, size=(50, 2))
    T = np.array([1.5, -2.25, 2.4])
    moved = compose(T, np.column_stack([pts, np.zeros(50)]))[:, :2]
    np.testing.assert_allclose(umeyama_se2(pts, moved), T, atol=1e-12)
    est = np.column_stack([pts, np.zeros(50)])
    truth = np.column_stack([moved, np.zeros(50)])
    ate, T_est = absolute_trajectory_error(est, truth)
    assert ate == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(T_est, T, atol=1e-12)
    with pytest.raises(InputError):
        umeyama_se2(np.zeros((0, 2)), np.zeros((0, 2)))


def test_interpolate_pose_unwraps_heading() -> None:
    gt = np.array([[0.0, 0.0, 0.0, 3.1], [1.0, 1.0, 2.0, -3.1]])
    p = interpolate_pose(gt, np.array([0.5, 2.0]))
    assert p[0, :2].tolist() == [0.5, 1.0] and abs(abs(p[0, 2]) - math.pi) < 1e-9
    assert np.all(np.isnan(p[1]))


def test_encounters_pair_mutual_measurements(tmp_path: Path) -> None:
    ds = load_mrclam(_write_tiny(tmp_path / "d"))
    sightings = [e for e in mrclam_events(ds) if isinstance(e, Sighting)]
    enc = find_encounters(sightings, 1, window_s=1.0, gap_s=30.0)
    assert len(enc) == 1 and enc[0].follower_id == 2
    assert enc[0].z_leader_follower == (1.0, 0.0) and enc[0].z_follower_leader == (1.0, 0.2)
    assert enc[0].t_leader_s == enc[0].t_follower_s == enc[0].time_s == 101.0


def test_config_validation() -> None:
    with pytest.raises(InputError, match="leader"):
        RealDataConfig(robots=(2, 3), leader_id=1)
    with pytest.raises(InputError, match="until"):
        RealDataConfig(until_s=-1.0)


# ---------------------------------------------------------------------- end to end
def _app() -> typer.Typer:
    app = typer.Typer()
    app.command()(mrclam)

    @app.command()
    def other() -> None:  # a second command keeps typer's subcommand parsing
        """Unused."""

    return app


def test_cli_short_run(data_dir: Path, tmp_path: Path) -> None:
    folder = data_dir / "mrclam" / "MRCLAM_Dataset6"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    out = tmp_path / "res"
    res = CliRunner().invoke(_app(), ["mrclam", str(folder), "--robots", "1,3",
                                      "--until", "60", "--particles", "30", "--out", str(out),
                                      "--estimator", "fastslam"])
    assert res.exit_code == 0, res.output
    for name in ("config.json", "run.json", "metrics.json", "ground_truth.json",
                 "rendezvous.json", "global_map.json", "global_map.npz", "global_map.png",
                 "robot_1.png", "robot_3.png", "robot_1/trajectory_est.csv",
                 "robot_3/trajectory_true.csv", "robot_3/map.json"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    for rid in ("1", "3"):
        r = m["robots"][rid]
        assert math.isfinite(r["ate_rmse_m"]) and math.isfinite(r["map"]["landmark_rmse_m"])
    # FastSLAM 2.0 beats raw odometry dead reckoning (robot 3 drifts most early on)
    r3 = m["robots"]["3"]
    assert r3["ate_rmse_m"] < r3["odometry_ate_rmse_m"]
    assert math.isfinite(m["global_map"]["landmark_rmse_m"])
    rv = json.loads((out / "rendezvous.json").read_text())
    assert len(rv) >= 1  # robots 1 and 3 meet at about 5 s
    for e in rv:
        assert {"overlap", "method", "T_leader_follower", "cov_T", "error_abs",
                "alternatives"} <= set(e)


def test_cli_default_is_the_smoother_with_the_joint_global_map(data_dir: Path,
                                                               tmp_path: Path) -> None:
    folder = data_dir / "mrclam" / "MRCLAM_Dataset6"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    out = tmp_path / "res"
    res = CliRunner().invoke(_app(), ["mrclam", str(folder), "--robots", "1,3",
                                      "--until", "60", "--out", str(out)])
    assert res.exit_code == 0, res.output
    cfg = json.loads((out / "config.json").read_text())
    text = json.dumps(cfg)
    assert '"estimator": "smoother"' in text and '"global_map": "joint"' in text
    assert "\"sigma_range_m\": 0.8," in text  # the smoother's landmark noise (inflated)
    m = json.loads((out / "metrics.json").read_text())
    g = m["global_map"]
    assert g["duplicates"] == 0 and 1 in g["robots_merged"]
    assert math.isfinite(g["landmark_rmse_aligned_m"]) and g["landmark_nees_aligned_mean"] > 0
    # FastSLAM cannot build the joint map (it has no factor graph)
    res = CliRunner().invoke(_app(), ["mrclam", str(folder), "--until", "5", "--out",
                                      str(tmp_path / "f"), "--estimator", "fastslam",
                                      "--global-map", "joint"])
    assert res.exit_code == 1 and "needs estimator 'smoother'" in res.output


@pytest.mark.parametrize("args, text", [
    (["--until", "-5"], "--until"),
    (["--robots", "9"], "robot(s) [9]"),
    (["--leader", "4", "--robots", "1", "--robots", "2"], "leader 4"),
    (["--robots", "1 x"], "not a robot id"),
    (["--estimator", "smoother", "--robust", "tukey"], "--robust"),
])
def test_cli_bad_input_one_line_error(tmp_path: Path, args: list[str], text: str) -> None:
    folder = _write_tiny(tmp_path / "d")
    res = CliRunner().invoke(_app(), ["mrclam", str(folder), *args, "--out",
                                      str(tmp_path / "o")])
    assert res.exit_code == 1
    assert text in res.output and res.output.strip().count("\n") == 0


def test_cli_missing_folder_and_malformed(tmp_path: Path) -> None:
    res = CliRunner().invoke(_app(), ["mrclam", str(tmp_path / "nope"), "--out",
                                      str(tmp_path / "o")])
    assert res.exit_code == 1 and "not found" in res.output
    folder = _write_tiny(tmp_path / "d", bad="oops\n")
    res = CliRunner().invoke(_app(), ["mrclam", str(folder), "--out", str(tmp_path / "o")])
    assert res.exit_code == 1 and "line 7" in res.output
