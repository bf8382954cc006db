"""The paper's experiments (sections V and VI) as independent, seeded, recorded runs.

Experiments (names for ``mrslam reproduce``):

- ``map_combination`` (Table I): the controlled-overlap scenario at ``table1_overlap`` shared
  landmarks, with each robot's single map taken as the maximum-weight particle's, the paper's
  weighted combination (eq. 14-15) or the moment-matched mixture.
- ``overlap`` (Tables II, III, the overlap figure and the crossing point): the same scenario with
  ``K`` shared landmarks for every ``K`` of ``overlaps``.
- ``noise`` (Fig. 2a-c): ``noise_overlap`` shared landmarks, the range noise of the landmark
  sensor only (2a), of the inter-robot sensor only (2b) or of both (2c) swept over ``noises_m``,
  bearing noise fixed.
- ``two_robots`` / ``four_robots`` (sections VI.A, VI.B): the missions of
  ``configs/two_robots.toml`` and ``configs/four_robots.toml``.

Every run uses the design's ``signature`` (the paper's: width alone) and ``refine`` (the paper's:
no Gauss-Newton refinement of RANSAC's winner); each rendezvous also records the overlap counted
under both signatures, what Fig. 3's selector picks under each, and data association with the
refinement switched the other way, so the report compares them on the same maps.

The controlled-overlap scenario (``configs/reproduce/two_robot_overlap.toml``): robot 1 drives
east along ``y = 0``, robot 2 south along ``x = 100``; they meet once near ``(93, 7)``.
``overlap_world`` (:mod:`~mrslam.experiments.reproduce_run`) places landmarks only robot 1 can
see, landmarks only robot 2 can see and ``K`` landmarks in the meeting box both see before the
rendezvous, so ``K`` is the overlap; the true overlap of the two maps is recorded per run.

Each run is a ``RunSpec`` (experiment, parameters, seed; the grids and the plan in
:mod:`~mrslam.experiments.reproduce_specs`) and ``run_one``
(:mod:`~mrslam.experiments.reproduce_run`) turns it into a JSON-able record: the spec, the
resolved config, the generated landmarks, the package version and the results. ``run_sweep``
(:mod:`~mrslam.experiments.reproduce_sweep`) runs specs on any
:class:`concurrent.futures.Executor`, writes one ``runs/<run_id>.json`` per run as it finishes,
skips runs already written (resume) and records a run that raises with its error instead of
stopping. :func:`reproduce` plans, runs and reports.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrslam.experiments.reproduce_specs import Design, plan_runs
from mrslam.experiments.reproduce_sweep import (
    SweepSummary,
    check_scheduler,
    is_done,
    load_record,
    open_executor,
    run_path,
    run_sweep,
    write_manifest,
)


@dataclass(frozen=True)
class ReproduceResult:
    """A finished ``reproduce``: the folder, the sweep summary and the report files."""

    out_dir: Path
    summary: SweepSummary
    report_md: Path
    report_html: Path
    figures: tuple[Path, ...]


def reproduce(out_dir: Path, experiments: Sequence[str] = (), runs: int | None = None,
              quick: bool = False, executor: Executor | None = None, workers: int | None = None,
              scheduler: str | None = None, design: Design | None = None, command: str = "",
              on_start: Callable[[int, int], None] | None = None,
              on_done: Callable[[dict[str, Any], SweepSummary], None] | None = None
              ) -> ReproduceResult:
    """Plan, run (resuming) and report the paper's experiments into ``out_dir``.

    ``on_start(total, already_done)`` is called once the plan is known. ``executor`` wins over
    ``workers``/``scheduler`` (see :func:`open_executor`). The report covers the folder's
    earlier valid runs too (:func:`write_manifest`). SIGINT or SIGTERM raise
    :class:`SweepInterrupted` after the workers have stopped; the report is then not rewritten.
    """
    from mrslam.experiments.report import write_report

    design = design or Design()
    specs = plan_runs(experiments, runs, quick, design)
    if scheduler is not None:
        check_scheduler(scheduler)
    out_dir = Path(out_dir)
    write_manifest(out_dir, specs, design, command)
    if on_start is not None:
        done = sum(is_done(load_record(run_path(out_dir, s)), s) for s in specs)
        on_start(len(specs), done)
    if executor is not None:
        summary = run_sweep(specs, out_dir, executor, on_done=on_done)
    else:
        with open_executor(workers, scheduler) as ex:
            summary = run_sweep(specs, out_dir, ex, on_done=on_done)
    md, html, figs = write_report(out_dir)
    return ReproduceResult(out_dir, summary, md, html, tuple(figs))
