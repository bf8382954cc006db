"""Helpers shared by every command module (no imports of the command modules themselves)."""

from __future__ import annotations

import sys
from typing import Any, NoReturn

import typer

from mrslam.errors import MrSlamError


def fail(exc: MrSlamError) -> NoReturn:
    """A one-line error message and exit code 1."""
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(1)


def command_line() -> str:
    """The command as the user typed it (recorded in result folders)."""
    return " ".join(["mrslam", *sys.argv[1:]])


def progress_bar(unit: str = "steps") -> Any:
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total} " + unit), TimeRemainingColumn(),
                    transient=True)
