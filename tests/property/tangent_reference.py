"""The tangent planner as it was before visibility pruning (commit 8adea73), kept to check that
the pruned search gives the same answers: phase 1 on each disc's nearest neighbours, phase 2 on
every remaining disc pair whose lower bound is below the phase-1 length."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from mrslam.errors import InputError
from mrslam.planning.discs import Discs, segments_blocked
from mrslam.planning.tangent import (
    _BOUND_SLACK,
    _GOAL,
    _START,
    DiscPath,
    IntArray,
    _bitangents,
    _blocking_keys,
    _build_graph,
    _check_inside,
    _enclosed_error,
    _pieces,
    _pieces_length,
    _point_tangents,
    _Segs,
    _solve,
    densify,
    separated_by_grid,
)

_PAIRS_PER_BLOCK = 1_000_000


def _near_pairs(discs: Discs, tree: cKDTree, k: int) -> IntArray:
    """``(P, 2)`` unique pairs ``i < j`` of each disc with its ``k`` nearest discs."""
    n = len(discs)
    if n < 2:
        return np.zeros((0, 2), np.int64)
    kk = min(k + 1, n)
    _, nb = tree.query(discs.centres, k=kk)
    nb = np.asarray(nb, dtype=np.int64).reshape(n, kk)
    i = np.repeat(np.arange(n), kk)
    j = nb.reshape(-1)
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    ok = lo != hi
    keys = np.unique(lo[ok] * n + hi[ok])
    return np.stack([keys // n, keys % n], axis=1)


def _far_pair_blocks(n: int, near_keys: IntArray) -> Iterator[tuple[IntArray, IntArray]]:
    """All pairs ``i < j`` not in ``near_keys`` (keys ``i * n + j``), in blocks of rows."""
    rows = max(1, _PAIRS_PER_BLOCK // max(n, 1))
    cols = np.arange(n, dtype=np.int64)
    for r0 in range(0, n - 1, rows):
        r1 = min(n - 1, r0 + rows)
        I = np.arange(r0, r1, dtype=np.int64)[:, None]
        mask = cols[None, :] > I
        ii = np.broadcast_to(I, mask.shape)[mask]
        jj = np.broadcast_to(cols[None, :], mask.shape)[mask]
        if near_keys.size:
            keep = ~np.isin(ii * n + jj, near_keys, assume_unique=False)
            ii, jj = ii[keep], jj[keep]
        yield ii, jj



def reference_shortest_path(
    discs: Discs,
    start_xy: ArrayLike,
    goal_xy: ArrayLike,
    neighbours: int = 8,
    spacing_m: float = 0.25,
) -> DiscPath:
    """Exact shortest path for a point robot among open discs (see the module docstring).

    Args:
        discs: obstacles (already inflated).
        start_xy, goal_xy: ``(2,)`` points [m].
        neighbours: nearest discs per disc in phase 1 (speed only).
        spacing_m: spacing of ``DiscPath.waypoints`` [m].

    Raises:
        UnreachableGoalError: start or goal inside a disc (``kind`` ``"start_inside"`` /
            ``"goal_inside"``), or separated by discs (``"enclosed"``).
    """
    s = np.asarray(start_xy, dtype=float).reshape(2)
    g = np.asarray(goal_xy, dtype=float).reshape(2)
    if spacing_m <= 0.0:
        raise InputError(f"spacing_m must be > 0, got {spacing_m}")
    _check_inside(discs, s, "start")
    _check_inside(discs, g, "goal")
    direct = ("segment", (float(s[0]), float(s[1]), float(g[0]), float(g[1])))
    if len(discs) == 0 or not segments_blocked(s[None], g[None], discs)[0]:
        return DiscPath(densify([direct], spacing_m), float(np.hypot(*(g - s))), (direct,), 2, 1,
                        1)
    n = len(discs)
    tree = discs.tree()
    blocking = _blocking_keys(discs, tree)

    def checked(segs: _Segs) -> _Segs:
        blocked = segments_blocked(segs.p0, segs.p1, discs, segs.da, segs.db)
        return segs.select(~blocked)

    near = _near_pairs(discs, tree, neighbours)
    pt = _Segs.concat([_point_tangents(s, _START, discs), _point_tangents(g, _GOAL, discs)])
    cand1 = _Segs.concat([pt, _bitangents(near[:, 0], near[:, 1], discs)])
    valid = checked(cand1)  # the direct start-goal segment is known to be blocked
    n_checked = len(cand1) + 1
    graph = _build_graph(valid, discs, s, g, blocking)
    U, seq = _solve(graph)

    # phase 2: far bitangents that can still lie on a path shorter than U
    c, r = discs.centres, discs.radii
    ds = np.maximum(np.hypot(*(c - s).T) - r, 0.0)
    dg = np.maximum(np.hypot(*(c - g).T) - r, 0.0)
    if math.isfinite(U):
        bound = U * (1.0 + _BOUND_SLACK) + _BOUND_SLACK
    else:
        bound = math.inf
        side = separated_by_grid(discs, s, g)
        if side is not None:
            raise _enclosed_error(None, discs, s, g, side)
    near_keys = near[:, 0] * n + near[:, 1]
    extra: list[_Segs] = []
    for I, J in _far_pair_blocks(n, near_keys):
        if math.isfinite(bound):
            dij = np.maximum(np.hypot(*(c[J] - c[I]).T) - r[I] - r[J], 0.0)
            lb = dij + np.minimum(ds[I] + dg[J], ds[J] + dg[I])
            ok = lb <= bound
            I, J = I[ok], J[ok]
        if I.size == 0:
            continue
        bt = _bitangents(I, J, discs)
        if math.isfinite(bound) and len(bt):
            L = np.hypot(*(bt.p1 - bt.p0).T)
            sa, ga = np.hypot(*(bt.p0 - s).T), np.hypot(*(bt.p0 - g).T)
            sb, gb = np.hypot(*(bt.p1 - s).T), np.hypot(*(bt.p1 - g).T)
            bt = bt.select(L + np.minimum(sa + gb, sb + ga) <= bound)
        n_checked += len(bt)
        extra.append(checked(bt))
    added = _Segs.concat(extra)
    if len(added):
        graph = _build_graph(_Segs.concat([valid, added]), discs, s, g, blocking)
        U, seq = _solve(graph)
    if not math.isfinite(U):
        raise _enclosed_error(graph, discs, s, g)
    pieces = _pieces(graph, seq, discs)
    return DiscPath(
        waypoints=densify(pieces, spacing_m),
        length_m=_pieces_length(pieces),
        pieces=tuple(pieces),
        nodes=graph.n_nodes,
        edges=int(graph.u.shape[0]),
        segments_checked=n_checked,
    )
