"""Numeric CSV tables (landmarks, routes) read with clear errors."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mrslam import limits
from mrslam.errors import DataError


def read_numeric_csv(path: Path, min_columns: int = 2) -> tuple[list[str], NDArray[np.float64]]:
    """Read a CSV of numbers with an optional header row.

    Returns the header (column names, lower case; ``x, y, ...`` when there is none) and the
    ``(rows, columns)`` array. A malformed line is a :class:`DataError` naming file and line.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 CSV text (byte {exc.start})") from None
    rows: list[list[float]] = []
    header: list[str] | None = None
    width = None
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        cells = [c.strip() for c in row]
        if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
            continue
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if header is None and not rows:
                header = [c.lower() for c in cells]
                width = len(header)
                continue
            raise DataError(f"{path}, line {lineno}: not a number in {','.join(cells)!r}") from None
        if width is None:
            width = len(values)
        if len(values) != width:
            raise DataError(f"{path}, line {lineno}: expected {width} columns, got {len(values)}")
        if not all(np.isfinite(values)):
            raise DataError(f"{path}, line {lineno}: NaN or infinite value")
        rows.append(values)
    if not rows:
        raise DataError(f"{path}: no data rows")
    assert width is not None
    if width < min_columns:
        raise DataError(f"{path}: expected at least {min_columns} columns, got {width}")
    names = header or ["x", "y", "z", "width"][:width] + [f"c{i}" for i in range(4, width)]
    return names, np.asarray(rows, dtype=float)


def _bounded(path: Path, table: NDArray[np.float64], names: list[str],
             quantity: str) -> NDArray[np.float64]:
    """``table`` if every value is within the physical limit of ``quantity``
    (:mod:`mrslam.limits`), else a :class:`DataError` naming the file and column."""
    for j, name in enumerate(names):
        why = limits.violation(table[:, j], quantity)
        if why is not None:
            row = int(np.flatnonzero(~((table[:, j] >= limits.TABLE[quantity][0])
                                       & (table[:, j] <= limits.TABLE[quantity][1])))[0])
            raise DataError(f"{path}: data row {row + 1}, column {name}: {why}")
    return table


def read_landmarks_csv(path: Path) -> NDArray[np.float64]:
    """Landmarks ``(N, 2..4)``: columns x, y and optionally z and width (by header name)."""
    names, data = read_numeric_csv(path)
    col = {n: i for i, n in enumerate(names)}
    if "x" not in col or "y" not in col:
        raise DataError(f"{path}: landmark file needs columns x and y, found {names}")
    out = [data[:, col["x"]], data[:, col["y"]]]
    if "z" in col:
        out.append(data[:, col["z"]])
        if "width" in col:
            out.append(data[:, col["width"]])
    elif "width" in col:
        raise DataError(f"{path}: a 'width' column needs a 'z' column too")
    table = np.column_stack(out)
    if table.shape[1] > 3 and np.any(table[:, 3] < 0):
        raise DataError(f"{path}: negative landmark width")
    _bounded(path, table[:, :2], ["x", "y"], "coordinate")
    if table.shape[1] > 2:
        _bounded(path, table[:, 2:], ["z", "width"][:table.shape[1] - 2], "signature")
    return table


def read_route_csv(path: Path) -> NDArray[np.float64]:
    """Waypoints ``(W, 2)`` from columns x, y."""
    names, data = read_numeric_csv(path)
    col = {n: i for i, n in enumerate(names)}
    if "x" not in col or "y" not in col:
        raise DataError(f"{path}: route file needs columns x and y, found {names}")
    return _bounded(path, np.column_stack([data[:, col["x"]], data[:, col["y"]]]), ["x", "y"],
                    "coordinate")
