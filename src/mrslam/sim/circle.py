"""The circle-drive scenario of PythonRobotics' FastSLAM 2.0 example, as a data stream.

PythonRobotics (``SLAM/FastSLAM2/fast_slam2.py``) drives a unicycle for 50 s at 10 Hz: it waits
3 s, then drives at 1 m/s turning at 0.1 rad/s (a circle of radius 10 m) among 8 landmarks. Every
tick (one control step) is followed by one scan: range-bearing observations with known ids. This
module generates that stream with its parameters (checked against its code at commit b38c510,
``calc_input``, ``observation`` and ``motion_model``; the benchmark's transcription of its filter
is ``benchmarks/pythonrobotics_fastslam2.py``), with an explicit generator instead of
``np.random``:

- truth: Euler unicycle ``x += dt v cos(phi)``, ``y += dt v sin(phi)``, ``phi += dt w``;
- odometry: ``v + N(0, 0.5^2)``, ``w + N(0, (10 deg)^2) + 0.01 rad/s`` (a yaw-rate bias);
- observations: ``range + N(0, 0.3^2)``, ``bearing + N(0, (2 deg)^2)``, ids known;
- the filter's assumed noise: odometry ``diag(1.0, 20 deg)^2``, observations
  ``diag(3.0, 10 deg)^2``.

PythonRobotics observes landmarks within 20 m (``max_range_m=20`` reproduces that; the landmark
at (-5, 20) is then out of view at the start); ``max_range_m=inf`` (the default here) puts every
landmark in view at every scan, the worst case for the proposal (one control step of pose
covariance, eight re-observations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mrslam.arrays import FloatArray, IntArray
from mrslam.geometry import wrap_angle

#: the 8 landmarks [m]
CIRCLE_LANDMARKS_M = np.array([[10.0, -2.0], [15.0, 10.0], [15.0, 15.0], [10.0, 20.0],
                               [3.0, 15.0], [-5.0, 20.0], [-5.0, 5.0], [-10.0, 15.0]])
DT_S = 0.1
SIM_TIME_S = 50.0
#: true noise of the observations (range [m], bearing [rad]) and the odometry (v, w), std devs
OBS_STD = (0.3, math.radians(2.0))
ODOM_STD = (0.5, math.radians(10.0))
YAW_RATE_BIAS_RADPS = 0.01
#: the noise the filter assumes (covariances)
FILTER_ODOM_COV = np.diag([1.0, math.radians(20.0)]) ** 2
FILTER_OBS_COV = np.diag([3.0, math.radians(10.0)]) ** 2


@dataclass(frozen=True)
class CircleStream:
    """One run of the scenario: ``T`` ticks, each one control step then one scan.

    Attributes:
        odometry: ``(T, 2)`` measured (v [m/s], w [rad/s]) of each tick.
        scans: ``T`` scans, each ``(z, ids)``: ``(K, 2)`` (range [m], bearing [rad]) and ``(K,)``.
        truth: ``(T, 3)`` true pose (x [m], y [m], phi [rad]) after each tick.
        landmarks: ``(8, 2)`` true landmark positions [m].
        dt_s: the tick [s].
    """

    odometry: FloatArray
    scans: list[tuple[FloatArray, IntArray]]
    truth: FloatArray
    landmarks: FloatArray
    dt_s: float


def circle_stream(seed: int, max_range_m: float = math.inf, sim_time_s: float = SIM_TIME_S
                  ) -> CircleStream:
    """Generate the scenario's data stream with ``np.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    n = round(sim_time_s / DT_S)
    pose = np.zeros(3)
    lm = CIRCLE_LANDMARKS_M
    odo = np.empty((n, 2))
    truth = np.empty((n, 3))
    scans: list[tuple[FloatArray, IntArray]] = []
    for t in range(n):
        time_s = (t + 1) * DT_S
        v, w = (0.0, 0.0) if time_s <= 3.0 else (1.0, 0.1)
        pose = np.array([pose[0] + DT_S * v * math.cos(pose[2]),
                         pose[1] + DT_S * v * math.sin(pose[2]),
                         float(wrap_angle(pose[2] + DT_S * w))])
        truth[t] = pose
        d = lm - pose[:2]
        rng_m = np.hypot(d[:, 0], d[:, 1])
        ids = np.flatnonzero(rng_m <= max_range_m).astype(np.int64)
        z = np.empty((ids.size, 2))
        z[:, 0] = rng_m[ids] + OBS_STD[0] * rng.standard_normal(ids.size)
        z[:, 1] = wrap_angle(np.arctan2(d[ids, 1], d[ids, 0]) - pose[2]
                        + OBS_STD[1] * rng.standard_normal(ids.size))
        scans.append((z, ids))
        odo[t] = (v + ODOM_STD[0] * rng.standard_normal(),
                  w + ODOM_STD[1] * rng.standard_normal() + YAW_RATE_BIAS_RADPS)
    return CircleStream(odo, scans, truth, lm.copy(), DT_S)
