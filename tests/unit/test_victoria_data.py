"""Victoria Park itself (data-gated: skips without ``$MRSLAM_DATA/victoria_park``, fails under
CI): the whole folder reads, the Ackermann dead reckoning follows the GPS (the vehicle geometry's
test), the split's overlap; and the noise estimators on synthetic scans with known noise."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mrslam.experiments.victoria_noise import dead_reckoning_errors, measurement_noise
from mrslam.io.victoria_park import load_victoria_park, segment_overlap, split_drive
from mrslam.motion import AckermannModel
from mrslam.motion.ackermann import ackermann_path


def test_the_whole_folder_reads_as_the_readme_says(vp_dir: Path) -> None:
    vp = load_victoria_park(vp_dir)
    assert vp.inputs.shape == (61945, 3) and vp.detections.shape[0] + vp.n_out_of_range == 52974
    assert vp.gps is not None and vp.gps.t_s.size == 4466
    assert vp.gps.n_jumps >= 3 and 50.0 < vp.gps.longest_gap_s < 70.0  # "gaps up to a minute"
    assert np.unique(vp.detections[:, 0]).size == 7230


def test_dead_reckoning_follows_the_gps_with_the_readme_geometry(vp_dir: Path) -> None:
    vp = load_victoria_park(vp_dir)
    assert vp.gps is not None
    car = AckermannModel()
    whole, windowed = dead_reckoning_errors(car, vp.inputs, vp.gps)
    # measured: 93.1 m over 26 minutes (drift), 1.70 m median over 60 s windows
    assert whole < 100.0 and windowed < 2.0
    # the README's geometry beats the alternatives over short windows: the encoder offset and
    # the laser's lever arm are real
    for wrong in (AckermannModel(encoder_offset_m=0.0), AckermannModel(laser_ahead_m=0.95),
                  AckermannModel(laser_ahead_m=0.0, laser_left_m=0.0)):
        assert dead_reckoning_errors(wrong, vp.inputs, vp.gps)[1] > windowed + 0.15


def test_split_segments_share_trees(vp_dir: Path) -> None:
    vp = load_victoria_park(vp_dir)
    sp = split_drive(vp, 2)
    # every detection from the first input on (the first scan, at 0.852 s, precedes it)
    assert sum(s.n_detections for s in sp.segments) == int(np.sum(vp.detections[:, 0]
                                                                   >= vp.start_s))
    ov = segment_overlap(vp, sp.segments)
    assert ov.shared[0, 1] > 100 and ov.shared[1, 0] > 100  # the park is driven twice over


def test_measurement_noise_recovers_known_noise() -> None:
    rng = np.random.default_rng(7)
    car = AckermannModel()
    t = np.arange(0.0, 60.0, 0.025)
    inputs = np.column_stack([t, np.full(t.size, 3.0), 0.1 * np.sin(t / 5)])
    path = ackermann_path(car, inputs[:-1, 1], inputs[:-1, 2], np.diff(t))
    trees = rng.uniform(-60, 120, (300, 2))
    dia = rng.uniform(0.1, 0.6, 300)
    rows = []
    sr, sb, sd = 0.05, 0.004, 0.01
    for ts in np.arange(0.1, 59.9, 0.2):
        k = round(ts / 0.025)
        x, y, h = path[k]
        d = trees - [x, y]
        r = np.hypot(d[:, 0], d[:, 1])
        b = np.arctan2(d[:, 1], d[:, 0]) - h
        b = (b + math.pi) % (2 * math.pi) - math.pi
        seen = (r < 30) & (np.abs(b) < math.pi / 2)
        n = int(seen.sum())
        rows.append(np.column_stack([np.full(n, t[k]), r[seen] + rng.normal(0, sr, n),
                                     b[seen] + rng.normal(0, sb, n),
                                     dia[seen] + rng.normal(0, sd, n)]))
    mn = measurement_noise(car, inputs, np.concatenate(rows))
    assert mn.n_pairs > 2000
    assert mn.sigma_range_m == pytest.approx(sr, rel=0.1)
    assert mn.sigma_bearing_rad == pytest.approx(sb, rel=0.1)
    assert mn.sigma_diameter_m == pytest.approx(sd, rel=0.1)


def _simulated_drive(seconds: float, sv: float, sg: float, sgps: float, seed: int
                     ) -> tuple[np.ndarray, object]:
    """A drive with controls measured with white noise, 2 % slow and 4 mrad off, and GPS
    fixes at 1 Hz with white noise."""
    from mrslam.scoring.gps import GpsTruth

    rng = np.random.default_rng(seed)
    car = AckermannModel()
    t = np.arange(0.0, seconds, 0.025)
    v_true = 4.0 + 1.5 * np.sin(t / 23.0)
    g_true = 0.25 * np.sin(t / 9.0) + 0.1 * np.sin(t / 31.0)
    path = ackermann_path(car, v_true[:-1], g_true[:-1], np.diff(t))
    measured = np.column_stack([t, (v_true + rng.normal(0, sv, t.size)) / 1.02,
                                g_true + rng.normal(0, sg, t.size) - 0.004])
    tg = t[::40]
    return measured, GpsTruth.from_fixes(tg, path[::40, :2] + rng.normal(0, sgps, (tg.size, 2)))


def test_control_biases_are_recovered_from_a_simulated_drive() -> None:
    from mrslam.experiments.victoria_noise import control_biases

    measured, gps = _simulated_drive(600.0, 0.3, 0.02, 0.3, 21)
    scale, offset, before, after = control_biases(AckermannModel(), measured, gps)
    assert scale == pytest.approx(1.02, abs=0.005)
    assert offset == pytest.approx(0.004, abs=0.0005)
    assert after < 0.5 * before


@pytest.mark.slow
def test_ekf_likelihood_recovers_the_noise_of_a_simulated_drive() -> None:
    from mrslam.experiments.victoria_noise import control_noise_ekf

    measured, gps = _simulated_drive(600.0, 1.0, 0.1, 0.3, 22)
    r = control_noise_ekf(AckermannModel(), measured, gps, 1.02, 0.004)
    assert r.sigma_v_mps == pytest.approx(1.0, rel=0.4)
    assert r.sigma_G_rad == pytest.approx(0.1, rel=0.4)
    assert r.sigma_gps_m == pytest.approx(0.3, rel=0.4)
    assert 1.0 < r.mean_nis < 3.0
