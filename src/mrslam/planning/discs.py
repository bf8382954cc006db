"""Landmarks as discs, and vectorised distance and collision checks against them.

Every check here is exact (up to a numerical tolerance ``tol_m``); spatial pruning with
:class:`scipy.spatial.cKDTree` only skips pairs that provably cannot interact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from mrslam.arrays import BoolArray, FloatArray, IntArray
from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap

#: numerical tolerance [m]: a point closer than ``r - TOL_M`` to a centre is inside the disc
TOL_M = 1e-9
#: above this many segment x disc pairs the checks switch from dense arrays to KD-tree pruning
_DENSE_PAIRS = 2_000_000
#: at most this many segment pieces are processed at once by the KD-tree path
_PIECES_PER_CHUNK = 400_000


@dataclass(frozen=True, eq=False)
class Discs:
    """Circular obstacles.

    Attributes:
        centres: ``(N, 2)`` disc centres [m].
        radii: ``(N,)`` disc radii [m], non-negative.
        ids: ``(N,)`` int64 landmark ids, used in messages.
    """

    centres: FloatArray
    radii: FloatArray
    ids: IntArray

    def __post_init__(self) -> None:
        c = np.asarray(self.centres, dtype=float).reshape(-1, 2)
        r = np.asarray(self.radii, dtype=float).reshape(-1)
        i = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        if not (c.shape[0] == r.shape[0] == i.shape[0]):
            raise InputError(
                f"Discs: centres {c.shape}, radii {r.shape} and ids {i.shape} disagree in length"
            )
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))):
            raise InputError("Discs: centres and radii must be finite")
        if np.any(r < 0.0):
            raise InputError("Discs: radii must be non-negative")
        for name, arr in (("centres", c), ("radii", r), ("ids", i)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.radii.shape[0])

    @property
    def max_radius_m(self) -> float:
        return float(self.radii.max()) if len(self) else 0.0

    def tree(self) -> cKDTree:
        """A KD-tree over the centres."""
        return cKDTree(self.centres)


def max_std_m(covs: ArrayLike) -> FloatArray:
    """Square root of the largest eigenvalue of each 2x2 covariance, ``(N, 2, 2) -> (N,)`` [m]."""
    C = np.asarray(covs, dtype=float).reshape(-1, 2, 2)
    a, b, d = C[:, 0, 0], 0.5 * (C[:, 0, 1] + C[:, 1, 0]), C[:, 1, 1]
    lam = 0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + b**2)
    return np.sqrt(np.maximum(lam, 0.0))


def landmark_discs(landmarks: LandmarkMap, robot_radius_m: float, k_sigma: float) -> Discs:
    """Inflated landmark discs of a map.

    radius = width / 2 (signature column 0, clipped at 0) + ``robot_radius_m``
    + ``k_sigma`` * sqrt(largest eigenvalue of the landmark's position covariance).
    With ``k_sigma = 0`` these are the landmark bodies grown by the robot, the discs a robot
    centre must stay out of.
    """
    if robot_radius_m < 0.0 or not math.isfinite(robot_radius_m):
        raise InputError(f"robot_radius_m must be finite and >= 0, got {robot_radius_m}")
    if k_sigma < 0.0 or not math.isfinite(k_sigma):
        raise InputError(f"k_sigma must be finite and >= 0, got {k_sigma}")
    widths = np.maximum(landmarks.signatures[:, 0], 0.0)
    radii = 0.5 * widths + robot_radius_m
    if k_sigma > 0.0 and len(landmarks):
        radii = radii + k_sigma * max_std_m(landmarks.covs)
    return Discs(centres=landmarks.means.copy(), radii=radii, ids=landmarks.ids.copy())


def point_segment_distance(points: FloatArray, p0: FloatArray, p1: FloatArray) -> FloatArray:
    """Distance [m] from points to segments, broadcasting ``(..., 2)`` arrays."""
    d = p1 - p0
    L2 = np.einsum("...i,...i->...", d, d)
    w = points - p0
    t = np.einsum("...i,...i->...", w, d) / np.where(L2 > 0.0, L2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    closest = p0 + t[..., None] * d
    diff = points - closest
    return np.sqrt(np.einsum("...i,...i->...", diff, diff))


def segments_blocked(
    p0: FloatArray,
    p1: FloatArray,
    discs: Discs,
    exclude_a: IntArray | None = None,
    exclude_b: IntArray | None = None,
    tol_m: float = TOL_M,
) -> BoolArray:
    """Which segments enter the interior of some disc.

    Args:
        p0, p1: ``(M, 2)`` segment end points [m].
        discs: the obstacles.
        exclude_a, exclude_b: ``(M,)`` disc indices each segment is allowed to touch (the discs a
            tangent segment is tangent to), ``-1`` for none.
        tol_m: a segment is blocked by disc ``j`` when its distance to the centre is below
            ``r_j - tol_m``.

    Returns:
        ``(M,)`` bool, True where the segment passes through a disc's interior.

    Small problems are checked densely (all segments x all discs, in chunks). Large ones are cut
    into pieces of length at most ``h = 2 r_max``; a disc can only meet a piece whose midpoint lies
    within ``h / 2 + r_max`` of its centre, and those candidate (piece, disc) pairs come from a
    KD-tree query; the distance test itself is always the exact point-segment distance. Pieces
    are visited from each segment's start in rounds of 1, 1, 2, 4, ... pieces, and a segment
    found blocked is not visited further (among many discs a long segment is usually blocked
    within its first few pieces).
    """
    p0 = np.asarray(p0, dtype=float).reshape(-1, 2)
    p1 = np.asarray(p1, dtype=float).reshape(-1, 2)
    M, N = p0.shape[0], len(discs)
    ex_a = np.full(M, -1, np.int64) if exclude_a is None else np.asarray(exclude_a, np.int64)
    ex_b = np.full(M, -1, np.int64) if exclude_b is None else np.asarray(exclude_b, np.int64)
    blocked = np.zeros(M, dtype=bool)
    if M == 0 or N == 0:
        return blocked
    if M * N <= _DENSE_PAIRS or N <= 64:
        rows = max(1, _DENSE_PAIRS // max(N, 1))
        cols = np.arange(N)
        for s in range(0, M, rows):
            e = min(M, s + rows)
            dist = point_segment_distance(
                discs.centres[None, :, :], p0[s:e, None, :], p1[s:e, None, :]
            )
            hit = dist < discs.radii[None, :] - tol_m
            hit &= cols[None, :] != ex_a[s:e, None]
            hit &= cols[None, :] != ex_b[s:e, None]
            blocked[s:e] = hit.any(axis=1)
        return blocked

    r_max = discs.max_radius_m
    h = max(2.0 * r_max, 0.1)
    n_pieces = np.maximum(1, np.ceil(np.hypot(*(p1 - p0).T) / h).astype(np.int64))
    tree = discs.tree()
    # pieces in rounds from each segment's start, 1, 1, 2, 4, ... per round: a blocked segment
    # leaves after the round that found its first blocked piece
    alive = np.arange(M, dtype=np.int64)
    done, step = 0, 1
    while alive.size:
        alive = alive[n_pieces[alive] > done]
        npc = np.minimum(n_pieces[alive] - done, step)
        ends = np.cumsum(npc)
        s = 0
        while s < alive.size:
            # as many segments as fit into one chunk of pieces (at least one)
            base = ends[s - 1] if s else 0
            e = int(np.searchsorted(ends, base + _PIECES_PER_CHUNK, side="right"))
            e = min(alive.size, max(e, s + 1))
            segs, cnt = alive[s:e], npc[s:e]
            seg = np.repeat(segs, cnt)
            k = done + np.arange(seg.shape[0]) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            t_mid = (k + 0.5) / n_pieces[seg]
            mids = p0[seg] + t_mid[:, None] * (p1[seg] - p0[seg])
            pairs = cKDTree(mids).sparse_distance_matrix(
                tree, max_distance=0.5 * h + r_max + tol_m, output_type="ndarray"
            )
            if pairs.shape[0]:
                ps = seg[pairs["i"].astype(np.int64)]
                dj = pairs["j"].astype(np.int64)
                keep = (dj != ex_a[ps]) & (dj != ex_b[ps])
                ps, dj = ps[keep], dj[keep]
                dist = point_segment_distance(discs.centres[dj], p0[ps], p1[ps])
                blocked[ps[dist < discs.radii[dj] - tol_m]] = True
            s = e
        alive = alive[~blocked[alive]]
        done += step
        step = 2 * step if done > 1 else 1
    return blocked


def point_polyline_distance(points: ArrayLike, polyline: ArrayLike) -> FloatArray:
    """Exact distance [m] from each point ``(P, 2)`` to a polyline ``(K, 2)``, ``-> (P,)``.

    The nearest vertex (KD-tree) at distance ``d_v`` bounds the answer from above; any segment
    closer than ``d_v`` has an end point within ``d_v + l_max / 2`` (``l_max`` the longest
    segment), so only the segments next to those vertices are measured.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    line = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if line.shape[0] == 0:
        raise InputError("point_polyline_distance: the polyline is empty")
    if pts.shape[0] == 0:
        return np.zeros(0)
    tree = cKDTree(line)
    d_v, _ = tree.query(pts)
    d_v = np.asarray(d_v, dtype=float)
    if line.shape[0] == 1:
        return d_v
    seg_len = np.hypot(*np.diff(line, axis=0).T)
    l_max = float(seg_len.max())
    cand = tree.query_ball_point(pts, r=d_v + 0.5 * l_max + 1e-12)
    lens = np.fromiter((len(c) for c in cand), dtype=np.int64, count=len(cand))
    verts = np.fromiter((v for c in cand for v in c), dtype=np.int64, count=int(lens.sum()))
    owner = np.repeat(np.arange(pts.shape[0]), lens)
    # the segments touching each candidate vertex: (v - 1, v) and (v, v + 1)
    seg = np.concatenate([verts - 1, verts])
    own = np.concatenate([owner, owner])
    ok = (seg >= 0) & (seg < line.shape[0] - 1)
    seg, own = seg[ok], own[ok]
    dist = point_segment_distance(pts[own], line[seg], line[seg + 1])
    out = d_v.copy()
    np.minimum.at(out, own, dist)
    return out


def polyline_clearance(
    polyline: ArrayLike, discs: Discs
) -> tuple[float, FloatArray]:
    """Clearance of a polyline ``(K, 2)`` from discs.

    Returns:
        ``(min_clearance_m, clearance_per_disc)`` where ``clearance_per_disc`` is ``(N,)`` with
        the signed gap ``distance(centre, polyline) - radius`` [m] (negative: the polyline enters
        the disc). The minimum is ``inf`` when there are no discs. Only discs that could be the
        minimum or could be entered are measured exactly; the others hold an upper bound that is
        positive and above the minimum.
    """
    line = np.asarray(polyline, dtype=float).reshape(-1, 2)
    n = len(discs)
    if n == 0:
        return math.inf, np.zeros(0)
    tree = cKDTree(line)
    d_v, _ = tree.query(discs.centres)
    upper = np.asarray(d_v, dtype=float) - discs.radii
    l_half = 0.5 * float(np.hypot(*np.diff(line, axis=0).T).max()) if line.shape[0] > 1 else 0.0
    lower = upper - l_half
    need = lower < max(float(upper.min()), 0.0) + 1e-12
    out = upper.copy()
    if np.any(need):
        idx = np.flatnonzero(need)
        out[idx] = point_polyline_distance(discs.centres[idx], line) - discs.radii[idx]
    return float(out.min()), out
