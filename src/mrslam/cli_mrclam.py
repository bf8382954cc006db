"""Real-data missions: ``mrslam mrclam PATH`` (settings from flags) and ``mrslam run FILE`` for a
real-data mission file (``configs/mrclam6.toml``: ``[source]`` and ``[mission]``), one run and one
result folder either way (:func:`run_real_mission`). The source is an MRCLAM dataset folder or a
unicycle CSV log (a folder with ``meta.csv``, ``docs/log_format.md``); the estimator is the GTSAM
smoother by default or FastSLAM 2.0.

The lead registers ``mrclam`` on the main app with ``app.command()(mrclam)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from mrslam.cli_common import METHOD_TEXT, NO_FIGURES_HELP, command_line, fail, progress_bar
from mrslam.errors import InputError, MrSlamError

if TYPE_CHECKING:
    from mrslam.config import RealDataConfig
    from mrslam.events import EventLog

#: the flag of ``mrslam mrclam`` that sets each field (errors name the flag)
_FLAGS = {"until_s": "--until", "particles": "--particles", "seed": "--seed",
          "strategy": "--strategy", "estimator": "--estimator", "robust": "--robust",
          "global_map": "--global-map", "landmark_interval_s": "--landmark-interval",
          "robots": "--robots", "association": "--association"}


def mrclam(
    path: Annotated[Path, typer.Argument(
        help="MRCLAM dataset folder (MRCLAM_DatasetN) or a unicycle CSV log folder (with "
             "meta.csv; docs/log_format.md).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Result folder.")] = Path(
        "results/mrclam"),
    robots: Annotated[list[str] | None, typer.Option(
        "--robots", help="Robot ids: '1,2,3', '\"1 2 3\"' or the option repeated "
                         "(default: every robot in the folder).")] = None,
    leader: Annotated[int | None, typer.Option(
        help="The robot that merges the maps (default: the lowest id).")] = None,
    until: Annotated[float | None, typer.Option(
        help="Process only the first SECONDS of the data.")] = None,
    particles: Annotated[int, typer.Option(help="Particles per robot.")] = 100,
    seed: Annotated[int, typer.Option(help="Seed of the filters.")] = 0,
    strategy: Annotated[str, typer.Option(
        help="Alignment: paper (Fig. 3 selector) or fused.")] = "paper",
    estimator: Annotated[str, typer.Option(
        help="Per-robot estimator: smoother (GTSAM) or fastslam (FastSLAM 2.0).")] = "smoother",
    association: Annotated[str, typer.Option(
        help="known (every measurement labelled) or unknown (the labels, an MRCLAM folder's "
             "barcodes included, hidden from the estimators and the leader and used only to "
             "score; landmarks matched by position and signature, or by geometry alone without "
             "signatures).")] = "known",
    robust: Annotated[str, typer.Option(
        help="The smoother's loss on landmark factors: none, huber or cauchy.")] = "cauchy",
    landmark_interval: Annotated[float | None, typer.Option(
        "--landmark-interval", metavar="SECONDS",
        help="Use a landmark's measurement only if the robot used none of it in the last "
             "SECONDS (0: all; default: RealDataConfig's).")] = None,
    global_map: Annotated[str | None, typer.Option(
        "--global-map", help="kalman (the robots' maps fused as if independent, eq. 12-13), "
                             "intersection (covariance intersection: consistent whatever their "
                             "correlation) or joint (one graph of every merged robot's smoother; "
                             "needs --estimator smoother); default: joint for the smoother, "
                             "intersection for FastSLAM.")] = None,
    no_figures: Annotated[bool, typer.Option("--no-figures", help=NO_FIGURES_HELP)] = False,
) -> None:
    """Run every robot's estimator (the smoother or FastSLAM 2.0) on real data (an MRCLAM
    folder or a unicycle CSV log); merge maps at encounters and periodically. The same run as
    ``mrslam run`` of a mission file with these settings."""
    from mrslam.config import RealDataConfig
    from mrslam.slam.estimator import check_estimator

    try:
        ids = _robot_ids(robots)
        kind = "csv" if (path / "meta.csv").is_file() else "mrclam"
        events = None
        if ids is None and kind == "csv":  # the log's robots: read it once, run what was read
            from mrslam.io.csvlog import read_log

            events = read_log(path)
        all_ids = ids if ids is not None else (
            events.robot_ids if events is not None else _source_robots(path))
        fields: dict[str, Any] = {
            "robots": tuple(all_ids), "leader_id": min(all_ids) if leader is None else leader,
            "until_s": until, "particles": particles, "seed": seed, "strategy": strategy,
            "estimator": estimator, "robust": robust, "global_map": global_map,
            "association": association}
        if landmark_interval is not None:
            fields["landmark_interval_s"] = landmark_interval
        try:
            cfg = RealDataConfig(**fields)
            check_estimator(cfg.estimator, "estimator")
        except InputError as exc:
            field, _, msg = str(exc).partition(": ")
            raise InputError(f"{_FLAGS.get(field.split('.')[0], field)}: {msg}") from None
        run_real_mission(cfg, kind, path, out, command_line(), events, figures=not no_figures)
    except MrSlamError as exc:
        fail(exc)


def _source_robots(path: Path) -> tuple[int, ...]:
    """Every robot an MRCLAM folder holds."""
    from mrslam.errors import DataError
    from mrslam.io.mrclam import available_robots

    if not path.is_dir():
        raise DataError(f"{path}: dataset folder not found")
    present = available_robots(path)
    if not present:
        raise DataError(f"{path}: no RobotN_Odometry.dat files (is it an MRCLAM folder?)")
    return tuple(present)


def run_real_mission(cfg: RealDataConfig, kind: str, path: Path, out: Path,
                     command: str, events: EventLog | None = None, *,
                     figures: bool = True) -> None:
    """Run a real-data mission on source ``kind`` (:mod:`mrslam.experiments.sources`) in the
    folder ``path`` with a progress bar, write its result folder and figures, and print its
    summary (no figures when ``figures`` is false).

    Raises:
        MrSlamError: bad data, a robot the source lacks, an unwritable folder.
    """
    from mrslam.experiments.sources import open_source, run_source
    from mrslam.io.folders import check_writable, write_run
    from mrslam.team.event_mission import instants
    from mrslam.viz.run_figures import ESTIMATOR_TITLE

    check_writable(out)
    if events is not None:  # a CSV log already read
        from mrslam.experiments.mrclam import log_stream

        opened = log_stream(events, cfg)
    else:
        opened = open_source(kind, path, cfg)
    with progress_bar("instants") as bar:
        task = bar.add_task(f"{ESTIMATOR_TITLE.get(cfg.estimator, cfg.estimator)} on "
                            f"{path.name}", total=instants(opened[0]))
        run = run_source(kind, path, cfg, lambda n: bar.advance(task, n), opened=opened)
    write_run(out, run, command)
    if figures:
        from mrslam.viz.run_figures import run_figures

        run_figures(out, run, per_robot=True)
    _summary(run, out, figures)


def _summary(run: Any, out: Path, figures: bool = True) -> None:
    from mrslam.scoring import score

    m: dict[str, Any] = score(run, run.truth)
    for rid, rm in m["robots"].items():
        mp = rm["map"]
        text = f"robot {rid}: {rm['scans']} scans, {mp['landmarks']} landmarks"
        if "landmark_rmse_aligned_m" in mp:
            text += f", map RMSE {mp['landmark_rmse_aligned_m']:.3f} m aligned"
        if "gps_rmse_m" in rm:
            text += (f", {rm['gps_rmse_m']:.2f} m RMS from the GPS after an SE(2) fit (dead "
                     f"reckoning {rm['odometry_gps_rmse_m']:.2f} m)")
        if "ate_rmse_m" in rm:
            text += (f", ATE {rm['ate_rmse_m']:.2f} m (odometry {rm['odometry_ate_rmse_m']:.2f} m)")
        typer.echo(text)
    first: set[int] = set()
    for e in run.arrivals:
        new = e.accepted and e.follower_id not in first
        if e.accepted:
            first.add(e.follower_id)
        if e.encounter is None and not new:
            continue  # periodic map messages: only the first merge of a robot is shown
        what = "encounter" if e.encounter is not None else "map message"
        typer.echo(f"{what} {e.index + 1} at {e.time_s - run.t0_s:.1f} s, robot "
                   f"{e.follower_id} -> {run.leader_id}: overlap {e.overlap}; map alignment "
                   f"using {METHOD_TEXT.get(e.method, e.method)}"
                   + ("" if e.error is None else
                      f"; error dx {e.error[0]:.2f} m, dy {e.error[1]:.2f} m, "
                      f"dtheta {e.error[2]:.3f} rad")
                   + ("" if e.accepted else f"; {e.check}"))
    gm = m["global_map"]
    assert isinstance(gm, dict)
    text = (f"global map: {gm['landmarks']} landmarks from robots "
            f"{', '.join(str(r) for r in gm['robots_merged'])}"
            + (f", {gm['duplicates']} duplicates" if "duplicates" in gm else ""))
    if "landmark_rmse_aligned_m" in gm:
        text += (f", RMSE {gm['landmark_rmse_aligned_m']:.3f} m vs the surveyed landmarks after "
                 f"an SE(2) fit (NEES {gm['landmark_nees_aligned_mean']:.1f})")
    typer.echo(text + f"; {run.wall_s:.1f} s for {run.recorded_s:.0f} s of data")
    if "map_score" in gm:
        typer.echo(str(gm["map_score"]))
    if run.truth is None or not run.truth.has_groundtruth:
        typer.echo(f"trajectory error: {m['trajectory_error']}")
    typer.echo(f"results in {out}/ (metrics.json, rendezvous.json, global_map.json"
               + (", *.png)" if figures else ")"))




def _robot_ids(values: list[str] | None) -> tuple[int, ...] | None:
    """Robot ids from ``--robots`` values, each a comma- or space-separated list."""
    if not values:
        return None
    out = []
    for v in values:
        for part in v.replace(",", " ").split():
            try:
                out.append(int(part))
            except ValueError:
                raise MrSlamError(f"--robots: not a robot id: {part!r}") from None
    return tuple(out)
