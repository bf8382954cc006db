"""The ``mrslam`` command line: thin wrappers over library functions."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated, Any

import typer

from mrslam.cli_common import METHOD_TEXT, NO_FIGURES_HELP, hide_flag_types, plural
from mrslam.cli_common import command_line as _command
from mrslam.cli_common import fail as _fail
from mrslam.cli_common import progress_bar as _progress_bar
from mrslam.cli_common import status as _status
from mrslam.errors import MrSlamError

app = typer.Typer(
    name="mrslam",
    help="Networked multi-robot SLAM: FastSLAM 2.0 or a GTSAM smoother per robot, map "
         "alignment and merging.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    # click's plain help and errors: rich's renderer costs more than the rest of --help
    rich_markup_mode=None,
)
hide_flag_types()
experiment_app = typer.Typer(help="Experiments over many runs, judged against the truth.",
                             no_args_is_help=True, rich_markup_mode=None)
app.add_typer(experiment_app, name="experiment")
config_app = typer.Typer(help="Scenario configuration: its JSON Schema.", no_args_is_help=True,
                         rich_markup_mode=None)
app.add_typer(config_app, name="config")


@config_app.command("schema")
def config_schema(real_data: Annotated[bool, typer.Option(
        "--real-data", help="The schema of a real-data mission file ([source], [mission]).")
        ] = False) -> None:
    """Print the JSON Schema of a scenario file (every field, type, default and bounds)."""
    import json

    from mrslam.config_reference import scenario_schema

    typer.echo(json.dumps(scenario_schema(real_data), indent=2))






def _print_version(value: bool) -> None:
    if value:
        from mrslam import __version__

        typer.echo(f"mrslam {__version__}")
        raise typer.Exit()


@app.callback()
def _main(verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Log details.")] = False,
          version: Annotated[bool, typer.Option(
              "--version", callback=_print_version, is_eager=True,
              help="Print the version and exit.")] = False,
          ) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")


@app.command(short_help="One scenario, each robot's estimator alone.")
def simulate(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Result folder.")] = Path("results/sim"),
    seed: Annotated[int | None, typer.Option(help="Override the scenario's seed.")] = None,
    particles: Annotated[int | None, typer.Option(help="Override the particle count.")] = None,
    association: Annotated[str | None, typer.Option(
        help="Override data association: known or unknown.")] = None,
    estimator: Annotated[str | None, typer.Option(help=_ESTIMATOR_HELP)] = None,
    log_out: Annotated[Path | None, typer.Option(
        "--log-out", metavar="DIR",
        help="Also write the simulated mission as a CSV log (docs/log_format.md), for "
             "'mrslam run --log'.")] = None,
    no_figures: Annotated[bool, typer.Option("--no-figures", help=NO_FIGURES_HELP)] = False,
) -> None:
    """Run one scenario: every robot's estimator (FastSLAM 2.0 or the smoother) in its own
    frame; write maps, metrics, PNGs."""
    from mrslam.experiments.simulate import run_simulation
    from mrslam.io.folders import check_writable, write_simulation
    from mrslam.io.scenario import load_scenario

    overrides = _overrides(seed, particles, association, estimator)
    try:
        scn = load_scenario(scenario, overrides)
        check_writable(out)
        from mrslam.sim.scenario import simulate as simulate_truth

        sim = simulate_truth(scn)
        if log_out is not None:
            from mrslam.io.csvlog import write_log
            from mrslam.sim.events import simulation_events

            write_log(log_out, simulation_events(sim))
        total = sum(log.n_steps for log in sim.robots.values())
        with _progress_bar() as bar:
            name = "smoother" if scn.config.filter.estimator == "smoother" else "FastSLAM 2.0"
            task = bar.add_task(f"{name} on {scn.config.name}", total=total)
            result = run_simulation(scn, sim, lambda rid, n: bar.advance(task, n))
        write_simulation(out, result, _command())
        if not no_figures:
            from mrslam.io.results import save_figure
            from mrslam.viz.figures import robot_map_figure
            from mrslam.viz.style import close

            for rid, rr in result.robots.items():
                fig = robot_map_figure(rid, result.sim.landmarks_in_frame(rid), rr.map,
                                       rr.true_pose, rr.est_pose)
                save_figure(fig, out / f"robot_{rid}.png")
                close(fig)
    except MrSlamError as exc:
        _fail(exc)
    for rid, rr in result.robots.items():
        m = rr.metrics()
        typer.echo(
            f"robot {rid}: pose RMSE {m['pose_rmse_m']:.2f} m (ATE aligned "
            f"{m['ate_rmse_m']:.2f} m), landmark RMSE {m['landmark_rmse_m']:.2f} m (aligned "
            f"{m['landmark_rmse_aligned_m']:.2f} m), landmark NEES "
            f"{m['landmark_nees_mean']:.3g} (aligned {m['landmark_nees_aligned_mean']:.3g}), "
            f"{m['landmarks_estimated']} landmarks "
            f"({m['landmarks_seen']} seen), {m['control_steps']} steps in {m['wall_s']:.2f} s")
    typer.echo(f"results in {out}/ (metrics.json" + (")" if no_figures else ", robot_<id>.png)")
               + ("" if log_out is None else f"; CSV log in {log_out}/"))




_ESTIMATOR_HELP = "Per-robot estimator: fastslam (FastSLAM 2.0) or smoother (GTSAM)."


def _overrides(seed: int | None, particles: int | None, association: str | None,
               estimator: str | None = None) -> dict[str, object]:
    overrides: dict[str, object] = {}
    if seed is not None:
        overrides["seed"] = seed
    flt: dict[str, object] = {}
    if particles is not None:
        flt["particles"] = particles
    if association is not None:
        flt["association"] = association
    if estimator is not None:
        flt["estimator"] = estimator
    if flt:
        overrides["filter"] = flt
    return overrides


@app.command(short_help="A leader/follower mission: align, merge, score.")
def run(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML) with several robots.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Result folder.")] = Path("results/run"),
    seed: Annotated[int | None, typer.Option(help="Override the scenario's seed.")] = None,
    particles: Annotated[int | None, typer.Option(help="Override the particle count.")] = None,
    association: Annotated[str | None, typer.Option(
        help="Override data association: known or unknown.")] = None,
    strategy: Annotated[str | None, typer.Option(
        help="Alignment: paper (Fig. 3 selector), fused, data_association or inter_robot.")
    ] = None,
    estimator: Annotated[str | None, typer.Option(help=_ESTIMATOR_HELP)] = None,
    global_map: Annotated[str | None, typer.Option(
        "--global-map", help="The final global map: joint (one factor graph of the robots' "
                             "smoothers; the default with the smoother and known ids), kalman "
                             "(the robots' maps fused, eq. 12-13; what a networked leader "
                             "builds) or intersection.")] = None,
    log: Annotated[Path | None, typer.Option(
        "--log", metavar="DIR",
        help="Run on a recorded CSV log (docs/log_format.md) instead of simulating; the "
             "scenario gives the settings and must name the log's robots.")] = None,
    animate: Annotated[Path | None, typer.Option(help="Write an animation (GIF).")] = None,
    rerun: Annotated[Path | None, typer.Option(
        help="Write a Rerun recording (.rrd; needs the viz extra).")] = None,
    rerun_spawn: Annotated[bool, typer.Option(
        "--rerun-spawn", help="Watch live: start a Rerun viewer (127.0.0.1:9876).")] = False,
    rerun_connect: Annotated[str | None, typer.Option(
        "--rerun-connect", metavar="ADDR",
        help="Watch live in a running Rerun viewer at HOST:PORT (e.g. 127.0.0.1:9876).")
    ] = None,
    no_figures: Annotated[bool, typer.Option("--no-figures", help=NO_FIGURES_HELP)] = False,
) -> None:
    """Run a leader/follower mission: rendezvous, alignment, merging, the global map. The file is
    a simulated scenario, or a real-data mission file (``[source]`` kind ``mrclam`` or ``csv``,
    ``[mission]`` settings: ``configs/mrclam6.toml``)."""
    from mrslam.io.folders import check_writable, write_run
    from mrslam.io.scenario import is_mission_file, load_scenario

    try:
        if scenario.is_file() and is_mission_file(scenario):
            _run_mission_file(scenario, out, figures=not no_figures, seed=seed,
                              particles=particles,
                              strategy=strategy, estimator=estimator, global_map=global_map,
                              sim_only={"--association": association, "--log": log,
                                        "--animate": animate, "--rerun": rerun,
                                        "--rerun-connect": rerun_connect,
                                        "--rerun-spawn": rerun_spawn or None})
            return
    except MrSlamError as exc:
        _fail(exc)
    from mrslam.net.wire import WireRoundTrip
    from mrslam.sim.scenario import simulate as simulate_truth
    from mrslam.team import run_mission

    overrides = _overrides(seed, particles, association, estimator)
    team = {k: v for k, v in (("strategy", strategy), ("global_map", global_map))
            if v is not None}
    if team:
        overrides["team"] = team
    try:
        scn = load_scenario(scenario, overrides)
        check_writable(out)
        if log is None:
            source: dict[str, Any] = {"sim": (sim := simulate_truth(scn))}
            total = max(lg.n_steps for lg in sim.robots.values())
        else:
            from mrslam.io.csvlog import read_log

            source = {"events": (events := read_log(log))}
            total = events.n_steps
        recorders: list[Any] = []
        if animate is not None:
            from mrslam.viz.animation import MissionAnimation

            recorders.append(MissionAnimation(animate))
        if rerun is not None or rerun_spawn or rerun_connect is not None:
            from mrslam.viz.rerun_log import RerunRecorder

            recorders.append(RerunRecorder(rerun, spawn=rerun_spawn, connect=rerun_connect))
        with _progress_bar() as bar:
            task = bar.add_task(f"mission {scn.config.name}", total=total)
            def observe(res: Any, step: int) -> None:
                for r in recorders:
                    r.observe(res, step)

            result = run_mission(scn, progress=lambda n: bar.advance(task, n),
                                 on_step=observe if recorders else None,
                                 transport=WireRoundTrip(), **source)
        _status(f"writing {out}/ (maps, trajectories{'' if no_figures else ', figures'})")
        mission_run = result.run()
        write_run(out, mission_run, _command())
        if not no_figures:
            from mrslam.viz.run_figures import run_figures

            run_figures(out, mission_run, per_arrival=True)
        extra: list[str] = []
        for r in recorders:
            extra += _write_recording(r, result)
    except MrSlamError as exc:
        _fail(exc)
    _print_mission(result, out, extra, figures=not no_figures)


def _print_mission(result: Any, out: Path, extra: list[str], *, figures: bool = True) -> None:
    """What ``mrslam run`` prints of a simulated mission (section VI.A's printout; only what the
    source's truth can score); exits with :data:`EXIT_RENDEZVOUS_FAILED` if a rendezvous gave
    no transform."""
    import math

    import numpy as np

    truth = result.truth()
    for rv in result.rendezvous:
        typer.echo(f"rendezvous {rv.index + 1} at {rv.time_s:.1f} s, robot {rv.follower_id} -> "
                   f"{result.leader_id}: overlap = {plural(rv.overlap, 'shared landmark')}"
                   + (f" (true {rv.overlap_true})" if truth.landmark_ids.size else "")
                   + f"; map alignment using {METHOD_TEXT.get(rv.method, rv.method)}")
        if rv.success:
            for row in rv.T_matrix:
                typer.echo("    [" + "  ".join(f"{v:9.4f}" for v in row) + " ]")
            e = rv.error
            if np.all(np.isfinite(e)):
                typer.echo(f"    error vs truth: dx {e[0]:.3f} m, dy {e[1]:.3f} m, "
                           f"dtheta {e[2]:.4f} rad")
        else:
            typer.echo(f"    no transform: {rv.reason}")
    gm = result.global_map_error()
    text = f"global map: {gm.get('landmarks', len(result.global_map))} landmarks"
    if math.isfinite(gm.get("landmark_rmse_m", math.nan)):
        text += (f", RMS error {gm['landmark_rmse_m']:.3f} m vs truth in the leader's frame, "
                 f"{gm['landmark_rmse_aligned_m']:.3f} m after an SE(2) fit; mean NEES "
                 f"{gm['landmark_nees_mean']:.3g} / {gm['landmark_nees_aligned_mean']:.3g} "
                 "aligned")
    elif math.isfinite(gm.get("landmark_rmse_aligned_m", math.nan)):
        text += (f", RMS error {gm['landmark_rmse_aligned_m']:.3f} m after an SE(2) fit to the "
                 f"true landmarks (mean NEES {gm['landmark_nees_aligned_mean']:.3g})")
    typer.echo(text)
    if "map_score" in gm:
        typer.echo(str(gm["map_score"]))
    if not truth.has_groundtruth:
        typer.echo(f"trajectory error: {truth.trajectory_note()}")
    typer.echo(f"results in {out}/ (rendezvous.json, global_map.json"
               + (", global_map.png)" if figures else ")")
               + "".join(f"; {p}" for p in extra))
    failed = [rv for rv in result.rendezvous if not rv.success]
    if failed:
        typer.echo(f"error: {plural(len(failed), 'rendezvous', 'rendezvous')} gave no transform "
                   f"(rendezvous {', '.join(str(rv.index + 1) for rv in failed)}); the global "
                   "map lacks those followers' maps", err=True)
        raise typer.Exit(EXIT_RENDEZVOUS_FAILED)


def _run_mission_file(path: Path, out: Path, sim_only: dict[str, Any], *, figures: bool = True,
                      **overrides: Any) -> None:
    """``mrslam run`` of a real-data mission file (:func:`mrslam.cli_mrclam.run_real_mission`)."""
    from mrslam.cli_mrclam import run_real_mission
    from mrslam.io.scenario import load_mission_file

    used = [flag for flag, v in sim_only.items() if v is not None]
    if used:
        raise MrSlamError(f"{used[0]}: a simulated mission's option; {path} is a real-data "
                          "mission file")
    from mrslam.errors import ConfigError
    from mrslam.experiments.sources import check_source

    cfg, folder = load_mission_file(path)
    try:
        check_source(cfg.source.kind)
    except MrSlamError as exc:
        field, _, msg = str(exc).partition(": ")
        raise ConfigError(msg, source=str(path), field=field) from None
    changes = {k: v for k, v in overrides.items() if v is not None}
    if changes.get("estimator") == "smoother" and cfg.mission.drop_misses:
        # FastSLAM's spurious-landmark drop has no smoother counterpart: --estimator smoother
        # on a file tuned for FastSLAM (configs/victoria_park.toml) runs without it, said so
        _status(f"note: drop_misses = {cfg.mission.drop_misses} is FastSLAM's spurious-landmark "
                "drop; the smoother runs without it")
        changes["drop_misses"] = 0
    mission = cfg.mission.with_(**changes) if changes else cfg.mission
    run_real_mission(mission, cfg.source.kind, folder, out, _command(), figures=figures)


#: ``mrslam run`` exit code when the mission ran but a rendezvous gave no transform
EXIT_RENDEZVOUS_FAILED = 3


def _write_recording(recorder: Any, result: Any) -> list[str]:
    """Write a GIF (with a frame progress bar) or finish a Rerun stream, saying so first;
    returns where the output went."""
    from mrslam.viz.animation import MissionAnimation

    if isinstance(recorder, MissionAnimation):
        with _progress_bar("frames") as bar:
            task = bar.add_task(f"writing {recorder.path}", total=len(recorder.frames))
            recorder.close(result, on_frame=lambda: bar.advance(task, 1))
        return [str(recorder.path)]
    _status(f"sending the Rerun stream to {', '.join(recorder.targets)}")
    recorder.close(result)
    return list(recorder.targets)



@app.command(short_help="Plan and drive a path on a mission's global map.")
def plan(
    result_dir: Annotated[Path, typer.Argument(help="A 'mrslam run' result folder.")],
    goal: Annotated[tuple[float, float], typer.Option(help="Goal x y [m], leader's frame.")],
    robot: Annotated[int | None, typer.Option(help="Robot to plan for (default: leader).")] = None,
    planner: Annotated[str, typer.Option(help="paper, tangent, safe or all.")] = "all",
    mode: Annotated[str, typer.Option(
        help="closed_loop (drive in the true world, localising on the map) or open_loop.")
    ] = "closed_loop",
    k_sigma: Annotated[float, typer.Option(
        help="tangent: disc inflation in standard deviations, in [0, 10].")] = 3.0,
    collision_probability: Annotated[float, typer.Option(
        help="safe: bound on the collision probability per landmark, in (0, 0.5).")] = 0.01,
    out: Annotated[Path | None, typer.Option(help="Where to write (default RESULT_DIR).")] = None,
    allow_unmapped: Annotated[bool, typer.Option(
        help="Accept a goal outside the mapped area (the map grown by the sensor range).")
    ] = False,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace an OUT/plan.json written for another goal, planner, mode or "
                        "robot.")] = False,
) -> None:
    """Plan and drive a robot's path on a mission's merged map; write plan.json and plan.png.

    A plan.json already in OUT for another request (goal, planners, mode, robot) is kept unless
    --force: write the new plan elsewhere with --out; the same request replaces it.

    Exit code 0 only when every planner reached the goal (by the robot's estimate: its own stop
    rule), 2 when a planner answers that there is no path (goal inside or enclosed by
    obstacles), 3 when one drove but did not arrive, each with the reason.
    """
    from mrslam.experiments.planning import (
        PLANNERS,
        goal_map_distance_m,
        goal_unmapped,
        mapped_margin_m,
        plan_on_result,
    )
    from mrslam.io.results import save_figure, write_json
    from mrslam.viz.figures import plan_figure
    from mrslam.viz.style import close

    names = list(PLANNERS) if planner == "all" else [planner]
    out = result_dir if out is None else out
    try:
        report = plan_on_result(result_dir, goal, robot, names, k_sigma, mode,
                                collision_probability, allow_unmapped=allow_unmapped)
        if not force:  # (after plan_on_result: its input errors come first)
            _keep_other_plan(out / "plan.json", goal, names, mode, report.robot_id)
    except MrSlamError as exc:
        _fail(exc)
    write_json(out / "plan.json", report.to_dict())
    fig = plan_figure(report)
    save_figure(fig, out / "plan.png")
    close(fig)
    s = report.start
    typer.echo(f"robot {report.robot_id} from ({s[0]:.1f}, {s[1]:.1f}) to "
               f"({goal[0]:.1f}, {goal[1]:.1f}) on the merged map, {mode.replace('_', ' ')}:")
    if goal_unmapped(report.folder, goal):
        typer.echo(f"  note: the goal lies {goal_map_distance_m(report.folder, goal):.0f} m from "
                   "every mapped landmark, beyond the sensor's "
                   f"{mapped_margin_m(report.folder):g} m: the robot gets there on its odometry "
                   "and the landmarks it maps on the way")
    for name, o in report.outcomes.items():
        if o.path is None:
            typer.echo(f"  {name}: no path: {o.error}")
        else:
            typer.echo(f"  {name}: length {o.path.length_m:.1f} m, clearance to true landmarks "
                       f"{o.true_clearance_m:.2f} m, {plural(o.true_collisions, 'collision')}, "
                       f"{'reached' if o.path.reached else 'NOT reached: ' + o.path.reason}")
    typer.echo(f"results in {out}/ (plan.json, plan.png)")
    if report.exit_code:
        raise typer.Exit(report.exit_code)


def _keep_other_plan(path: Path, goal: tuple[float, float], names: list[str], mode: str,
                     robot: int) -> None:
    """Refuse to overwrite ``path`` when it holds the plan of another request."""
    import json

    from mrslam.errors import InputError

    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return  # none yet, or not one of ours: written over
    if not isinstance(old, dict):
        return
    same = (list(old.get("goal", ())) == [float(goal[0]), float(goal[1])]
            and sorted(old.get("planners", {})) == sorted(names) and old.get("mode") == mode
            and old.get("robot_id") == robot)
    if not same:
        g = old.get("goal", ["?", "?"])
        raise InputError(f"{path} holds the plan to goal ({g[0]}, {g[1]}) with "
                         f"{', '.join(sorted(old.get('planners', {}))) or 'no planner'} "
                         f"({old.get('mode')}); write this one elsewhere with --out DIR, or "
                         "pass --force to replace it")


@experiment_app.command("planning",
                        short_help="Every planner on random pairs, judged by the world.")
def planning_experiment(
    result_dirs: Annotated[list[Path], typer.Argument(help="'mrslam run' result folders.")],
    pairs: Annotated[int, typer.Option(help="Random start/goal pairs per map.")] = 100,
    seed: Annotated[int, typer.Option(help="Seed of the random pairs.")] = 0,
    mode: Annotated[str, typer.Option(help="closed_loop or open_loop.")] = "closed_loop",
    k_sigma: Annotated[float, typer.Option(
        help="tangent: disc inflation in standard deviations, in [0, 10].")] = 3.0,
    collision_probability: Annotated[float, typer.Option(
        help="safe: bound on the collision probability per landmark, in (0, 0.5).")] = 0.01,
    out: Annotated[Path, typer.Option("--out", "-o", help="Result folder (planning.json, .png).")
                   ] = Path("results/planning"),
    workers: Annotated[int | None, typer.Option(help="Processes (default: cores).")] = None,
    sampler: Annotated[str, typer.Option(
        help="free (start and goal uniform in the true free space) or clear (clear of the "
             "map's 3-sigma discs plus 2 m: open space only).")] = "free",
    planner: Annotated[str, typer.Option(
        help="paper, tangent, safe, a comma-separated list of them, or all.")] = "all",
) -> None:
    """Every planner (or those of --planner) over random start/goal pairs, judged in the true
    world (the true final position against the true goal). The summary is given over every
    pair, the crowded ones, and the pairs whose goal lies within and beyond the map's reach."""
    from mrslam.experiments.planning import (
        ARRIVAL,
        PAIRS_OF,
        REACHABILITY,
        UNMAPPED_GOAL,
        check_planners,
        run_planning_experiment,
    )

    try:
        names = check_planners(None if planner == "all" else
                               [n.strip() for n in planner.split(",")])
    except MrSlamError as exc:
        _fail(exc)
    _status(f"planning experiment: {pairs} start/goal pairs on each of {len(result_dirs)} "
            f"map(s), planners {', '.join(names)} ...")
    from mrslam.io.results import save_figure, write_json
    from mrslam.viz.figures import planning_experiment_figure
    from mrslam.viz.style import close

    if pairs < 1:
        _fail(MrSlamError("--pairs: must be >= 1"))
    try:
        with _progress_bar("pairs") as bar:
            task = bar.add_task(f"every planner on {len(result_dirs)} map(s)", total=None)

            def on_pairs(done: int, total: int) -> None:
                bar.update(task, total=total, completed=done, advance=0)

            exp = run_planning_experiment([str(d) for d in result_dirs], pairs, seed, workers,
                                          k_sigma, mode, collision_probability, sampler,
                                          progress=on_pairs, planners=names)
    except MrSlamError as exc:
        _fail(exc)
    write_json(out / "planning.json", exp.to_dict())
    from mrslam.io.folders import read_mission_folder

    first = read_mission_folder(result_dirs[0])
    fig = planning_experiment_figure(exp.rows, names, first.true_xy, first.true_widths)
    save_figure(fig, out / "planning.png")
    close(fig)
    typer.echo(f"mode {mode}, sampler {sampler}; reachable: {REACHABILITY}; success: {ARRIVAL}; "
               f"unmapped_goal: {UNMAPPED_GOAL}")
    for subset in PAIRS_OF:
        tag = "" if subset == "all" else f" ({subset})"
        for name, row in exp.summary(subset=subset).items():
            typer.echo(f"{name}{tag}: " + "  ".join(f"{k} {v:.3g}" for k, v in row.items()))
    typer.echo(f"results in {out}/ (planning.json, planning.png)")


@experiment_app.command("tracking",
                        short_help="How closely the closed loop follows its plans, no noise.")
def tracking_experiment(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML): its world and vehicle.")],
    pairs: Annotated[int, typer.Option(help="Start/goal pairs in the free space.")] = 200,
    seed: Annotated[int, typer.Option(help="Seed of the pairs.")] = 0,
    out: Annotated[Path, typer.Option("--out", "-o", help="Result folder (tracking.json).")
                   ] = Path("results/tracking"),
    workers: Annotated[int | None, typer.Option(help="Processes (default: cores).")] = None,
) -> None:
    """Noise-free closed-loop drives of the safe planner between start/goal pairs uniform in
    the scenario world's free space (the true landmarks as the map), each scored by its tracking
    deviation: the largest distance from a driven position to the plan that guided it."""
    from mrslam.experiments.tracking import run_tracking_experiment
    from mrslam.io.results import write_json
    from mrslam.io.scenario import load_scenario, source_kind

    try:
        kind = source_kind(scenario) if scenario.is_file() else None
        if kind is not None:
            raise MrSlamError(f"{scenario}: a real-data mission file (source '{kind}') has no "
                              "true world to drive in; give a simulated scenario")
        scn = load_scenario(scenario)
        c = scn.config
        _status(f"tracking experiment: {pairs} free-space pairs on {scenario.name}, no noise ...")
        exp = run_tracking_experiment(scn.world, c.vehicle, c.sensor, pairs, seed,
                                      c.sim.observe_every, workers)
    except MrSlamError as exc:
        _fail(exc)
    write_json(out / "tracking.json", {"scenario": str(scenario), "pairs": pairs, "seed": seed,
                                       "summary": exp.summary(),
                                       "summary_crowded": exp.summary(crowded_only=True),
                                       "rows": exp.rows})
    for tag, row in (("all", exp.summary()), ("crowded", exp.summary(crowded_only=True))):
        typer.echo(f"{tag}: " + "  ".join(f"{k} {v:.3g}" for k, v in row.items()))
    typer.echo(f"results in {out}/ (tracking.json)")


@experiment_app.command("consistency", short_help="Mean pose NEES over time, many runs.")
def consistency(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML).")],
    seeds: Annotated[int, typer.Option(help="Monte Carlo runs per association mode.")] = 20,
    out: Annotated[Path, typer.Option("--out", "-o", help="Result folder (nees.png, .csv, .json).")
                   ] = Path("results/consistency"),
    workers: Annotated[int | None, typer.Option(help="Processes (default: cores).")] = None,
    robot: Annotated[int | None, typer.Option(help="Robot id (default: the first).")] = None,
    associations: Annotated[str, typer.Option(
        help="Comma-separated association modes.")] = "known,unknown",
) -> None:
    """Mean pose NEES over time against the 95% chi-square band (Bailey, Nieto, Nebot)."""
    from mrslam.experiments.consistency import run_consistency
    from mrslam.io.results import save_figure, write_csv, write_json
    from mrslam.io.scenario import load_config
    from mrslam.viz.figures import nees_figure
    from mrslam.viz.style import close

    modes = [a.strip() for a in associations.split(",") if a.strip()]
    bad = [a for a in modes if a not in ("known", "unknown")]
    if bad or not modes:
        _fail(MrSlamError(f"--associations: unknown mode(s) {bad or modes}; use known,unknown"))
    if seeds < 2:
        _fail(MrSlamError("--seeds: need at least 2 runs for a NEES band"))
    try:
        load_config(scenario)
        with _progress_bar("runs") as bar:
            task = bar.add_task(f"consistency of {scenario.name}", total=len(modes) * seeds)
            res = run_consistency(scenario, modes, seeds, robot_id=robot, workers=workers,
                                  progress=lambda n: bar.advance(task, n))
    except MrSlamError as exc:
        _fail(exc)
    write_json(out / "consistency.json", res.summary())
    cols = ["t_s", *[f"nees_{m}" for m in res.curves]]
    import numpy as np

    write_csv(out / "nees.csv", cols,
              np.column_stack([res.times_s, *res.curves.values()]))
    fig = nees_figure(res.times_s, res.curves, res.band, seeds,
                      f"{res.scenario}: mean pose NEES, {seeds} runs")
    save_figure(fig, out / "nees.png")
    close(fig)
    modes_summary: dict[str, dict[str, float]] = res.summary()["modes"]  # type: ignore[assignment]
    for mode, s in modes_summary.items():
        typer.echo(f"{mode}: inside the band until {s['inside_until_s']:.1f} s "
                   f"({100 * s['fraction_inside']:.0f}% of scans inside)")
    typer.echo(f"results in {out}/ (nees.png, consistency.json)")


def _register_optional() -> None:
    from mrslam import cli_log, cli_mrclam, cli_net, cli_reproduce

    app.command("mrclam", short_help="A mission on an MRCLAM dataset folder.")(cli_mrclam.mrclam)
    app.command("reproduce", short_help="The paper's Tables I-III and Fig. 2, and a report.")(
        cli_reproduce.reproduce)

    app.command("robot", short_help="One follower over the network.")(cli_net.robot)
    app.command("leader", short_help="The leader over the network.")(cli_net.leader)
    app.add_typer(cli_net.team_app, name="team")
    app.add_typer(cli_net.map_app, name="map")
    app.add_typer(cli_net.keys_app, name="keys")
    app.add_typer(cli_log.log_app, name="log")


_register_optional()


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    app()
