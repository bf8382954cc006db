"""Goals in crowded space: the nearest point outside every disc, for a goal inside a margin.

A goal that lies inside a landmark's safety disc (its collision-probability margin, possibly
metres wide where the merged map is uncertain) cannot be planned to. The closed loop
(:func:`~mrslam.planning.closed_loop.drive_closed_loop`) then plans to the nearest safe point
instead, says so, and retries the goal itself as the margins shrink with the robot's own
observations. :func:`nearest_safe_point` searches rings around the goal, ``step_m`` apart and
sampled every ``step_m`` of arc, for the closest point outside every disc.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.planning.discs import TOL_M, Discs


def nearest_safe_point(discs: Discs, point: ArrayLike, max_distance_m: float = 30.0,
                       step_m: float = 0.1) -> FloatArray | None:
    """The nearest point ``(2,)`` to ``point`` outside every disc (by more than ``TOL_M``),
    within ``max_distance_m`` to the resolution ``step_m``; ``point`` itself when it is outside;
    ``None`` when there is none that close."""
    p = np.asarray(point, dtype=float).reshape(-1)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise InputError(f"nearest_safe_point: point must be two finite numbers, got {p.tolist()}")
    if not (math.isfinite(max_distance_m) and max_distance_m > 0 and step_m > 0):
        raise InputError("nearest_safe_point: max_distance_m and step_m must be > 0")
    if not len(discs):
        return p.copy()
    near = np.hypot(*(discs.centres - p).T) < discs.radii + max_distance_m + TOL_M
    c, r = discs.centres[near], discs.radii[near] + 2.0 * TOL_M
    if not np.any(np.hypot(*(c - p).T) < r):
        return p.copy()
    for rho in np.arange(step_m, max_distance_m + 0.5 * step_m, step_m):
        n = max(16, math.ceil(2.0 * math.pi * rho / step_m))
        a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        q = p + rho * np.stack([np.cos(a), np.sin(a)], axis=1)
        gap = np.hypot(q[:, None, 0] - c[None, :, 0], q[:, None, 1] - c[None, :, 1]) - r[None]
        free = np.flatnonzero(gap.min(axis=1) > 0.0)
        if free.size:
            return np.asarray(q[free[0]], dtype=float)
    return None
