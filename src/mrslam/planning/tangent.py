"""Shortest collision-free paths among discs on the tangent visibility graph ("tangent" planner).

Each landmark is a disc of radius ``width / 2 + robot radius + k_sigma * sigma_max`` (see
:func:`~mrslam.planning.discs.landmark_discs`); the robot centre must stay out of every open disc.

Graph (undirected, exact lengths):

- nodes: start, goal and tangent points on the disc boundaries;
- segment edges: the straight start-goal segment, the two tangents from start and from goal to
  every disc, and the four bitangents of a disc pair (outer ones when neither disc contains the
  other, inner ones when the discs are disjoint); a segment is an edge only if it enters no open
  disc (exact point-segment distances, vectorised, with KD-tree pruning). A tangent point inside
  another disc therefore never becomes a node;
- arc edges: along each disc between angularly consecutive nodes, length ``r * sweep``. Circle
  ``i`` meets an open disc ``j`` crossing it in one angular interval centred on the direction
  ``c_j - c_i``; as both ends of an arc are free points, the arc meets that interval only if it
  contains the interval's centre, so an arc is valid iff it contains no such centre direction.

A shortest path among discs consists of tangent segments and boundary arcs between tangent
points (it is taut: it bends only around convex boundary parts, never at the crossing of two
circles, where free space has a reflex corner); every such path is a path in this graph, so the
graph's shortest path (scipy ``csgraph.dijkstra``) is the exact shortest path.

Search that keeps the result exact and grows with what a short path can touch, not with the
number of disc pairs (every edge ``(u, v)`` of a start-goal path of length ``L`` satisfies
``|s - u| + |u - v| + |v - g| <= L``, straight lines being lower bounds on the path before and
after it):

1. Candidates are handed out in order of that lower bound. With a bound ``B`` (first the straight
   distance plus a quarter of the largest radius), only discs with ``gap(s, i) + gap(i, g) <= B``
   can carry an edge, only their pairs with ``gap(i, j) + min(gap(s, i) + gap(j, g), ...) <= B``
   get bitangents built (in the first round whose ``B`` covers the pair and both its discs), and
   only tangents whose own bound is ``<= B`` are collision-checked. Built ones above ``B`` wait
   for a later round.
2. The graph of the checked (valid) edges has a shortest path of length ``L``. If ``L <= B``, the
   optimal path (length ``L* <= L <= B``) has every edge among the candidates, so ``L = L*``: done.
   Otherwise ``B`` grows (its excess over the straight distance triples, capped at ``L``, after
   which the next round ends) and only the new candidates are checked.
3. Visibility pruning in the checks (:func:`~mrslam.planning.discs.segments_blocked`): a segment
   is visited piece by piece from its start and dropped at its first blocked piece, so the long
   candidates that cross a landmark field cost a few pieces each.
4. If a round finds no path, a grid certificate (:func:`separated_by_grid`) may prove start and
   goal separated at once; otherwise ``B`` grows until every candidate is in, and no path then
   proves them separated. Either way the enclosed side is reported.

The planner before this search (a nearest-neighbour first phase, then every disc pair under the
first phase's length) is kept in ``tests/property/tangent_reference.py``; the tests check both
give the same paths.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy.ndimage import label
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from mrslam.arrays import FloatArray, IntArray
from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning.base import (
    Guidance,
    Obstacles,
    Path,
    UnreachableGoalError,
    UnreachableKind,
    as_goal,
    as_start,
    map_clearance,
    max_deviation,
    polyline_length,
)
from mrslam.planning.discs import TOL_M, Discs, landmark_discs, max_std_m, segments_blocked
from mrslam.planning.drive import DriveConfig, drive_along

if TYPE_CHECKING:
    from mrslam.planning.margins import RelativeEstimates


TWO_PI = 2.0 * math.pi
#: added to every edge weight so that zero-length arcs stay edges of the sparse graph
_EPS_W = 1e-12
#: relative slack of the bound (keeps edges whose bound equals it up to rounding)
_BOUND_SLACK = 1e-9
#: pairs per block when enumerating disc pairs
_PAIRS_PER_BLOCK = 1_000_000
#: the first bound is the straight distance plus this many largest disc radii
_INITIAL_EXCESS_RADII = 0.25
#: the bound's excess over the straight distance grows by this factor per round
_EXCESS_GROWTH = 3.0
_START, _GOAL = -1, -2


class TangentConfig(BaseModel):
    """Configuration of the tangent-graph planner.

    Attributes:
        k_sigma: inflate each disc by this many standard deviations (sqrt of the largest
            eigenvalue of the landmark covariance).
        robot_radius_m: robot radius [m]; ``None`` takes ``drive.vehicle.radius_m``.
        waypoint_spacing_m: spacing of the densified plan [m].
        drive: how the plan is driven.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    k_sigma: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 3.0
    robot_radius_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] | None = None
    waypoint_spacing_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 0.25
    drive: DriveConfig = DriveConfig()

    @property
    def robot_radius(self) -> float:
        r = self.robot_radius_m
        return self.drive.vehicle.radius_m if r is None else r


@dataclass(frozen=True, eq=False)
class DiscPath:
    """A shortest path among discs.

    Attributes:
        waypoints: ``(K, 2)`` the path densified at the requested spacing [m], start first, goal
            last; points on arcs lie exactly on the disc boundaries.
        length_m: exact length [m] (segments plus arcs).
        pieces: the path as ``("segment", (x0, y0, x1, y1))`` and
            ``("arc", (cx, cy, r, start_angle_rad, signed_sweep_rad))`` pieces.
        nodes: nodes of the final graph.
        edges: edges of the final graph.
        segments_checked: segments collision-checked over all rounds.
    """

    waypoints: FloatArray
    length_m: float
    pieces: tuple[tuple[str, tuple[float, ...]], ...]
    nodes: int
    edges: int
    segments_checked: int


@dataclass(frozen=True, eq=False)
class _Segs:
    """Candidate segments: ends ``p0 (M, 2)`` on disc ``da`` at angle ``aa`` and ``p1`` on ``db``
    at ``ab``; a disc index of ``-1`` / ``-2`` marks the start / goal point."""

    p0: FloatArray
    p1: FloatArray
    da: IntArray
    db: IntArray
    aa: FloatArray
    ab: FloatArray

    def __len__(self) -> int:
        return int(self.da.shape[0])

    def select(self, mask: NDArray[np.bool_]) -> _Segs:
        return _Segs(self.p0[mask], self.p1[mask], self.da[mask], self.db[mask], self.aa[mask],
                     self.ab[mask])

    @staticmethod
    def concat(parts: list[_Segs]) -> _Segs:
        parts = [p for p in parts if len(p)] or parts[:1]
        if not parts:
            z2, zi, zf = np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0)
            return _Segs(z2, z2, zi, zi, zf, zf)
        return _Segs(*(np.concatenate([getattr(p, f) for p in parts])
                       for f in ("p0", "p1", "da", "db", "aa", "ab")))


def _unit(a: FloatArray) -> FloatArray:
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def _point_tangents(p: FloatArray, tag: int, discs: Discs) -> _Segs:
    """The two tangents from point ``p`` to every disc not containing it."""
    c, r = discs.centres, discs.radii
    v = p[None, :] - c
    d = np.hypot(v[:, 0], v[:, 1])
    ok = d > r
    idx = np.flatnonzero(ok)
    base = np.arctan2(v[idx, 1], v[idx, 0])
    alpha = np.arccos(np.clip(r[idx] / d[idx], -1.0, 1.0))
    ang = np.concatenate([base + alpha, base - alpha]) % TWO_PI
    dj = np.concatenate([idx, idx]).astype(np.int64)
    q = c[dj] + r[dj, None] * _unit(ang)
    m = dj.shape[0]
    return _Segs(np.repeat(p[None, :], m, axis=0), q, np.full(m, tag, np.int64), dj,
                 np.full(m, np.nan), ang)


def _bitangents(I: IntArray, J: IntArray, discs: Discs) -> _Segs:
    """Outer and inner bitangents of the disc pairs ``(I[k], J[k])`` (the ones that exist)."""
    c, r = discs.centres, discs.radii
    ci, cj, ri, rj = c[I], c[J], r[I], r[J]
    dv = cj - ci
    d = np.hypot(dv[:, 0], dv[:, 1])
    theta = np.arctan2(dv[:, 1], dv[:, 0])
    parts: list[_Segs] = []
    # outer: same normal u(phi) on both discs, d cos(phi - theta) = ri - rj
    o = d > np.abs(ri - rj) + TOL_M
    if np.any(o):
        a = np.arccos(np.clip((ri[o] - rj[o]) / d[o], -1.0, 1.0))
        for sgn in (1.0, -1.0):
            phi = (theta[o] + sgn * a) % TWO_PI
            u = _unit(phi)
            parts.append(_Segs(ci[o] + ri[o, None] * u, cj[o] + rj[o, None] * u, I[o], J[o], phi,
                               phi))
    # inner: opposite normals, d cos(phi - theta) = ri + rj
    n = d > ri + rj + TOL_M
    if np.any(n):
        a = np.arccos(np.clip((ri[n] + rj[n]) / d[n], -1.0, 1.0))
        for sgn in (1.0, -1.0):
            phi = (theta[n] + sgn * a) % TWO_PI
            u = _unit(phi)
            parts.append(_Segs(ci[n] + ri[n, None] * u, cj[n] - rj[n, None] * u, I[n], J[n], phi,
                               (phi + math.pi) % TWO_PI))
    return _Segs.concat(parts)


def _blocking_keys(discs: Discs, tree: cKDTree) -> FloatArray:
    """Sorted keys ``8 * i + beta`` of the directions ``beta`` in ``[0, 2 pi)`` from disc ``i``
    to each disc ``j`` whose circle crosses circle ``i`` (centres of the blocked intervals)."""
    if len(discs) < 2:
        return np.zeros(0)
    pairs = tree.query_pairs(2.0 * discs.max_radius_m, output_type="ndarray")
    if pairs.shape[0] == 0:
        return np.zeros(0)
    i, j = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
    c, r = discs.centres, discs.radii
    dv = c[j] - c[i]
    d = np.hypot(dv[:, 0], dv[:, 1])
    cross = (d < r[i] + r[j] - TOL_M) & (d > np.abs(r[i] - r[j]) + TOL_M)
    i, j, dv = i[cross], j[cross], dv[cross]
    beta = np.arctan2(dv[:, 1], dv[:, 0]) % TWO_PI
    keys = np.concatenate([8.0 * i + beta, 8.0 * j + (beta + math.pi) % TWO_PI])
    return np.sort(keys)


@dataclass(frozen=True, eq=False)
class _Graph:
    n_nodes: int
    node_xy: FloatArray
    node_disc: IntArray
    node_ang: FloatArray
    u: IntArray
    v: IntArray
    w: FloatArray
    arc: NDArray[np.bool_]
    arc_sweep: FloatArray  # ccw sweep from node u to node v for arcs
    keys: IntArray  # sorted min * n + max edge keys
    csr: csr_matrix


def _build_graph(segs: _Segs, discs: Discs, start: FloatArray, goal: FloatArray,
                 blocking: FloatArray) -> _Graph:
    """Nodes, segment edges and arc edges from valid segments (see the module docstring)."""
    m = len(segs)
    ma, mb = segs.da >= 0, segs.db >= 0
    na, nb = int(ma.sum()), int(mb.sum())
    node_a = np.where(segs.da == _START, 0, 1).astype(np.int64)
    node_b = np.where(segs.db == _START, 0, 1).astype(np.int64)
    node_a[ma] = 2 + np.arange(na)
    node_b[mb] = 2 + na + np.arange(nb)
    n_nodes = 2 + na + nb
    node_xy = np.concatenate([start[None], goal[None], segs.p0[ma], segs.p1[mb]])
    node_disc = np.concatenate([[_START, _GOAL], segs.da[ma], segs.db[mb]]).astype(np.int64)
    node_ang = np.concatenate([[np.nan, np.nan], segs.aa[ma], segs.ab[mb]])
    seg_w = np.hypot(*(segs.p1 - segs.p0).T)

    # arcs between angularly consecutive nodes of each disc
    on = np.flatnonzero(node_disc >= 0)
    order = on[np.lexsort((node_ang[on], node_disc[on]))]
    dsk, ask = node_disc[order], node_ang[order]
    k = order.shape[0]
    if k:
        first = np.r_[True, dsk[1:] != dsk[:-1]]
        grp_start = np.maximum.accumulate(np.where(first, np.arange(k), 0))
        last = np.r_[dsk[1:] != dsk[:-1], True]
        nxt = np.where(last, grp_start, np.arange(k) + 1)
        sweep = ask[nxt] - ask + np.where(last, TWO_PI, 0.0)
        keep = nxt != np.arange(k)
        au, av, sweep, adisc, a0 = order[keep], order[nxt[keep]], sweep[keep], dsk[keep], ask[keep]
        if blocking.size:
            base = 8.0 * adisc
            end = a0 + sweep
            lo = np.searchsorted(blocking, base + a0, side="right")
            hi = np.searchsorted(blocking, base + np.minimum(end, TWO_PI), side="left")
            cnt = hi - lo
            wrap = end > TWO_PI
            lo2 = np.searchsorted(blocking, base, side="left")
            hi2 = np.searchsorted(blocking, base + np.maximum(end - TWO_PI, 0.0), side="left")
            cnt = cnt + np.where(wrap, hi2 - lo2, 0)
            free = cnt == 0
            au, av, sweep, adisc = au[free], av[free], sweep[free], adisc[free]
        arc_w = discs.radii[adisc] * sweep
    else:
        au = av = adisc = np.zeros(0, np.int64)
        sweep = arc_w = np.zeros(0)

    u = np.concatenate([node_a, au]).astype(np.int64)
    v = np.concatenate([node_b, av]).astype(np.int64)
    w = np.concatenate([seg_w, arc_w]) + _EPS_W
    is_arc = np.r_[np.zeros(m, bool), np.ones(au.shape[0], bool)]
    arc_sweep = np.r_[np.zeros(m), sweep]
    lo_n, hi_n = np.minimum(u, v), np.maximum(u, v)
    key = lo_n * n_nodes + hi_n
    srt = np.lexsort((w, key))
    uniq = np.r_[True, key[srt][1:] != key[srt][:-1]]
    sel = srt[uniq]
    u, v, w, is_arc, arc_sweep, key = u[sel], v[sel], w[sel], is_arc[sel], arc_sweep[sel], key[sel]
    csr = csr_matrix((w, (u, v)), shape=(n_nodes, n_nodes))
    return _Graph(n_nodes, node_xy, node_disc, node_ang, u, v, w, is_arc, arc_sweep, key, csr)


def _solve(g: _Graph) -> tuple[float, IntArray]:
    """Length and node sequence (start to goal) of the graph's shortest path."""
    dist, pred = dijkstra(g.csr, directed=False, indices=0, return_predecessors=True)
    if not np.isfinite(dist[1]):
        return math.inf, np.zeros(0, np.int64)
    seq = [1]
    while seq[-1] != 0:
        seq.append(int(pred[seq[-1]]))
    return float(dist[1]), np.asarray(seq[::-1], dtype=np.int64)


def _pieces(g: _Graph, seq: IntArray, discs: Discs) -> list[tuple[str, tuple[float, ...]]]:
    out: list[tuple[str, tuple[float, ...]]] = []
    a, b = seq[:-1], seq[1:]
    keys = np.minimum(a, b) * g.n_nodes + np.maximum(a, b)
    e = np.searchsorted(g.keys, keys)
    for ai, bi, ei in zip(a, b, e, strict=True):
        if g.arc[ei]:
            disc = int(g.node_disc[ai])
            cx, cy = discs.centres[disc]
            r = float(discs.radii[disc])
            sweep = float(g.arc_sweep[ei])
            sweep = sweep if int(g.u[ei]) == int(ai) else -sweep
            prev = out[-1][1] if out and out[-1][0] == "arc" else None
            if prev is not None and prev[:3] == (float(cx), float(cy), r) and (
                    prev[4] * sweep > 0.0):
                # the same turn around the same disc through an intermediate node: one arc
                out[-1] = ("arc", (*prev[:4], prev[4] + sweep))
            else:
                out.append(("arc", (float(cx), float(cy), r, float(g.node_ang[ai]), sweep)))
        else:
            x0, y0 = g.node_xy[ai]
            x1, y1 = g.node_xy[bi]
            out.append(("segment", (float(x0), float(y0), float(x1), float(y1))))
    return out


def densify(pieces: list[tuple[str, tuple[float, ...]]], spacing_m: float) -> FloatArray:
    """Sample path pieces at most ``spacing_m`` apart, ``-> (K, 2)``; arc samples lie on the
    circle, piece end points are kept exactly."""
    chunks: list[FloatArray] = []
    for kind, p in pieces:
        if kind == "segment":
            x0, y0, x1, y1 = p
            n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / spacing_m))
            t = np.linspace(0.0, 1.0, n + 1)
            chunks.append(np.stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)], axis=1))
        else:
            cx, cy, r, a0, sw = p
            n = max(1, math.ceil(abs(sw) * r / spacing_m))
            a = a0 + np.linspace(0.0, sw, n + 1)
            chunks.append(np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1))
    pts = np.concatenate(chunks)
    keep = np.r_[True, np.hypot(*np.diff(pts, axis=0).T) > 1e-12]
    return pts[keep]


def _pieces_length(pieces: list[tuple[str, tuple[float, ...]]]) -> float:
    total = 0.0
    for kind, p in pieces:
        if kind == "segment":
            total += math.hypot(p[2] - p[0], p[3] - p[1])
        else:
            total += abs(p[4]) * p[2]
    return total


def _pairs_among(idx: IntArray) -> Iterator[tuple[IntArray, IntArray]]:
    """All pairs ``(idx[a], idx[b])``, ``a < b``, in blocks of about ``_PAIRS_PER_BLOCK``."""
    m = idx.shape[0]
    rows = max(1, _PAIRS_PER_BLOCK // max(m, 1))
    cols = np.arange(m, dtype=np.int64)
    for r0 in range(0, m - 1, rows):
        r1 = min(m - 1, r0 + rows)
        a = np.arange(r0, r1, dtype=np.int64)[:, None]
        mask = cols[None, :] > a
        yield (idx[np.broadcast_to(a, mask.shape)[mask]],
               idx[np.broadcast_to(cols[None, :], mask.shape)[mask]])


def _edge_bounds(segs: _Segs, s: FloatArray, g: FloatArray) -> FloatArray:
    """Lower bound on the length of a start-goal path using each segment (either direction):
    ``min(|s p0| + |p1 g|, |s p1| + |p0 g|) + |p0 p1|``."""
    L = np.hypot(*(segs.p1 - segs.p0).T)
    sa, ga = np.hypot(*(segs.p0 - s).T), np.hypot(*(segs.p0 - g).T)
    sb, gb = np.hypot(*(segs.p1 - s).T), np.hypot(*(segs.p1 - g).T)
    return np.asarray(L + np.minimum(sa + gb, sb + ga), dtype=float)


class _Candidates:
    """Candidate segments handed out in order of their lower bound (see the module docstring).

    ``take(B)`` yields every tangent (from start, from goal, and between discs) whose bound is
    in ``(B_prev, B]``, ``B_prev`` the bound of the previous call. Bitangents are only built for
    disc pairs whose pair bound reaches ``B``, among the discs a path of length ``B`` can touch;
    built ones still above ``B`` wait in a pool.
    """

    def __init__(self, discs: Discs, s: FloatArray, g: FloatArray) -> None:
        self.discs, self.s, self.g = discs, s, g
        c, r = discs.centres, discs.radii
        self.ds = np.maximum(np.hypot(*(c - s).T) - r, 0.0)
        self.dg = np.maximum(np.hypot(*(c - g).T) - r, 0.0)
        self.disc_lb = self.ds + self.dg
        pt = _Segs.concat([_point_tangents(s, _START, discs), _point_tangents(g, _GOAL, discs)])
        self.pool, self.pool_lb = pt, _edge_bounds(pt, s, g)
        self.prev = -math.inf

    def take(self, B: float) -> Iterator[_Segs]:
        """The candidates with bound in ``(B_prev, B]``, in blocks (so that the last round, with
        every pair, never holds all bitangents at once)."""
        now = self.pool_lb <= B
        yield self.pool.select(now)
        self.pool, self.pool_lb = self.pool.select(~now), self.pool_lb[~now]
        c, r, ds, dg = self.discs.centres, self.discs.radii, self.ds, self.dg
        idx = np.flatnonzero(self.disc_lb <= B).astype(np.int64)
        for I, J in _pairs_among(idx):
            gap = np.maximum(np.hypot(*(c[J] - c[I]).T) - r[I] - r[J], 0.0)
            # a pair is due in the first round whose bound covers both discs and the pair
            lb = np.maximum(gap + np.minimum(ds[I] + dg[J], ds[J] + dg[I]),
                            np.maximum(self.disc_lb[I], self.disc_lb[J]))
            ok = (lb <= B) & (lb > self.prev)
            if not np.any(ok):
                continue
            bt = _bitangents(I[ok], J[ok], self.discs)
            blb = _edge_bounds(bt, self.s, self.g)
            now = blb <= B
            yield bt.select(now)
            if not np.all(now):
                self.pool = _Segs.concat([self.pool, bt.select(~now)])
                self.pool_lb = np.concatenate([self.pool_lb, blb[~now]])
        self.prev = B


def _fmt(p: FloatArray | tuple[float, float]) -> str:
    return f"({float(p[0]):.3g}, {float(p[1]):.3g})"


def _check_inside(discs: Discs, p: FloatArray, what: str) -> None:
    if not len(discs):
        return
    gap = np.hypot(*(discs.centres - p).T) - discs.radii
    inside = np.flatnonzero(gap < -TOL_M)
    if inside.size:
        j = int(inside[np.argmin(gap[inside])])
        lid = int(discs.ids[j])
        kind: UnreachableKind = "start_inside" if what == "start" else "goal_inside"
        raise UnreachableGoalError(
            f"{what} {_fmt(p)} lies inside the inflated disc of landmark id {lid} "
            f"(centre {_fmt(discs.centres[j])}, radius {discs.radii[j]:.3g} m)",
            kind=kind,
            landmark_ids=tuple(int(discs.ids[i]) for i in inside),
        )


def _first_hits(p: FloatArray, discs: Discs, n_rays: int = 360) -> IntArray:
    """Indices of the discs first hit by ``n_rays`` rays from ``p`` (outside every disc)."""
    a = np.linspace(0.0, TWO_PI, n_rays, endpoint=False)
    u = _unit(a)  # (R, 2)
    f = discs.centres - p  # (N, 2)
    tc = u @ f.T  # (R, N)
    d2 = np.einsum("ij,ij->i", f, f)[None, :] - tc**2
    r2 = (discs.radii**2)[None, :]
    hit = (d2 < r2) & (tc > 0.0)
    t = np.where(hit, tc - np.sqrt(np.maximum(r2 - d2, 0.0)), np.inf)
    first = np.argmin(t, axis=1)
    return np.unique(first[np.isfinite(t[np.arange(n_rays), first])]).astype(np.int64)


def separated_by_grid(discs: Discs, start: FloatArray, goal: FloatArray,
                      max_cells: int = 4_000_000) -> str | None:
    """A cheap, one-sided certificate that start and goal lie in different parts of free space.

    On a grid, a cell is blocked only when the closed cell lies inside one open disc, so a free
    point never lies in a blocked cell and a free path only crosses unblocked cells (moving
    between 8-neighbours). If the cells of start and goal are not 8-connected through unblocked
    cells, no free path exists. (Thin overlaps can leak through the grid, so ``None`` proves
    nothing.) Returns ``"goal"`` or ``"start"`` (the side not connected to the grid border,
    i.e. the enclosed one), or ``None``.
    """
    c, r = discs.centres, discs.radii
    lo = np.minimum(np.min(c - r[:, None], axis=0), np.minimum(start, goal))
    hi = np.maximum(np.max(c + r[:, None], axis=0), np.maximum(start, goal))
    pos_r = r[r > 0.0]
    h = 0.25 * float(pos_r.min()) if pos_r.size else 1.0
    h = max(h, math.sqrt(float(np.prod(hi - lo + 1.0)) / max_cells), 1e-3)
    lo = lo - 2.0 * h
    nx_, ny_ = (np.ceil((hi - lo) / h).astype(np.int64) + 2)
    blocked = np.zeros((int(nx_), int(ny_)), dtype=bool)
    for (cx, cy), rr in zip(c, r, strict=True):
        i0, i1 = int((cx - rr - lo[0]) // h), int((cx + rr - lo[0]) // h) + 1
        j0, j1 = int((cy - rr - lo[1]) // h), int((cy + rr - lo[1]) // h) + 1
        if i1 <= i0 or j1 <= j0:
            continue
        xl = lo[0] + h * np.arange(i0, i1)
        yl = lo[1] + h * np.arange(j0, j1)
        dx = np.maximum(np.abs(xl - cx), np.abs(xl + h - cx))
        dy = np.maximum(np.abs(yl - cy), np.abs(yl + h - cy))
        blocked[i0:i1, j0:j1] |= dx[:, None] ** 2 + dy[None, :] ** 2 < rr * rr
    labels, _ = label(~blocked, structure=np.ones((3, 3), dtype=int))
    ls = labels[tuple(((start - lo) // h).astype(np.int64))]
    lg = labels[tuple(((goal - lo) // h).astype(np.int64))]
    if ls == lg or ls == 0 or lg == 0:
        return None
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    return "start" if (ls not in border and lg in border) else "goal"


def _enclosed_error(g: _Graph | None, discs: Discs, start: FloatArray, goal: FloatArray,
                    which: str | None = None) -> UnreachableGoalError:
    """The error for separated start and goal. Without ``which``, the side whose free-space
    component in graph ``g`` is smaller (fewer nodes) is reported as enclosed. The discs named
    are those of its graph component and those first hit by rays from the point."""
    ring = np.zeros(0, np.int64)
    if g is not None:
        _, labels = connected_components(g.csr, directed=False)
        if which is None:
            size = [int(np.sum(labels == labels[node])) for node in (0, 1)]
            which = "goal" if size[1] <= size[0] else "start"
        node = 1 if which == "goal" else 0
        ring = g.node_disc[(labels == labels[node]) & (g.node_disc >= 0)]
    which = which or "goal"
    p = goal if which == "goal" else start
    ring = np.union1d(ring, _first_hits(p, discs))
    ids = tuple(int(discs.ids[i]) for i in ring)
    shown = ", ".join(str(i) for i in ids[:20]) + (", ..." if len(ids) > 20 else "")
    return UnreachableGoalError(
        f"{which} {_fmt(p)} is enclosed by the inflated discs of landmark ids [{shown}]: "
        f"no collision-free path from start {_fmt(start)} to goal {_fmt(goal)}",
        kind="enclosed",
        landmark_ids=ids,
    )


def shortest_path_among_discs(
    discs: Discs,
    start_xy: ArrayLike,
    goal_xy: ArrayLike,
    spacing_m: float = 0.25,
) -> DiscPath:
    """Exact shortest path for a point robot among open discs (see the module docstring).

    Args:
        discs: obstacles (already inflated).
        start_xy, goal_xy: ``(2,)`` points [m].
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
    blocking = _blocking_keys(discs, discs.tree())
    c, r = discs.centres, discs.radii
    D = float(np.hypot(*(g - s)))
    lo = np.minimum(np.min(c - r[:, None], axis=0), np.minimum(s, g))
    hi = np.maximum(np.max(c + r[:, None], axis=0), np.maximum(s, g))
    B_all = 3.0 * float(np.hypot(*(hi - lo)))  # no candidate's bound exceeds this
    B = D + _INITIAL_EXCESS_RADII * discs.max_radius_m
    cand = _Candidates(discs, s, g)
    parts: list[_Segs] = []
    graph: _Graph | None = None
    n_checked = 1  # the direct segment
    certified = False
    while True:
        last = B >= B_all
        bound = math.inf if last else B * (1.0 + _BOUND_SLACK) + _BOUND_SLACK
        for new in cand.take(bound):
            n_checked += len(new)
            parts.append(new.select(~segments_blocked(new.p0, new.p1, discs, new.da, new.db)))
        valid = _Segs.concat(parts)
        L, seq = math.inf, np.zeros(0, np.int64)
        if len(valid):
            graph = _build_graph(valid, discs, s, g, blocking)
            L, seq = _solve(graph)
        if last or L <= bound:
            break
        if not math.isfinite(L) and not certified:
            certified = True
            side = separated_by_grid(discs, s, g)
            if side is not None:
                raise _enclosed_error(None, discs, s, g, side)
        B = D + _EXCESS_GROWTH * (B - D)
        if math.isfinite(L):
            B = min(B, L)
    if graph is None or not math.isfinite(L):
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


class TangentPlanner:
    """Shortest and safe: the exact shortest path among inflated landmark discs, then driven.

    ``plan`` raises :class:`~mrslam.planning.base.UnreachableGoalError` when no path exists among
    the inflated discs, and returns ``reached=False`` when the vehicle fails to follow the plan to
    the goal within its step budget.
    """

    name = "tangent"
    #: closed loop: pure pursuit on the plan; fixed margins (no relative estimates)
    guidance: Guidance = "pursuit"
    relative_margins = False

    def __init__(self, config: TangentConfig | None = None) -> None:
        self.config = config or TangentConfig()

    def configured(self, drive: DriveConfig, *, k_sigma: float,
                   collision_probability: float) -> TangentPlanner:
        """This planner driving with ``drive``, its discs inflated by ``k_sigma``
        (``collision_probability`` is not used)."""
        return TangentPlanner(TangentConfig(**{**dict(self.config), "drive": drive,
                                               "k_sigma": k_sigma}))

    def discs(self, map: LandmarkMap, robot_cov_xy: ArrayLike | None = None,
              relative: RelativeEstimates | None = None) -> Discs:
        """The inflated discs this planner avoids (fixed margins: the robot's covariance and
        relative estimates are not used)."""
        return landmark_discs(map, self.config.robot_radius, self.config.k_sigma)

    def obstacles(self, map: LandmarkMap, robot_cov_xy: ArrayLike | None = None,
                  relative: RelativeEstimates | None = None) -> Obstacles:
        """The inflated discs (:meth:`discs`), and the bodies grown by the robot only (``bare``:
        a goal outside them but inside an inflated disc may be replaced by its nearest safe
        point in the closed loop)."""
        return Obstacles(self.discs(map), bare=landmark_discs(map, self.config.robot_radius, 0.0))

    def plan_route(self, obstacles: Obstacles, start: tuple[float, float, float],
                   goal: ArrayLike) -> tuple[FloatArray, float]:
        """The shortest path among the obstacles' discs: ``(waypoints, length [m])``."""
        dp = shortest_path_among_discs(obstacles.discs, start[:2], goal,
                                       self.config.waypoint_spacing_m)
        return dp.waypoints, dp.length_m

    def safety_radii(self, widths: FloatArray, covs: FloatArray) -> FloatArray:
        """The inflated discs' radii (:func:`~mrslam.planning.discs.landmark_discs`) for
        landmarks of ``widths`` ``(N,)`` with position covariances ``covs`` ``(N, 2, 2)``."""
        cfg = self.config
        return 0.5 * np.maximum(widths, 0.0) + cfg.robot_radius + cfg.k_sigma * max_std_m(covs)

    def plan_geometry(self, map: LandmarkMap, start_xy: ArrayLike, goal_xy: ArrayLike
                      ) -> DiscPath:
        """The geometric plan only (no driving)."""
        return shortest_path_among_discs(self.discs(map), start_xy, goal_xy,
                                         self.config.waypoint_spacing_m)

    def plan(self, map: LandmarkMap, start: tuple[float, float, float],
             goal: tuple[float, float]) -> Path:
        """Plan among the inflated discs and drive the plan (see :class:`Path`)."""
        st, gl = as_start(start), as_goal(goal)
        t0 = time.perf_counter()
        geo = self.plan_geometry(map, st[:2], gl)
        t_plan = time.perf_counter() - t0
        drive = drive_along(geo.waypoints, st, self.config.drive, geo.length_m)
        reason = (
            f"{drive.reason}; plan {geo.length_m:.2f} m over a graph of {geo.nodes} nodes and "
            f"{geo.edges} edges"
        )
        return Path(
            waypoints=geo.waypoints,
            driven=drive.driven,
            length_m=polyline_length(drive.driven),
            planned_length_m=geo.length_m,
            clearance_m=map_clearance(drive.driven, map, self.config.robot_radius),
            reached=drive.reached,
            planning_time_s=t_plan,
            max_deviation_m=max_deviation(drive.driven, geo.waypoints),
            planner=self.name,
            reason=reason,
        )


def truth_map(true_positions: ArrayLike, true_widths: ArrayLike) -> LandmarkMap:
    """A :class:`LandmarkMap` of the true landmarks (ids ``0..N-1``, negligible covariance)."""
    pos = np.asarray(true_positions, dtype=float).reshape(-1, 2)
    w = np.asarray(true_widths, dtype=float).reshape(-1)
    if w.shape[0] != pos.shape[0]:
        raise InputError(f"truth_map: {pos.shape[0]} positions but {w.shape[0]} widths")
    n = pos.shape[0]
    return LandmarkMap(
        ids=np.arange(n, dtype=np.int64),
        means=pos,
        covs=np.broadcast_to(np.eye(2) * 1e-12, (n, 2, 2)).copy(),
        signatures=np.stack([w, np.zeros(n)], axis=1),
        counts=np.ones(n, np.int64),
    )


def true_shortest_path(
    true_positions: ArrayLike,
    true_widths: ArrayLike,
    robot_radius: float,
    start: tuple[float, float, float],
    goal: tuple[float, float],
    config: TangentConfig | None = None,
) -> Path:
    """Shortest collision-free path in the true world, driven with the vehicle model.

    The tangent planner with ``k_sigma = 0`` and ``robot_radius_m = robot_radius`` on the map of
    the true landmarks (discs of radius ``width / 2 + robot_radius``). ``planned_length_m`` is the
    exact true shortest length.

    Raises:
        UnreachableGoalError: as :meth:`TangentPlanner.plan`.
    """
    cfg = (config or TangentConfig()).model_copy(
        update={"k_sigma": 0.0, "robot_radius_m": float(robot_radius)}
    )
    return TangentPlanner(cfg).plan(truth_map(true_positions, true_widths), start, goal)
