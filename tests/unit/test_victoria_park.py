"""The Victoria Park reader on tiny synthetic folders: every failure mode named by file, line and
field; the event stream's conventions; the split into K robots; the GPS's fault flags and fit."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mrslam.errors import DataError, InputError
from mrslam.events import Odometry, Scan
from mrslam.io.victoria_park import (
    load_victoria_park,
    segment_overlap,
    split_drive,
    victoria_park_events,
)
from mrslam.motion import AckermannModel
from mrslam.scoring.gps import GpsTruth


def _write(folder: Path, inputs: str | None = None, meas: str | None = None,
           gps: str | None = None) -> Path:
    folder.mkdir(exist_ok=True)
    t = np.arange(0.0, 2.0, 0.025)
    (folder / "inputs.dat").write_text(inputs if inputs is not None else "".join(
        f"{x:10.3f} {2.0:10.3f} {0.0:10.4f}\n" for x in t))
    (folder / "measurements.dat").write_text(meas if meas is not None else (
        "0.100 10.0 1.5707963 0.30\n0.100 20.0 0.5 0.20\n0.300 9.5 1.5707963 0.31\n"
        "0.300 1.0 1.0 0.10\n1.500 12.0 2.0 0.40\n"))
    (folder / "gps.dat").write_text(gps if gps is not None else "".join(
        f"{x:10.3f} {2.0 * x:10.3f} {0.0:10.3f}\n" for x in np.arange(0.0, 2.0, 0.2)))
    return folder


def test_stream_conventions(tmp_path: Path) -> None:
    vp = load_victoria_park(_write(tmp_path / "vp"))
    assert vp.n_out_of_range == 1  # the 1.0 m detection
    s = victoria_park_events(vp)
    assert s.robot_ids == (1,) and s.world is None and s.dt_s is None
    odo = [e for e in s.events if isinstance(e, Odometry)]
    scans = [e for e in s.events if isinstance(e, Scan)]
    assert len(odo) == 80 and all(e.model == "ackermann" for e in odo)
    assert odo[0].dt_s == pytest.approx(0.025) and odo[-1].dt_s == 0.0
    assert [sc.t_s for sc in scans] == [0.1, 0.3, 1.5]
    first = scans[0]
    assert np.array_equal(first.ids, [-1, -1])
    np.testing.assert_allclose(first.z, [[10.0, 1.5707963 - math.pi / 2],
                                         [20.0, 0.5 - math.pi / 2]])
    np.testing.assert_allclose(first.signatures, [[0.30, 0.0], [0.20, 0.0]])
    assert s.starts() == {1: 0.0}


def test_range_limits_and_until(tmp_path: Path) -> None:
    vp = load_victoria_park(_write(tmp_path / "vp"), min_range_m=9.8, max_range_m=15.0,
                            until_s=1.0)
    assert vp.detections[:, 1].tolist() == [10.0]
    assert vp.inputs[-1, 0] <= 1.0 and vp.gps is not None and vp.gps.t_s[-1] <= 1.0
    with pytest.raises(InputError, match="min_range_m < max_range_m"):
        load_victoria_park(tmp_path / "vp", min_range_m=5.0, max_range_m=2.0)
    with pytest.raises(InputError, match="until_s"):
        load_victoria_park(tmp_path / "vp", until_s=-1.0)


def test_split_gives_each_robot_its_own_part_and_clock(tmp_path: Path) -> None:
    vp = load_victoria_park(_write(tmp_path / "vp"))
    sp = split_drive(vp, 2)
    a, b = sp.segments
    assert (a.robot_id, b.robot_id) == (1, 2) and a.t0_s == 0.0
    # the midpoint 0.9875 s falls on the next input, 1.0 s
    assert b.t0_s == pytest.approx(1.0) and b.shift_s == pytest.approx(b.t0_s)
    assert a.n_inputs + b.n_inputs == 80 and a.n_scans == 2 and b.n_scans == 1
    starts = sp.stream.starts()
    assert starts[1] == 0.0 and starts[2] == pytest.approx(0.0)
    r2 = [e for e in sp.stream.events if e.robot_id == 2]
    assert isinstance(r2[-1], Odometry) and r2[-1].dt_s == 0.0
    assert [e.t_s for e in r2 if isinstance(e, Scan)] == [pytest.approx(1.5 - b.shift_s)]
    assert sp.gps is not None and sp.gps[2].t_s[0] == pytest.approx(1.0 - b.shift_s)
    apart = split_drive(vp, 2, simultaneous=False)
    assert apart.stream.starts() == {1: 0.0, 2: pytest.approx(1.0)}
    with pytest.raises(InputError, match="fewer than 2 inputs"):
        split_drive(vp, 60)
    with pytest.raises(InputError, match="k must be"):
        split_drive(vp, 0)


@pytest.mark.parametrize(("file", "text", "match"), [
    ("inputs.dat", "0.0 1.0\n", r"inputs.dat, line 1: expected 3 columns"),
    ("inputs.dat", "0.0 1.0 0.0\n0.025 nan 0.0\n", r"inputs.dat, line 2: non-finite"),
    ("inputs.dat", "0.0 1.0 0.0\n0.025 x 0.0\n", r"inputs.dat, line 2: not a number"),
    ("inputs.dat", "0.0 1.0 0.0\n0.0 1.0 0.0\n", r"inputs.dat, line 2: field 'time_s'.*increase"),
    ("inputs.dat", "0.0 1.0 0.0\n0.025 45.0 0.0\n", r"inputs.dat, line 2: field 'speed_mps'"),
    ("inputs.dat", "0.0 1.0 0.0\n\n0.025 1.0 1.4\n", r"inputs.dat, line 3: field 'steering_rad'"),
    ("inputs.dat", "", r"inputs.dat: no data rows"),
    ("measurements.dat", "0.5 10 1 0.2\n0.4 10 1 0.2\n",
     r"measurements.dat, line 2: field 'time_s'.*not decrease"),
    ("measurements.dat", "0.5 -1 1 0.2\n", r"measurements.dat, line 1: field 'range_m'"),
    ("measurements.dat", "0.5 10 3.5 0.2\n", r"measurements.dat, line 1: field 'bearing_rad'"),
    ("measurements.dat", "0.5 10 1 0.0\n", r"measurements.dat, line 1: field 'diameter_m'"),
    ("measurements.dat", "0.5 10 1 7.0\n", r"measurements.dat, line 1: field 'diameter_m'"),
    ("gps.dat", "0.0 1 1\n0.2 1e6 1\n", r"gps.dat, line 2: field 'x_m'"),
    ("gps.dat", "0.2 1 1\n0.1 1 1\n", r"gps.dat, line 2: field 'time_s'"),
    ("gps.dat", "0.2 1 1 4\n", r"gps.dat, line 1: expected 3 columns"),
])
def test_every_failure_names_file_line_and_field(tmp_path: Path, file: str, text: str,
                                                 match: str) -> None:
    folder = _write(tmp_path / "vp", **{{"inputs.dat": "inputs", "measurements.dat": "meas",
                                         "gps.dat": "gps"}[file]: text})
    with pytest.raises(DataError, match=match):
        load_victoria_park(folder)


def test_missing_folder_and_files(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="folder not found"):
        load_victoria_park(tmp_path / "nope")
    folder = _write(tmp_path / "vp")
    (folder / "measurements.dat").unlink()
    with pytest.raises(DataError, match=r"measurements\.dat not found"):
        load_victoria_park(folder)
    folder = _write(tmp_path / "vp2")
    (folder / "gps.dat").unlink()
    assert load_victoria_park(folder).gps is None  # GPS is optional


def test_gps_flags_jumps_not_fast_motion_after_a_gap() -> None:
    t = np.array([0.0, 0.2, 0.4, 0.6, 10.6, 10.8, 11.0])
    x = np.array([0.0, 0.5, 7.0, 1.5, 41.5, 42.0, 42.5])  # a 6.5 m spike; 40 m in a 10 s gap
    g = GpsTruth.from_fixes(t, np.column_stack([x, np.zeros(7)]))
    assert g.jump.tolist() == [False, False, True, False, False, False, False]
    assert g.gaps_s.tolist() == [[0.6, 10.6]] and g.longest_gap_s == pytest.approx(10.0)
    # matching skips jumps and fixes outside the estimate's span or far from its samples
    idx, est = g.match([0.0, 0.3, 0.6, 10.7], np.column_stack([[0, 0.75, 1.5, 42.0],
                                                               np.zeros(4)]))
    assert idx.tolist() == [0, 1, 3, 4] and est[1, 0] == pytest.approx(0.5)  # 5: after the span
    with pytest.raises(InputError, match="strictly increasing"):
        GpsTruth.from_fixes([0.0, 0.0], np.zeros((2, 2)))


def test_gps_fit_recovers_a_rigid_motion_and_reference_poses() -> None:
    from mrslam.geometry import transform_points
    from mrslam.scoring.gps import gps_referenced_poses

    rng = np.random.default_rng(2)
    car = AckermannModel()
    K = 2400  # 60 s at 40 Hz
    v, G = np.full(K, 3.0), 0.2 * np.sin(np.linspace(0, 6, K))
    from mrslam.motion.ackermann import ackermann_path

    t = np.arange(K + 1) * 0.025
    path = ackermann_path(car, v, G, np.full(K, 0.025))
    T = np.array([10.0, -5.0, 0.8])
    tg = t[::8]
    g = GpsTruth.from_fixes(tg, transform_points(T, path[::8, :2])
                            + rng.normal(0, 0.05, (tg.size, 2)))
    fit = g.fit(t, path[:, :2])
    np.testing.assert_allclose(fit.T_gps_est, T, atol=0.02)
    assert fit.rmse_m < 0.1 and fit.n_fixes == tg.size
    ref = gps_referenced_poses(g, t, path)
    np.testing.assert_allclose(ref[:, :2], transform_points(T, path[:, :2]), atol=0.1)
    np.testing.assert_allclose(ref[:, 2], path[:, 2] + T[2], atol=0.01)


def test_overlap_counts_trees_seen_by_both_segments(tmp_path: Path) -> None:
    # a straight drive at 2 m/s along x past two trees; the first seen early, the second in
    # both halves: the second half sees only the second tree
    t = np.arange(0.0, 20.0, 0.025)
    inputs = "".join(f"{x:.3f} 2.0 0.0\n" for x in t)
    gps = "".join(f"{x:.3f} {2 * x + 3.78:.3f} 0.0\n" for x in np.arange(0.0, 20.0, 0.2))
    rows = []
    for ts in np.arange(0.2, 19.8, 0.2):
        px = 2 * ts + 3.78  # the laser's position
        for tx, ty, dia in ((10.0, 5.0, 0.3), (30.0, -5.0, 0.5)):
            r, b = math.hypot(tx - px, ty), math.atan2(ty, tx - px)
            if r < 40 and -math.pi / 2 < b < math.pi / 2 and (tx < 20 or ts > 3):
                rows.append(f"{ts:.3f} {r:.5f} {b + math.pi / 2:.5f} {dia}\n")
    vp = load_victoria_park(_write(tmp_path / "vp", inputs, "".join(rows), gps))
    sp = split_drive(vp, 2)
    ov = segment_overlap(vp, sp.segments, window_s=6.0)
    assert ov.trees.tolist() == [2, 1]
    assert ov.shared.tolist() == [[2, 1], [1, 1]]


def test_the_gps_implied_transform_between_two_robots_and_its_offset() -> None:
    from mrslam.geometry import inverse, transform_points
    from mrslam.motion.ackermann import ackermann_path
    from mrslam.scoring.gps import implied_transform, transform_offset

    rng = np.random.default_rng(5)
    K = 2400
    t = np.arange(K + 1) * 0.025
    path = ackermann_path(AckermannModel(), np.full(K, 3.0), 0.2 * np.sin(np.linspace(0, 6, K)),
                          np.full(K, 0.025))
    # one drive seen by two robots whose frames differ by T_ab (robot a's frame: GPS by T_ga)
    T_ga, T_ab = np.array([10.0, -5.0, 0.8]), np.array([-30.0, 12.0, -2.5])
    gps = GpsTruth.from_fixes(t[::8], transform_points(T_ga, path[::8, :2])
                              + rng.normal(0, 0.05, (t[::8].size, 2)))
    fit_a = gps.fit(t, path[:, :2]).T_gps_est
    fit_b = gps.fit(t, transform_points(inverse(T_ab), path[:, :2])).T_gps_est
    T = implied_transform(fit_a, fit_b)
    m, deg = transform_offset(T, T_ab)
    assert m < 0.05 and deg < 0.1
    # the offset: the translation's distance and the wrapped angle, in degrees
    assert transform_offset(T_ab + [3.0, -4.0, math.radians(3.0)],
                            T_ab) == pytest.approx((5.0, 3.0))
    assert transform_offset([0.0, 0.0, math.pi - 0.01], [0.0, 0.0, -math.pi + 0.01])[1] == (
        pytest.approx(math.degrees(0.02)))
    with pytest.raises(InputError, match=r"implied_transform: two finite \(3,\) transforms"):
        implied_transform([0.0, 0.0, math.nan], T_ab)
    with pytest.raises(InputError, match=r"transform_offset: \(3,\) transforms needed"):
        transform_offset([0.0, 0.0], T_ab)
