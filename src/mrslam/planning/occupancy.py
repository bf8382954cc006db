"""The occupancy grid the safe planner's search runs on (:mod:`mrslam.planning.curvature`).

A cell is blocked when its centre is within ``radius + grid_m / sqrt(2)`` of a disc's centre, so
a free cell lies wholly outside every disc. On it: the distance transform (the clearance cost),
the coarse 8-connected grid distance to the goal (the search's heuristic) and the certificate
that a goal is cut off from a start (:func:`cut_off`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt, label
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from mrslam.arrays import BoolArray, FloatArray
from mrslam.planning.discs import Discs


class Occupancy:
    """The occupancy grid, its distance transform and the search area for one set of discs."""

    def __init__(self, discs: Discs, points: FloatArray, grid_m: float, pad_m: float) -> None:
        self.discs = discs
        self.h = grid_m
        c, r = discs.centres, discs.radii
        if len(discs):
            lo = np.minimum(np.min(c - r[:, None], axis=0), points.min(axis=0))
            hi = np.maximum(np.max(c + r[:, None], axis=0), points.max(axis=0))
        else:
            lo, hi = points.min(axis=0), points.max(axis=0)
        self.lo = lo - pad_m
        n = np.ceil((hi + pad_m - self.lo) / grid_m).astype(np.int64) + 1
        self.shape = (int(n[0]), int(n[1]))
        self.blocked = np.zeros(self.shape, dtype=bool)
        for cc, rr in zip(c, r, strict=True):
            self._paint(cc, rr)
        self._clearance: FloatArray | None = None

    def _paint(self, centre: FloatArray, radius: float) -> None:
        h = self.h
        rr = radius + h * math.sqrt(0.5)
        i0 = max(0, int((centre[0] - rr - self.lo[0]) // h))
        i1 = min(self.shape[0], int((centre[0] + rr - self.lo[0]) // h) + 2)
        j0 = max(0, int((centre[1] - rr - self.lo[1]) // h))
        j1 = min(self.shape[1], int((centre[1] + rr - self.lo[1]) // h) + 2)
        if i1 <= i0 or j1 <= j0:
            return
        xs = self.lo[0] + h * (np.arange(i0, i1) + 0.5) - centre[0]
        ys = self.lo[1] + h * (np.arange(j0, j1) + 0.5) - centre[1]
        self.blocked[i0:i1, j0:j1] |= xs[:, None] ** 2 + ys[None, :] ** 2 < rr * rr

    #: the clearance grid is this many times coarser than the occupancy grid (a cost term only)
    CLEARANCE_COARSEN = 2

    @property
    def clearance(self) -> FloatArray:
        """Distance [m] to the nearest blocked cell on a grid ``CLEARANCE_COARSEN`` times
        coarser (a coarse cell is blocked when any of its cells is): index with
        ``ix // CLEARANCE_COARSEN``. Large where nothing is blocked."""
        if self._clearance is None:
            k = self.CLEARANCE_COARSEN
            nx, ny = -(-self.shape[0] // k), -(-self.shape[1] // k)
            pad = np.zeros((nx * k, ny * k), dtype=bool)
            pad[: self.shape[0], : self.shape[1]] = self.blocked
            coarse = pad.reshape(nx, k, ny, k).any(axis=(1, 3))
            if coarse.any():
                self._clearance = np.asarray(distance_transform_edt(~coarse), dtype=float) * (
                    self.h * k)
            else:
                self._clearance = np.full((nx, ny), 1e9)
        return self._clearance

    def cells(self, x: FloatArray, y: FloatArray) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                                             BoolArray]:
        ix = np.floor((x - self.lo[0]) / self.h).astype(np.int64)
        iy = np.floor((y - self.lo[1]) / self.h).astype(np.int64)
        inside = (ix >= 0) & (ix < self.shape[0]) & (iy >= 0) & (iy < self.shape[1])
        # (minimum/maximum, not np.clip: the search calls this per expansion, where np.clip's
        # overhead was a sixth of the search's time)
        return (np.minimum(np.maximum(ix, 0), self.shape[0] - 1),
                np.minimum(np.maximum(iy, 0), self.shape[1] - 1), inside)

    def contains(self, p: FloatArray) -> bool:
        return bool(np.all(p >= self.lo) and np.all(
            p < self.lo + self.h * np.asarray(self.shape)))


def grid_heuristic(occ: Occupancy, goal: FloatArray, cell_m: float) -> tuple[FloatArray, int]:
    """8-connected distance [m] to the goal on a coarse grid, and the coarsening factor."""
    k = max(1, round(cell_m / occ.h))
    nx, ny = -(-occ.shape[0] // k), -(-occ.shape[1] // k)
    pad = np.ones((nx * k, ny * k), dtype=bool)
    pad[: occ.shape[0], : occ.shape[1]] = occ.blocked
    coarse = pad.reshape(nx, k, ny, k).all(axis=(1, 3))
    free: BoolArray = np.asarray(~coarse, dtype=bool)
    idx = -np.ones((nx, ny), np.int64)
    idx[free] = np.arange(int(free.sum()))
    rows, cols, w = [], [], []
    for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = free[max(0, -dx): nx - max(0, dx), max(0, -dy): ny - max(0, dy)]
        b = free[max(0, dx): nx - max(0, -dx), max(0, dy): ny - max(0, -dy)]
        ok = a & b
        ia = idx[max(0, -dx): nx - max(0, dx), max(0, -dy): ny - max(0, dy)][ok]
        ib = idx[max(0, dx): nx - max(0, -dx), max(0, dy): ny - max(0, -dy)][ok]
        rows.append(ia)
        cols.append(ib)
        w.append(np.full(ia.shape[0], k * occ.h * math.hypot(dx, dy)))
    n_free = int(free.sum())
    graph = csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n_free, n_free))
    gi = int((goal[0] - occ.lo[0]) // (occ.h * k))
    gj = int((goal[1] - occ.lo[1]) // (occ.h * k))
    out = np.full((nx, ny), np.inf)
    if idx[gi, gj] >= 0:
        d = dijkstra(graph, directed=False, indices=int(idx[gi, gj]))
        out[free] = d
    return out, k


def cut_off(occ: Occupancy, start_xy: FloatArray, start_reach_m: float, goal_xy: FloatArray,
            goal_reach_m: float) -> bool:
    """Whether no 8-connected chain of free cells joins a cell whose centre is within
    ``goal_reach_m`` of the goal to one within ``start_reach_m`` of the start (the cells near
    the start counted free whether blocked or not).

    A certificate for a search whose consecutive samples are at most a cell apart (they then lie
    in 8-neighbouring cells) and that keeps only samples in free cells, except within
    ``start_reach_m`` of the start: no such search reaches the goal when this is true."""
    h = occ.h
    xs = occ.lo[0] + h * (np.arange(occ.shape[0]) + 0.5)
    ys = occ.lo[1] + h * (np.arange(occ.shape[1]) + 0.5)
    near_start = np.hypot(xs[:, None] - start_xy[0], ys[None, :] - start_xy[1]) <= start_reach_m
    free = ~occ.blocked | near_start
    labels, _ = label(free, structure=np.ones((3, 3), dtype=int))
    at_goal = np.hypot(xs[:, None] - goal_xy[0], ys[None, :] - goal_xy[1]) <= goal_reach_m
    goal_parts = np.unique(labels[at_goal & free])
    start_parts = np.unique(labels[near_start])
    return not np.intersect1d(goal_parts[goal_parts > 0], start_parts[start_parts > 0]).size
