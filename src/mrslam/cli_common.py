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


def plural(n: int, word: str, many: str | None = None) -> str:
    """``"1 collision"``, ``"3 collisions"``."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


def command_line() -> str:
    """The command as the user typed it (recorded in result folders)."""
    return " ".join(["mrslam", *sys.argv[1:]])


def progress_bar(unit: str = "steps") -> Any:
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total} " + unit), TimeRemainingColumn(),
                    transient=True)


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
