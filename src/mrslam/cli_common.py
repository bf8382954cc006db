"""Helpers shared by every command module (no imports of the command modules themselves)."""

from __future__ import annotations

import sys
import time
from typing import Any, NoReturn

import typer

from mrslam.errors import MrSlamError

#: how a summary names an alignment method
METHOD_TEXT = {"inter_robot": "inter-robot observations", "data_association": "data association",
               "fused": "the fused estimate"}


def fail(exc: MrSlamError) -> NoReturn:
    """A one-line error message and exit code 1."""
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(1)


def plural(n: int, word: str, many: str | None = None) -> str:
    """``"1 collision"``, ``"3 collisions"``."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


def command_line() -> str:
    """The command as the user typed it (recorded in result folders)."""
    return " ".join(["mrslam", *sys.argv[1:]])


def progress_bar(unit: str = "steps") -> Any:
    """A rich progress bar on a terminal; plain periodic lines on stderr otherwise.

    Both have rich's ``add_task(description, total=N)`` and ``advance(task, n)``.
    """
    if not sys.stdout.isatty():
        return PlainProgress(unit)
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total} " + unit), TimeRemainingColumn(),
                    transient=True)


class PlainProgress:
    """Progress as plain lines, at most one per ``every_s`` and one at the end of each task,
    for logs and pipes (no terminal control codes, no blank lines)."""

    def __init__(self, unit: str = "steps", every_s: float = 5.0, stream: Any = None) -> None:
        self.unit = unit
        self.every_s = every_s
        self.stream = stream
        self._tasks: list[dict[str, Any]] = []

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        for task in self._tasks:
            if not task["done"] and exc[0] is None:
                self._line(task)

    def add_task(self, description: str, total: float | None = None, **fields: Any) -> int:
        self._tasks.append({"description": description, "total": total, "completed": 0.0,
                            "t0": time.monotonic(), "last": time.monotonic(), "done": False,
                            "fields": dict(fields)})
        return len(self._tasks) - 1

    def advance(self, task_id: int, advance: float = 1) -> None:
        task = self._tasks[task_id]
        task["completed"] += advance
        now = time.monotonic()
        finished = task["total"] is not None and task["completed"] >= task["total"]
        if finished and not task["done"]:
            task["done"] = True
            self._line(task)
        elif now - task["last"] >= self.every_s:
            self._line(task)

    def update(self, task_id: int, total: float | None = None, completed: float | None = None,
               advance: float | None = None, **fields: Any) -> None:
        """rich's ``Progress.update``: set the total or the count, or advance; ``fields`` (such
        as ``failed``) are shown on the line."""
        task = self._tasks[task_id]
        if total is not None:
            task["total"] = total
        task["fields"].update(fields)
        if completed is not None:
            task["completed"] = completed
            if advance is None:
                return
        self.advance(task_id, 0 if advance is None else advance)

    def _line(self, task: dict[str, Any]) -> None:
        task["last"] = time.monotonic()
        done, total = task["completed"], task["total"]
        elapsed = task["last"] - task["t0"]
        text = f"{task['description']}: {done:.0f}"
        if total:
            text += f"/{total:.0f} {self.unit} ({100 * done / total:.0f}%)"
        else:
            text += f" {self.unit}"
        extra = "".join(f", {v} {k}" for k, v in task["fields"].items())
        line = f"{text}{extra}, {elapsed:.0f} s"
        if self.stream is None:
            typer.echo(line, err=True)
        else:
            print(line, file=self.stream, flush=True)


def status(message: str) -> None:
    """A one-line status message (on stderr) before a phase that takes a while."""
    typer.echo(message, err=True)


def hide_flag_types() -> None:
    """Show no ``<bool>`` type next to flags in ``--help`` (typer's rich help prints one)."""
    from typer.core import TyperOption

    original = getattr(TyperOption, "display_type_rich", None)
    if original is None or getattr(original, "_mrslam_patched", False):
        return

    def display_type_rich(self: Any, ctx: Any) -> str | None:
        if self.is_flag and self.metavar is None:
            return None
        return original(self, ctx)

    display_type_rich._mrslam_patched = True  # type: ignore[attr-defined]
    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]


#: ``--no-figures``: results only (maps, trajectories, metrics); the figures are written after
#: them, so a run that fails while drawing has already saved its results
NO_FIGURES_HELP = ("Write no figures (PNGs): the results only, without matplotlib's import "
                   "and drawing time.")
