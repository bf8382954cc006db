"""Trajectory files: our CSV and the TUM format other tools (evo, rpg_trajectory_evaluation) read.

Every trajectory a run writes goes through :func:`write_trajectory`, so simulated runs and the
MRCLAM pipeline give the same two files per trajectory::

    <stem>.csv   t_s, x_m, y_m, theta_rad                 (header line; NaN where unknown)
    <stem>.tum   t x y z qx qy qz qw                       (TUM RGB-D format, space separated)

The TUM file is the planar pose lifted to 3-D: ``z = 0`` and the rotation ``theta`` about the z
axis as the unit quaternion ``(0, 0, sin(theta/2), cos(theta/2))``. Rows with a non-finite value
(ground truth missing at that instant) are left out of the TUM file, since TUM has no missing
values; tools associate the two files of a run by their timestamps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.errors import DataError
from mrslam.io.results import atomic_write_bytes, format_rows, write_csv

CSV_COLUMNS = ["t_s", "x_m", "y_m", "theta_rad"]


def tum_rows(t_s: ArrayLike, pose: ArrayLike) -> NDArray[np.float64]:
    """``(K, 8)`` TUM rows ``t x y z qx qy qz qw`` of the finite rows of ``(N,)`` times and
    ``(N, 3)`` planar poses ``(x [m], y [m], theta [rad])``."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    p = np.asarray(pose, dtype=float).reshape(-1, 3)
    if t.shape[0] != p.shape[0]:
        raise DataError(f"trajectory: {t.shape[0]} times but {p.shape[0]} poses")
    ok = np.isfinite(t) & np.all(np.isfinite(p), axis=1)
    t, p = t[ok], p[ok]
    half = 0.5 * p[:, 2]
    zeros = np.zeros_like(t)
    return np.column_stack([t, p[:, 0], p[:, 1], zeros, zeros, zeros, np.sin(half),
                            np.cos(half)])


def write_tum(path: Path, t_s: ArrayLike, pose: ArrayLike) -> None:
    """Atomic TUM file of a planar trajectory (see the module docstring)."""
    atomic_write_bytes(path, format_rows(tum_rows(t_s, pose), "%.9f", " ").encode())


def read_tum(path: Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Times ``(N,)`` and planar poses ``(N, 3)`` of a TUM file written by :func:`write_tum`."""
    try:
        rows = np.loadtxt(path, ndmin=2, comments="#")
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot read a TUM trajectory ({exc})") from None
    if rows.size and rows.shape[1] != 8:
        raise DataError(f"{path}: TUM rows need 8 columns (t x y z qx qy qz qw), got "
                        f"{rows.shape[1]}")
    rows = rows.reshape(-1, 8)
    theta = 2.0 * np.arctan2(rows[:, 6], rows[:, 7])
    theta = np.arctan2(np.sin(theta), np.cos(theta))
    return rows[:, 0], np.column_stack([rows[:, 1], rows[:, 2], theta])


def write_trajectory(folder: Path, stem: str, t_s: ArrayLike, pose: ArrayLike) -> None:
    """``folder/<stem>.csv`` and ``folder/<stem>.tum`` of one trajectory."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    write_csv(folder / f"{stem}.csv", CSV_COLUMNS,
              np.column_stack([t, np.asarray(pose, dtype=float).reshape(-1, 3)]))
    write_tum(folder / f"{stem}.tum", t, pose)
