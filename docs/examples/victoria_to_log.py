"""Victoria Park as a CSV mission log: the worked example of ``docs/log_format.md``.

Converts the first ``--until`` seconds (default 120) of the Victoria Park drive (``inputs.dat``,
``measurements.dat``, ``gps.dat`` of ``$MRSLAM_DATA/victoria_park``) into an Ackermann log
(``motion_model,ackermann``: the speed at the rear-left encoder wheel and the steering angle,
each sample held until the next, at most 0.1 s; the trees' ranges and bearings in the laser's
frame with their diameters as the signature and no label; the GPS as ``gps.csv``), and writes
the mission file that runs it (FastSLAM 2.0, unknown association, the car's geometry and the
noise of ``configs/victoria_park.toml``)::

    python docs/examples/victoria_to_log.py OUT [--until 120]
    mrslam log check OUT/log
    mrslam run OUT/mission.toml --out OUT/result

The reading (the laser's bearing made relative to the heading, detections outside 1.5-80 m
dropped) is :func:`mrslam.io.victoria_park.load_victoria_park`'s; a converter of your own data
writes the same files with :func:`mrslam.io.csvlog.write_log` or any CSV writer.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from mrslam.io.csvlog import write_gps, write_log
from mrslam.io.victoria_park import load_victoria_park, victoria_park_events

MISSION = """\
# Victoria Park's first {until:g} s as a CSV log (docs/examples/victoria_to_log.py)
name = "victoria_log"

[source]
kind = "csv"
path = "log"                          # relative to this file

[mission]
robots = [1]
leader_id = 1
estimator = "fastslam"                # the smoother has no data-association front end
association = "unknown"               # no labels: trees matched by position and diameter
particles = 30
sigma_v_mps = 0.94                    # per 40 Hz sample: encoder speed and steering
sigma_steer_rad = 0.079
sigma_range_m = 0.3
sigma_bearing_rad = 0.026
sigma_diameter_m = 0.05
landmark_interval_s = 0.0
map_period_s = 60.0
global_map = "intersection"

[mission.vehicle]                     # the car: encoder wheel and laser relative to the rear axle
wheelbase_m = 2.83
encoder_offset_m = 0.76
laser_ahead_m = 3.78
laser_left_m = 0.50
"""


def convert(source: Path, out: Path, until_s: float = 120.0) -> Path:
    """Write ``out/log`` (the CSV log) and ``out/mission.toml``; returns the mission file."""
    vp = load_victoria_park(source, until_s=until_s)
    log = write_log(out / "log", victoria_park_events(vp))
    if vp.gps is not None:
        write_gps(log, {1: vp.gps})
    mission = out / "mission.toml"
    mission.write_text(MISSION.format(until=until_s), encoding="utf-8")
    return mission


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path, help="folder for log/ and mission.toml")
    p.add_argument("--until", type=float, default=120.0, help="seconds of the drive")
    p.add_argument("--data", type=Path, default=Path(os.environ.get(
        "MRSLAM_DATA", "../shared/data")) / "victoria_park", help="the Victoria Park folder")
    a = p.parse_args()
    print(convert(a.data, a.out, a.until))


if __name__ == "__main__":
    main()
