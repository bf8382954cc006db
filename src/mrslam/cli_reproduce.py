"""``mrslam reproduce``: run the paper's experiments and write the comparison report.

Registered by the main app as ``app.command()(reproduce)``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from mrslam.cli_common import PlainProgress, status
from mrslam.cli_common import command_line as _command
from mrslam.cli_common import fail as _fail
from mrslam.errors import MrSlamError


def reproduce(
    experiments: Annotated[list[str] | None, typer.Argument(
        help="Experiments to run: map_combination (Table I), overlap (Tables II-III), noise "
             "(Fig. 2), two_robots (VI.A), four_robots (VI.B), map_drift (the map-implied "
             "transform at Table III's overlaps). Default: all.",
        show_default=False)] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Result folder (resumes if it holds "
                                                          "runs).")] = Path("results/reproduce"),
    runs: Annotated[int | None, typer.Option(
        help="Runs per grid cell (default 50, missions 10; --quick: 10, missions 2).")] = None,
    quick: Annotated[bool, typer.Option("--quick", help="Fewer runs: the whole report in a few "
                                                        "minutes.")] = False,
    workers: Annotated[int | None, typer.Option(
        help="Local worker processes (default: the number of cores).")] = None,
    scheduler: Annotated[str | None, typer.Option(
        help="Run on a Dask cluster at tcp://HOST:PORT (needs the dist extra).")] = None,
    report_only: Annotated[bool, typer.Option(
        "--report-only", help="Rebuild the report from OUT's runs without running.")] = False,
    readme: Annotated[Path | None, typer.Option(
        help="Also replace the reproduction summary block of this README with the report's "
             "numbers.")] = None,
) -> None:
    """Reproduce the paper's Tables I-III, Fig. 2a-c and sections VI.A/VI.B; write report.md,
    report.html (self-contained) and the figures into OUT. A partial or --quick run into a
    folder that holds a fuller report merges into it. Ctrl-C (SIGINT) or SIGTERM stops the
    workers within seconds and keeps every finished run: the same command resumes."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from mrslam.experiments.reproduce import reproduce as run_reproduce
    from mrslam.experiments.reproduce_specs import check_experiments
    from mrslam.experiments.reproduce_sweep import SweepInterrupted, check_scheduler

    try:
        check_experiments(experiments or [])
        if runs is not None and runs < 1:
            raise _input_error(f"--runs must be >= 1, got {runs}")
        if workers is not None and workers < 1:
            raise _input_error(f"--workers must be >= 1, got {workers}")
        if scheduler is not None:
            check_scheduler(scheduler)
        if report_only:
            _report_only(out, readme)
            return
        status(f"reproduce: planning the runs into {out} ...")
        t0 = time.perf_counter()
        progress: Any = (
            Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                     TextColumn("runs"), TextColumn("[red]{task.fields[failed]} failed"),
                     TimeElapsedColumn(), TimeRemainingColumn(), transient=True)
            if sys.stdout.isatty() else PlainProgress("runs"))  # plain lines in logs and pipes
        with progress as bar:
            task = bar.add_task("reproduce", total=None, failed=0)

            def on_start(total: int, done: int) -> None:
                status(f"reproduce: {total} runs, {done} already done; a run's first result "
                       "can take a while (a fresh install compiles its FastSLAM kernels "
                       "first)")
                bar.update(task, total=total, completed=done)

            def on_done(rec: dict[str, Any], summary: Any) -> None:
                bar.update(task, advance=1, failed=summary.failed)

            with _heartbeat(lambda: bar.update(task, advance=0)):
                result = run_reproduce(out, experiments or [], runs=runs, quick=quick,
                                       workers=workers, scheduler=scheduler,
                                       command=_command(), on_start=on_start, on_done=on_done)
    except SweepInterrupted as exc:
        typer.echo(f"{exc} (folder {out})", err=True)
        raise typer.Exit(130) from None
    except MrSlamError as exc:
        _fail(exc)
    s = result.summary
    typer.echo(f"{s.planned} runs: {s.reused} reused, {s.computed} computed, {s.failed} failed "
               f"in {time.perf_counter() - t0:.1f} s")
    for rid in s.failed_ids:
        typer.echo(f"  failed: {rid} (see {out}/runs/{rid}.json)")
    typer.echo(f"report: {result.report_md}, {result.report_html}")
    if readme is not None:
        try:
            _splice(out, readme)
        except MrSlamError as exc:
            _fail(exc)


@contextmanager
def _heartbeat(beat: Callable[[], None], every_s: float = 1.0) -> Iterator[None]:
    """Call ``beat`` every ``every_s`` seconds while the body runs (the plain progress prints
    its line at most every few seconds, so a log shows the sweep is alive between results)."""
    import threading

    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(every_s):
            beat()

    t = threading.Thread(target=loop, name="progress-heartbeat", daemon=True)
    t.start()
    try:
        yield
    finally:
        stop.set()
        t.join()


def _report_only(out: Path, readme: Path | None) -> None:
    from mrslam.errors import InputError
    from mrslam.experiments.report import write_report

    if not (out / "runs").is_dir():
        raise InputError(f"--out {out}: no runs/ folder to build a report from")
    md, html, _ = write_report(out)
    typer.echo(f"report: {md}, {html}")
    if readme is not None:
        _splice(out, readme)


def _splice(out: Path, readme: Path) -> None:
    import os

    from mrslam.errors import InputError
    from mrslam.experiments.report_summary import splice_readme, summary_markdown
    from mrslam.io.results import atomic_write_bytes

    try:
        text = readme.read_text()
    except OSError as exc:
        raise InputError(f"--readme {readme}: cannot read it ({exc.strerror})") from None
    link = Path(os.path.relpath(out.resolve(), readme.resolve().parent)).as_posix()
    atomic_write_bytes(readme, splice_readme(text, summary_markdown(out, link)).encode())
    typer.echo(f"README: {readme} (reproduction summary from {out})")


def _input_error(msg: str) -> MrSlamError:
    from mrslam.errors import InputError

    return InputError(msg)
