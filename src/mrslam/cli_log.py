"""``mrslam log``: the CSV mission log's own commands (``docs/log_format.md``): ``check`` validates
a log and prints a summary; ``noise`` measures its noise against its truth for the mission
file's ``[mission]`` table. cli.py registers ``log_app`` as ``mrslam log``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from mrslam.cli_common import fail
from mrslam.errors import MrSlamError

log_app = typer.Typer(help="CSV mission logs: check one, measure its noise.",
                      no_args_is_help=True, rich_markup_mode=None)


@log_app.command("check", short_help="Validate a log and summarise what it holds.")
def check(path: Annotated[Path, typer.Argument(help="The log folder (with meta.csv).")]) -> None:
    """Validate a log (errors name the file, row and column) and print what it holds: robots,
    each stream's span, rate and gaps, the association it allows, what its truth scores."""
    from mrslam.io.logcheck import check_log

    try:
        lines = check_log(path)
    except MrSlamError as exc:
        fail(exc)
    for line in lines:
        typer.echo(line)


#: NoiseEstimate field -> the [mission] setting it informs
_SETTINGS = {"sigma_v_mps": "sigma_v_mps", "sigma_w_radps": "sigma_w_radps",
             "sigma_range_m": "sigma_range_m", "sigma_bearing_rad": "sigma_bearing_rad",
             "robot_sigma_range_m": "robot_sigma_range_m",
             "robot_sigma_bearing_rad": "robot_sigma_bearing_rad"}


@log_app.command("noise", short_help="Measure a log's noise against its truth.")
def noise(
    path: Annotated[Path, typer.Argument(help="The log folder, with groundtruth.csv.")],
    window: Annotated[float, typer.Option("--window", metavar="SECONDS",
                                          help="Odometry window [s].")] = 1.0,
    sensor_ahead: Annotated[float, typer.Option(
        "--sensor-ahead", metavar="METRES",
        help="A unicycle robot's sensor this far ahead of the point its odometry and true poses "
             "are of ([mission.unicycle] sensor_ahead_m).")] = 0.0,
    sensor_left: Annotated[float, typer.Option(
        "--sensor-left", metavar="METRES",
        help="... and this far to its left (sensor_left_m).")] = 0.0,
) -> None:
    """Measure a log's odometry and sensor noise against its truth (the procedure of
    mrslam.experiments.mrclam.estimate_noise) and print it as [mission] settings. These are
    single-sample spreads: an estimator taking every sample as independent usually needs them
    inflated (configs/mrclam6.toml says by how much for MRCLAM). With a sensor offset the
    landmark and robot measurements are compared with the true poses moved to the sensor."""
    from mrslam.config import RealDataConfig
    from mrslam.experiments.log_noise import estimate_log_noise
    from mrslam.experiments.mrclam import log_truth
    from mrslam.io.csvlog import read_log

    try:
        sensor = RealDataConfig(unicycle={"sensor_ahead_m": sensor_ahead,
                                          "sensor_left_m": sensor_left}).unicycle
        stream = read_log(path)
        est = estimate_log_noise(stream, log_truth(stream), window,
                                 (sensor.sensor_ahead_m, sensor.sensor_left_m)).to_dict()
    except MrSlamError as exc:
        fail(exc)
    typer.echo(f"# measured on {path} ({est['n_windows']} odometry windows of {window:g} s, "
               f"{est['n_landmark_measurements']} landmark and {est['n_robot_measurements']} "
               "robot measurements)")
    typer.echo("[mission]")
    for key, setting in _SETTINGS.items():
        v = est[key]
        typer.echo(f"{setting} = {v:.4g}" if math.isfinite(v)
                   else f"# {setting}: not estimated (the log lacks what it needs)")
    for key in ("along_track_bias", "range_bias_m", "bearing_bias_rad",
                "landmark_outlier_fraction"):
        v = est[key]
        typer.echo(f"# {key}: " + (f"{v:.4g}" if math.isfinite(v) else "not estimated"))


__all__ = ["log_app"]
