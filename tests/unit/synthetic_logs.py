"""A generated two-robot unicycle mission log (for the log tests and ``mrslam log check``):
robots driving circles among surveyed landmarks, noisy odometry and range-bearing scans, the
true poses; the labels and signatures written or left empty as a test asks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mrslam.events import Event, EventLog, Odometry, Scan, TruePose, World, sorted_events
from mrslam.io.csvlog import write_log

#: the true landmarks: a 5 x 3 grid, each moved by up to 1.5 m (no symmetry for geometry-only
#: matching to confuse), with distinct widths 0.2 .. 1.6 m
LANDMARK_XY = (np.array([[x, y] for y in (-6.0, 0.0, 6.0) for x in (-8.0, -4.0, 0.0, 4.0, 8.0)])
               + np.random.default_rng(7).uniform(-1.5, 1.5, (15, 2)))
WIDTHS = 0.2 + 0.1 * np.arange(LANDMARK_XY.shape[0])
LANDMARK_IDS = np.arange(10, 10 + LANDMARK_XY.shape[0])

#: each robot's start pose (world frame) and its (speed [m/s], turn rate [rad/s])
ROBOTS = {1: ((0.0, -4.0, 0.0), (0.6, 0.09)), 2: ((1.0, 4.5, math.pi), (0.6, 0.085))}


def two_robot_stream(duration_s: float = 80.0, seed: int = 0, t0_s: float = 500.0,
                     sigma_v: float = 0.02, sigma_w: float = 0.02,
                     sigma_r: float = 0.05, sigma_b: float = 0.01,
                     sigma_width: float = 0.02, max_range_m: float = 9.0,
                     sensor_ahead_m: float = 0.0, sensor_left_m: float = 0.0) -> EventLog:
    """The stream: odometry at 20 Hz, scans (half field of view pi/2, ``max_range_m``) at 4 Hz,
    true poses at 10 Hz from ``t0_s``; every measurement labelled and with its measured width.
    The odometry and the true poses are the robot's reference point's; the scans are taken from
    a sensor ``sensor_ahead_m`` ahead of and ``sensor_left_m`` to the left of it."""
    rng = np.random.default_rng(seed)
    dt, scan_every, truth_every = 0.05, 5, 2
    events: list[Event] = []
    for r, ((x, y, th), (v, w)) in ROBOTS.items():
        n = round(duration_s / dt)
        for k in range(n + 1):
            t = t0_s + k * dt
            if k % truth_every == 0:
                events.append(TruePose(t, r, x, y, th))
            if k % scan_every == 0 and k > 0:
                c, s = math.cos(th), math.sin(th)
                d = LANDMARK_XY - (x + c * sensor_ahead_m - s * sensor_left_m,
                                   y + s * sensor_ahead_m + c * sensor_left_m)
                rng_m = np.hypot(d[:, 0], d[:, 1])
                b = (np.arctan2(d[:, 1], d[:, 0]) - th + math.pi) % (2 * math.pi) - math.pi
                seen = (rng_m < max_range_m) & (np.abs(b) < math.pi / 2)
                m = int(seen.sum())
                z = np.stack([rng_m[seen] + rng.normal(0, sigma_r, m),
                              np.clip(b[seen] + rng.normal(0, sigma_b, m), -math.pi, math.pi)],
                             axis=1)
                sig = np.stack([WIDTHS[seen] + rng.normal(0, sigma_width, m), np.zeros(m)],
                               axis=1)
                events.append(Scan(t, r, LANDMARK_IDS[seen].astype(np.int64), z, sig))
            if k == n:
                break
            events.append(Odometry(t, r, v + rng.normal(0, sigma_v), w + rng.normal(0, sigma_w),
                                   dt, "unicycle"))
            x += v * dt * math.cos(th + 0.5 * w * dt)
            y += v * dt * math.sin(th + 0.5 * w * dt)
            th += w * dt
    world = World(ids=LANDMARK_IDS.astype(np.int64), xy=LANDMARK_XY.copy(),
                  z=np.zeros(LANDMARK_XY.shape[0]), width=WIDTHS.copy())
    return EventLog(dt_s=None, robot_ids=(1, 2), events=sorted_events(events),
                    world=world, source="synthetic")


def write_two_robot_log(folder: Path, ids: bool = True, signatures: bool = True,
                        **kw: float) -> Path:
    """:func:`two_robot_stream` written as a log, with the ``landmark_id`` cells (``ids``) and
    the ``width_m``/``height_m`` cells (``signatures``) left empty when asked."""
    write_log(folder, two_robot_stream(**kw))
    path = folder / "landmarks.csv"
    lines = path.read_text().splitlines()
    head = lines[0].split(",")
    cols = [head.index(c) for c, keep in (("landmark_id", ids), ("width_m", signatures),
                                           ("height_m", signatures)) if not keep]
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        for c in cols:
            cells[c] = ""
        out.append(",".join(cells))
    path.write_text("\n".join(out) + "\n")
    return folder
