"""Sizes the code keeps: no source file of the package over 800 lines, no function over 100
lines, except a function whose comment says why it is one (a comment containing
``one function:`` in the 3 lines above its ``def`` or above its first decorator)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "mrslam"
MAX_FILE_LINES = 800
MAX_FUNCTION_LINES = 100
MARKER = "one function:"
def _files() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _marked(lines: list[str], node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """A comment holding the marker in the 3 lines above the ``def`` or its first decorator."""
    tops = {node.lineno, *(d.lineno for d in node.decorator_list)}
    for top in (node.lineno, min(tops)):
        for line in lines[max(0, top - 4): top - 1]:
            text = line.strip()
            if text.startswith("#") and MARKER in text:
                return True
    return False


def _oversized() -> list[tuple[str, str]]:
    """``(name, what)`` for every file and unmarked function over its limit."""
    out: list[tuple[str, str]] = []
    for path in _files():
        rel = path.relative_to(PACKAGE).as_posix()
        text = path.read_text()
        lines = text.splitlines()
        if len(lines) > MAX_FILE_LINES:
            out.append((rel, f"{rel}: {len(lines)} lines > {MAX_FILE_LINES}"))
        for node in ast.walk(ast.parse(text, filename=str(path))):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            n = (node.end_lineno or node.lineno) - node.lineno + 1
            if n > MAX_FUNCTION_LINES and not _marked(lines, node):
                out.append((f"{rel}:{node.name}",
                            f"{rel}:{node.lineno} {node.name}: {n} lines > "
                            f"{MAX_FUNCTION_LINES} (split it into named steps, or say why it is "
                            f"one with a '# {MARKER} ...' comment above it)"))
    return out


def test_no_file_or_function_over_its_limit() -> None:
    bad = [what for _, what in _oversized()]
    assert not bad, "\n".join(bad)


def test_the_marker_is_read_above_the_def_or_its_decorators() -> None:
    src = ("import functools\n\n\n# one function: why\n@functools.cache\n@functools.wraps(len)\n"
           "def f():\n    pass\n\n\ndef g():\n    pass\n")
    tree = ast.parse(src)
    f, g = (n for n in tree.body if isinstance(n, ast.FunctionDef))
    lines = src.splitlines()
    assert _marked(lines, f) and not _marked(lines, g)
