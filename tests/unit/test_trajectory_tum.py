"""TUM trajectory files: round trip, and evo reading the files every run writes."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.errors import DataError
from mrslam.io.trajectory import read_tum, tum_rows, write_trajectory

_SIBLING = Path(sys.executable).parent / "evo_ape"
EVO_APE = _SIBLING if _SIBLING.is_file() else Path(shutil.which("evo_ape") or _SIBLING)



@given(arrays(float, (12, 3), elements=st.floats(-1e3, 1e3)))
def test_tum_round_trip_keeps_the_planar_pose(tmp_path_factory, pose):
    d = tmp_path_factory.mktemp("tum")
    t = np.arange(12) * 0.025
    write_trajectory(d, "traj", t, pose)
    t2, p2 = read_tum(d / "traj.tum")
    np.testing.assert_allclose(t2, t, atol=1e-9)
    np.testing.assert_allclose(p2[:, :2], pose[:, :2], atol=1e-8)
    dtheta = np.angle(np.exp(1j * (p2[:, 2] - pose[:, 2])))
    np.testing.assert_allclose(dtheta, 0.0, atol=1e-8)


def test_tum_rows_are_unit_quaternions_about_z_and_drop_missing_values():
    pose = np.array([[1.0, 2.0, np.pi / 2], [np.nan, 0.0, 0.0], [3.0, 4.0, -np.pi]])
    rows = tum_rows(np.array([0.0, 1.0, 2.0]), pose)
    assert rows.shape == (2, 8)
    np.testing.assert_allclose(rows[:, 0], [0.0, 2.0])
    np.testing.assert_allclose(rows[:, 3:6], 0.0)  # z, qx, qy
    np.testing.assert_allclose(np.linalg.norm(rows[:, 4:], axis=1), 1.0)
    np.testing.assert_allclose(rows[0, 6:], [math.sin(np.pi / 4), math.cos(np.pi / 4)])
    with pytest.raises(DataError, match="times"):
        tum_rows(np.zeros(2), np.zeros((3, 3)))


def test_read_tum_rejects_other_files(tmp_path):
    write_trajectory(tmp_path, "traj", np.arange(3.0), np.zeros((3, 3)))
    with pytest.raises(DataError, match="cannot read a TUM"):
        read_tum(tmp_path / "traj.csv")
    (tmp_path / "four.txt").write_text("0 1 2 0.5\n1 1 2 0.5\n")
    with pytest.raises(DataError, match="8 columns"):
        read_tum(tmp_path / "four.txt")


def _evo_ape(ref: Path, est: Path, *extra: str) -> float:
    """The APE translation RMSE that ``evo_ape tum`` prints."""
    proc = subprocess.run([str(EVO_APE), "tum", str(ref), str(est), *extra],
                          capture_output=True, text=True, timeout=120,
                          env={"MPLBACKEND": "Agg", "PATH": str(EVO_APE.parent),
                               "HOME": str(ref.parent)})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = re.search(r"^\s*rmse\s+([0-9.eE+-]+)", proc.stdout, flags=re.M)
    assert m, proc.stdout
    return float(m.group(1))


@pytest.fixture
def evo():
    if not EVO_APE.is_file():
        pytest.fail("evo_ape not installed: pip install -e '.[test]' (evo is a test extra)")
    return EVO_APE


def test_evo_ape_reads_a_simulated_run(data_dir, tmp_path, evo, small_scenario):
    scn = small_scenario(particles=20)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["simulate", str(scn), "--out", str(out)])
    assert res.exit_code == 0, res.output
    d = out / "robot_1"
    rmse = _evo_ape(d / "trajectory_true.tum", d / "trajectory_est.tum")
    # evo's unaligned APE is our position RMSE against the truth
    m = json.loads((out / "metrics.json").read_text())["robots"]["1"]
    assert rmse == pytest.approx(m["pose_rmse_m"], rel=1e-4)
    assert _evo_ape(d / "trajectory_true.tum", d / "trajectory_true.tum") == pytest.approx(0.0)


@pytest.mark.slow
def test_evo_ape_reads_an_mrclam_run(data_dir, tmp_path, evo):
    folder = data_dir / "mrclam" / "MRCLAM_Dataset6"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    out = tmp_path / "res"
    res = CliRunner().invoke(app, ["mrclam", str(folder), "--robots", "1,3", "--until", "60",
                                   "--particles", "20", "--out", str(out)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())["robots"]
    for rid in ("1", "3"):
        d = out / f"robot_{rid}"
        assert (d / "trajectory_odometry.tum").is_file()
        # evo's SE(3) Umeyama alignment of planar paths is our SE(2) ATE
        ate = _evo_ape(d / "trajectory_true.tum", d / "trajectory_est.tum", "--align")
        assert ate == pytest.approx(m[rid]["ate_rmse_m"], rel=1e-3)


def test_rows_are_formatted_as_savetxt_formats_them():
    import io

    from mrslam.io.results import format_rows

    rng = np.random.default_rng(1)
    rows = np.concatenate([rng.normal(0, 1e3, (20, 4)), [[np.nan, np.inf, -0.0, 1e-30]]])
    for fmt, delim in (("%.9g", ","), ("%.9f", " ")):
        buf = io.StringIO()
        np.savetxt(buf, rows, fmt=fmt, delimiter=delim)
        assert format_rows(rows, fmt, delim) == buf.getvalue()
    assert format_rows(np.zeros((0, 4)), "%.9g", ",") == ""
