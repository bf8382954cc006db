"""``mrslam mrclam``: multi-robot FastSLAM 2.0 on real data: an MRCLAM dataset folder or a
unicycle CSV log (a folder with ``meta.csv``, ``docs/log_format.md``).

The lead registers it on the main app with ``app.command()(mrclam)``.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from mrslam.cli_common import progress_bar
from mrslam.errors import MrSlamError

if TYPE_CHECKING:
    from mrslam.experiments.mrclam import MrclamRun

_METHOD_TEXT = {"inter_robot": "inter-robot observations", "data_association": "data association",
                "fused": "the fused estimate"}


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
    robust: Annotated[str, typer.Option(
        help="The smoother's loss on landmark factors: none, huber or cauchy.")] = "cauchy",
    landmark_interval: Annotated[float | None, typer.Option(
        "--landmark-interval", metavar="SECONDS",
        help="Use a landmark's measurement only if the robot used none of it in the last "
             "SECONDS (0: all; default: MrclamConfig's).")] = None,
    global_map: Annotated[str | None, typer.Option(
        "--global-map", help="kalman (the robots' maps fused as if independent, eq. 12-13), "
                             "intersection (covariance intersection: consistent whatever their "
                             "correlation) or joint (one graph of every merged robot's smoother; "
                             "needs --estimator smoother); default: joint for the smoother, "
                             "intersection for FastSLAM.")] = None,
) -> None:
    """Run every robot's estimator (FastSLAM 2.0 or the smoother) on real data (an MRCLAM
    folder or a unicycle CSV log); merge maps at encounters and periodically."""
    from mrslam.experiments.mrclam import (
        MrclamConfig,
        instants,
        run_events,
        run_mrclam,
        select_events,
    )
    from mrslam.io.csvlog import read_log
    from mrslam.io.mrclam import load_mrclam

    try:
        ids = _robot_ids(robots)
        if until is not None and until < 0:
            raise MrSlamError(f"--until: must be >= 0 seconds, got {until}")
        if strategy not in ("paper", "fused"):
            raise MrSlamError(f"--strategy: 'paper' or 'fused', got {strategy!r}")
        if estimator not in ("fastslam", "smoother"):
            raise MrSlamError(f"--estimator: 'fastslam' or 'smoother', got {estimator!r}")
        if robust not in ("none", "huber", "cauchy"):
            raise MrSlamError(f"--robust: 'none', 'huber' or 'cauchy', got {robust!r}")
        if global_map not in (None, "kalman", "intersection", "joint"):
            raise MrSlamError(f"--global-map: 'kalman', 'intersection' or 'joint', got "
                              f"{global_map!r}")
        is_log = (path / "meta.csv").is_file()
        if is_log:
            stream = read_log(path)
            all_ids = stream.robot_ids if ids is None else ids
        else:
            ds = load_mrclam(path, None if ids is None else list(ids))
            all_ids = tuple(ds.robots)
        cfg = MrclamConfig(robots=tuple(all_ids),
                           leader_id=min(all_ids) if leader is None else leader, until_s=until,
                           particles=particles, seed=seed,
                           strategy=strategy,  # type: ignore[arg-type]
                           estimator=estimator,  # type: ignore[arg-type]
                           robust=robust,  # type: ignore[arg-type]
                           global_map=global_map)  # type: ignore[arg-type]
        if landmark_interval is not None:
            cfg = replace(cfg, landmark_interval_s=landmark_interval)
        with progress_bar("instants") as bar:
            if is_log:
                total = instants(select_events(stream, cfg.robots, until))
            else:
                span = ds if until is None else ds.until(until)
                total = sum(len(set(r.measurements[:, 0].tolist()))
                            for r in span.robots.values())
            name = "FastSLAM 2.0" if estimator == "fastslam" else "the smoother"
            task = bar.add_task(f"{name} on {path.name}", total=total)
            if is_log:
                run = run_events(stream, cfg, lambda n: bar.advance(task, n))
            else:
                run = run_mrclam(ds, cfg, lambda n: bar.advance(task, n))
        write_mrclam_run(out, run, " ".join(["mrslam", *sys.argv[1:]]))
        _figures(out, run)
    except MrSlamError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    m = run.metrics()
    for rid, rm in m["robots"].items():  # type: ignore[attr-defined]
        mp = rm["map"]
        text = f"robot {rid}: {rm['scans']} scans, {mp['landmarks']} landmarks"
        if "landmark_rmse_aligned_m" in mp:
            text += f", map RMSE {mp['landmark_rmse_aligned_m']:.3f} m aligned"
        if "ate_rmse_m" in rm:
            text += (f", ATE {rm['ate_rmse_m']:.2f} m (odometry {rm['odometry_ate_rmse_m']:.2f} m)")
        typer.echo(text)
    first: set[int] = set()
    for e in run.encounters:
        new = e.accepted and e.follower_id not in first
        if e.accepted:
            first.add(e.follower_id)
        if e.encounter is None and not new:
            continue  # periodic map messages: only the first merge of a robot is shown
        what = "encounter" if e.encounter is not None else "map message"
        typer.echo(f"{what} {e.index + 1} at {e.time_s - run.dataset.start_s:.1f} s, robot "
                   f"{e.follower_id} -> {run.leader_id}: overlap {e.overlap}; map alignment "
                   f"using {_METHOD_TEXT.get(e.method, e.method)}"
                   + ("" if e.error is None else
                      f"; error dx {e.error[0]:.2f} m, dy {e.error[1]:.2f} m, "
                      f"dtheta {e.error[2]:.3f} rad")
                   + ("" if e.accepted else f"; {e.check}"))
    gm = m["global_map"]
    assert isinstance(gm, dict)
    text = (f"global map: {gm['landmarks']} landmarks from robots "
            f"{', '.join(str(r) for r in gm['robots_merged'])}, {gm['duplicates']} duplicates")
    if "landmark_rmse_aligned_m" in gm:
        text += (f", RMSE {gm['landmark_rmse_aligned_m']:.3f} m vs the surveyed landmarks after "
                 f"an SE(2) fit (NEES {gm['landmark_nees_aligned_mean']:.1f})")
    typer.echo(text + f"; {run.wall_s:.1f} s for {run.recorded_s:.0f} s of data")
    if "map_score" in gm:
        typer.echo(str(gm["map_score"]))
    if not run.dataset.has_groundtruth:
        typer.echo(f"trajectory error: {m['trajectory_error']}")
    typer.echo(f"results in {out}/ (metrics.json, rendezvous.json, global_map.json, *.png)")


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


def _figures(out: Path, run: Any) -> None:
    """``global_map.png`` (leader's frame, true landmarks) and ``robot_<id>.png``."""
    import numpy as np

    from mrslam.io.results import save_figure
    from mrslam.viz.figures import global_map_figure, robot_map_figure
    from mrslam.viz.style import close

    robots = sorted(run.robots)
    none = np.zeros((0, 2))
    lead = run.true_landmarks_in_frame(run.leader_id)
    paths = {r: p for r in robots if (p := run.path_in_leader_frame(r)) is not None}
    true_paths = {r: p for r in paths if (p := run.true_path_in_leader_frame(r)) is not None}
    fig = global_map_figure(run.global_map, none if lead is None else lead[1], paths,
                            {r: p[np.all(np.isfinite(p), axis=1)] for r, p in true_paths.items()},
                            title=f"{run.dataset.path.name}: global map in robot "
                                  f"{run.leader_id}'s frame", robots=robots)
    save_figure(fig, out / "global_map.png")
    close(fig)
    for rid, rr in run.robots.items():
        truth = run.true_landmarks_in_frame(rid)
        tp = rr.true_pose if rr.true_pose is not None else rr.est_pose[:1]
        tp = tp[np.all(np.isfinite(tp), axis=1)]
        fig = robot_map_figure(rid, none if truth is None else truth[1], rr.map, tp,
                               rr.est_pose, title=f"Robot {rid}: FastSLAM 2.0 on real data")
        save_figure(fig, out / f"robot_{rid}.png")
        close(fig)


def write_mrclam_run(out: Path, run: MrclamRun, command: str) -> None:
    """Everything ``mrslam mrclam`` writes except the figures (layout of
    :mod:`mrslam.io.folders`)::

        config.json, run.json, metrics.json, ground_truth.json, rendezvous.json,
        global_map.json/.npz,
        robot_<id>/trajectory_est.csv, trajectory_true.csv, trajectory_odometry.csv
                   (t [s from the dataset start], x [m], y [m], theta [rad], robot frame),
                   and each as ``.tum`` too (:mod:`mrslam.io.trajectory`),
        robot_<id>/map.json/.npz
    """
    from mrslam.io.folders import write_config, write_global_map
    from mrslam.io.results import write_json, write_map
    from mrslam.io.trajectory import write_trajectory

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_config(out, run.config.to_dict(), command)
    ds = run.dataset
    write_json(out / "ground_truth.json", {
        "frame": "world (Vicon)" if ds.kind == "dataset" else "world (the log's ground truth)",
        "dataset": str(ds.path),
        "landmarks": {"ids": ds.landmark_ids, "xy_m": ds.landmark_xy, "std_m": ds.landmark_std},
        "robots": {str(r): {"start_pose_world": (None if rr.start_pose_world is None
                                                 else rr.start_pose_world.tolist()),
                            "start_time_s": rr.start_s}
                   for r, rr in run.robots.items()},
    })
    for rid, rr in run.robots.items():
        d = out / f"robot_{rid}"
        t = rr.times_s - ds.start_s
        write_trajectory(d, "trajectory_est", t, rr.est_pose)
        write_trajectory(d, "trajectory_odometry", t, rr.odo_pose)
        if rr.true_pose is not None:
            write_trajectory(d, "trajectory_true", t, rr.true_pose)
        write_map(d / "map", rr.map)
    write_json(out / "rendezvous.json", [e.to_dict() for e in run.encounters])
    write_global_map(out / "global_map", run.global_map)
    write_json(out / "metrics.json", run.metrics())
