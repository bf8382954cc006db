"""Running a sweep: every run on any executor (a local process pool or a Dask cluster), one
record file per run as it finishes, resume from the files, failures recorded, SIGINT/SIGTERM
stopping the workers, and the sweep's manifest."""

from __future__ import annotations

import logging
import os
import re
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mrslam import __version__
from mrslam.errors import InputError, MrSlamError, NetworkError
from mrslam.experiments.records import RUN_SCHEMA, record_digest, valid_record
from mrslam.experiments.reproduce_run import run_one
from mrslam.experiments.reproduce_specs import EXPERIMENTS, Design, RunSpec
from mrslam.io.results import write_json

log = logging.getLogger(__name__)

SWEEP_SCHEMA = "mrslam.reproduce.sweep/2"

Task = Callable[[RunSpec], dict[str, Any]]


def error_record(spec: RunSpec, exc: BaseException, tb: str = "") -> dict[str, Any]:
    """The record of a run that raised (the sweep goes on)."""
    return {
        "schema": RUN_SCHEMA,
        "run_id": spec.run_id,
        "status": "error",
        "spec": spec.to_dict(),
        "seed": spec.seed,
        "package": {"name": "mrslam", "version": __version__},
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": tb,
    }


def guarded(task: Task, spec: RunSpec) -> dict[str, Any]:
    """``task(spec)``, or the error record if it raises (runs on the worker)."""
    try:
        return task(spec)
    except Exception as exc:
        return error_record(spec, exc, traceback.format_exc())


def run_path(out_dir: Path, spec: RunSpec) -> Path:
    return Path(out_dir) / "runs" / f"{spec.run_id}.json"


def write_record(path: Path, rec: dict[str, Any]) -> None:
    """Write a run record atomically with its digest."""
    write_json(path, {**rec, "digest": record_digest(rec)})


def load_record(path: Path) -> dict[str, Any] | None:
    """A run file, or None when it is missing, unreadable, of an older schema or edited (its
    digest does not match): such a run is recomputed. A torn write cannot happen."""
    import json

    try:
        rec = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    if not valid_record(rec):
        log.warning("run file %s is edited or of an older schema: it will be recomputed", path)
        return None
    return rec if isinstance(rec, dict) else None


def is_done(rec: dict[str, Any] | None, spec: RunSpec, retry_failed: bool = True) -> bool:
    """Whether a stored record already answers ``spec`` (same spec; ok, or failed and failures
    are not retried)."""
    if rec is None or rec.get("spec") != _jsonable_spec(spec):
        return False
    return rec.get("status") == "ok" or not retry_failed


def _jsonable_spec(spec: RunSpec) -> Any:
    import json

    return json.loads(json.dumps(spec.to_dict()))


@dataclass
class SweepSummary:
    """What a sweep did: runs planned, reused from an earlier sweep, computed and failed."""

    planned: int = 0
    reused: int = 0
    computed: int = 0
    failed: int = 0
    failed_ids: list[str] = field(default_factory=list)
    wall_s: float = 0.0


def write_manifest(out_dir: Path, specs: Sequence[RunSpec], design: Design | None,
                   command: str = "") -> list[str]:
    """``sweep.json``: the design, the run ids of the report, the package version and the
    commands. A folder's earlier runs stay in the report (a partial or ``--quick`` run merges
    into a fuller report, never replaces it): run ids of the previous manifest whose files are
    valid records are kept after the new plan. Returns the run ids."""
    import json

    out_dir = Path(out_dir)
    path = out_dir / "sweep.json"
    new = [s.run_id for s in specs]
    kept: list[str] = []
    commands: list[str] = []
    try:
        old = json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, ValueError):
        old = {}
    if isinstance(old, dict) and old.get("schema") == SWEEP_SCHEMA:
        seen = set(new)
        for rid in old.get("runs", []):
            if isinstance(rid, str) and rid not in seen and re.fullmatch(r"[\w.\-]+", rid):
                if load_record(out_dir / "runs" / f"{rid}.json") is not None:
                    kept.append(rid)
                    seen.add(rid)
        commands = [c for c in old.get("commands", []) if isinstance(c, str)]
    if command and command not in commands:
        commands.append(command)
    runs = new + kept
    experiments = {s.experiment for s in specs} | {rid.split("-")[0] for rid in kept}
    write_json(path, {
        "schema": SWEEP_SCHEMA,
        "package": {"name": "mrslam", "version": __version__},
        "command": command,
        "commands": commands,
        "design": (design or Design()).to_dict(),
        "experiments": sorted(experiments & set(EXPERIMENTS), key=EXPERIMENTS.index),
        "runs": runs,
    })
    return runs


def run_sweep(specs: Sequence[RunSpec], out_dir: Path, executor: Executor,
              task: Task = run_one, *, retry_failed: bool = True,
              on_done: Callable[[dict[str, Any], SweepSummary], None] | None = None
              ) -> SweepSummary:
    """Run every spec not already recorded in ``out_dir/runs`` and record each as it finishes.

    Args:
        specs: the runs (run ids must be unique).
        out_dir: the result folder; records go to ``runs/<run_id>.json`` (atomic writes).
        executor: any :class:`concurrent.futures.Executor` (process pool, Dask, threads).
        task: the run function (picklable for process executors).
        retry_failed: recompute runs recorded as failed.
        on_done: called after each run is recorded (progress bars).

    Returns:
        The :class:`SweepSummary`. A run that raises, on the worker or in transit, is recorded
        with ``status: error`` and its message; the others go on.
    """
    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        raise InputError("run ids must be unique within a sweep")
    t0 = time.perf_counter()
    summary = SweepSummary(planned=len(specs))
    todo: list[RunSpec] = []
    for s in specs:
        if is_done(load_record(run_path(out_dir, s)), s, retry_failed):
            summary.reused += 1
        else:
            todo.append(s)
    log.info("sweep: %d runs, %d already recorded, %d to run", len(specs), summary.reused,
             len(todo))
    futures: dict[Future[dict[str, Any]], RunSpec] = {}
    recorded: set[Future[dict[str, Any]]] = set()

    def record(fut: Future[dict[str, Any]]) -> None:
        spec = futures[fut]
        recorded.add(fut)
        try:
            rec = fut.result()
        except Exception as exc:  # the worker died or the result could not be transferred
            rec = error_record(spec, exc, traceback.format_exc())
        write_record(run_path(out_dir, spec), rec)
        summary.computed += 1
        if rec.get("status") != "ok":
            summary.failed += 1
            summary.failed_ids.append(spec.run_id)
            log.warning("run %s failed: %s", spec.run_id, rec.get("error"))
        if on_done is not None:
            on_done(rec, summary)

    try:
        with stop_on_signals():
            for s in todo:
                futures[executor.submit(guarded, task, s)] = s
            for fut in as_completed(futures):
                record(fut)
    except SweepInterrupted:
        _stop_executor(executor, futures, recorded, record)
        summary.wall_s = time.perf_counter() - t0
        raise SweepInterrupted(f"interrupted: {summary.computed} runs computed and recorded, "
                               f"{summary.reused} reused; run the same command again to "
                               "resume", summary) from None
    summary.wall_s = time.perf_counter() - t0
    return summary


class SweepInterrupted(MrSlamError):
    """SIGINT or SIGTERM stopped a sweep; every finished run is recorded."""

    def __init__(self, message: str = "interrupted", summary: SweepSummary | None = None
                 ) -> None:
        super().__init__(message)
        self.summary = summary


@contextmanager
def stop_on_signals() -> Iterator[None]:
    """Turn SIGINT and SIGTERM into :class:`SweepInterrupted` in the main thread (elsewhere a
    no-op); the previous handlers come back on exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        raise SweepInterrupted(f"interrupted by {signal.Signals(signum).name}")

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def _stop_executor(executor: Executor, futures: Mapping[Future[dict[str, Any]], RunSpec],
                   recorded: set[Future[dict[str, Any]]],
                   record: Callable[[Future[dict[str, Any]]], None],
                   grace_s: float = 5.0) -> None:
    """Cancel the queued runs, record those that finish within ``grace_s`` and terminate the
    workers of a local process pool that are still busy (no orphan process is left)."""
    with _ignoring_signals():
        for fut in futures:
            fut.cancel()
        running = [f for f in futures if not f.cancelled() and f not in recorded]
        done, _ = wait(running, timeout=grace_s)
        for fut in done:
            if fut not in recorded and not fut.cancelled() and fut.exception() is None:
                record(fut)
        if isinstance(executor, ProcessPoolExecutor):
            procs = list((executor._processes or {}).values())
            for p in procs:
                if p.is_alive():
                    p.terminate()
            executor.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.join(timeout=grace_s)
                if p.is_alive():
                    p.kill()
                    p.join(timeout=grace_s)
        else:
            executor.shutdown(wait=False, cancel_futures=True)


@contextmanager
def _ignoring_signals() -> Iterator[None]:
    """A repeated SIGINT/SIGTERM while a sweep shuts down does not cut the clean-up short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT,
                                                                     signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def _worker_init() -> None:
    """Pool workers leave SIGINT to the parent (which stops them) and die on SIGTERM."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


SCHEDULER_RE = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):(\d{1,5})$")


def check_scheduler(address: str) -> str:
    """A Dask scheduler address ``tcp://HOST:PORT`` (or ``tls://``); anything else raises."""
    m = SCHEDULER_RE.match(address.strip())
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise InputError(f"bad scheduler address {address!r} (expected tcp://HOST:PORT)")
    return address.strip()


@contextmanager
def open_executor(workers: int | None = None, scheduler: str | None = None,
                  timeout_s: float = 10.0) -> Iterator[Executor]:
    """A local process pool (``workers`` processes, default the number of cores), or the
    executor of a Dask cluster when ``scheduler`` is given (needs the ``dist`` extra)."""
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    if scheduler is None:
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                                 initializer=_worker_init) as pool:
            yield pool
        return
    address = check_scheduler(scheduler)
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler needs the 'distributed' package: "
                         "pip install 'mrslam[dist]'") from None
    try:
        client = Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        raise NetworkError(f"cannot connect to the Dask scheduler at {address} ({exc})"
                           ) from None
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()
