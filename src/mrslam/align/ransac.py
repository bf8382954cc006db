"""RANSAC map alignment by data association (paper section III.A, eq. 2-6, NOTES.md).

Steps, for the other map ``m'`` aligned into the self map ``m``:

a) Candidate correspondences from signatures ``(width [m], z [m])``: with ``candidates="min"``
   (the paper) each landmark of ``m'`` is paired with the landmark of ``m`` at the minimum
   Euclidean signature distance, if that distance is below ``th0``. Signatures alone can be
   ambiguous (similar landmarks, noisy signatures, repetitive worlds), so ``candidates="within"``
   instead pairs each landmark of ``m'`` with every landmark of ``m`` within ``th0`` (optionally
   only the ``max_candidates_per_landmark`` nearest). The default is the paper's rule.
b) Every pair of candidates ``(p_i, p'_i), (p_j, p'_j)`` passing the geometric constraint (eq. 2)
   gives a hypothesis: with ``u = p_i - p_j = (C, D)`` and ``u' = p'_i - p'_j = (A, B)``,
   ``theta = atan2(A D - B C, A C + B D)`` and ``d = p_i - R(theta) p'_i``. The constraint is
   ``| |u'| - |u| | < th1`` (``geometric_constraint="distance"``, default) or the printed squared
   form ``|(A^2 + B^2) - (C^2 + D^2)| < th1``. Degenerate pairs (a repeated landmark, ``|u|`` or
   ``|u'|`` zero) are not admissible.
c) Supports of a hypothesis: landmarks of ``m'`` whose transformed position has its nearest
   landmark of ``m`` closer than ``th2``. All admissible hypotheses are scored (vectorised, in
   batches, one KD-tree query per batch); the winner has the most supports, ties broken by the
   smallest sum of support distances, then by generation order.

Scaling beyond the paper (``search``): the paper's exhaustive search over all ``C (C - 1) / 2``
candidate pairs is quadratic (3,000 landmarks: 4.5 million pairs). ``search="sampled"`` draws
candidate pairs at random instead (seeded) and scores them in batches, stopping adaptively once
``k >= log(1 - confidence) / log(1 - w^2)`` pairs have been drawn, ``w`` being the best
hypothesis' support count over the candidates (the estimated inlier fraction: a pair of two
inliers, which has probability ``w^2``, gives a hypothesis at the truth). ``search="auto"`` (the
default) keeps the exhaustive search up to ``exhaustive_max_pairs`` pairs, which covers the
paper's maps, and samples above. With sampling, ``runner_up_score`` is taken over the sampled
hypotheses only.

Beyond the paper the winner is refined by Gauss-Newton over its one-to-one supports (see
:mod:`mrslam.align.refine`), weighted by the maps' shape covariances (their frames' common drift
removed, :mod:`mrslam.maps.shape`), with re-association that may only grow the support set; the
refined transform is kept only if it explains the winner's supports at least as well as the
winner (:func:`support_cost`). This gives the transform's 3x3 covariance. The best hypothesis
clearly distinct from the winner is reported (``runner_up_score``) as an ambiguity measure.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np
from pydantic import field_validator

from mrslam.align._checks import check_map
from mrslam.align.refine import GaussNewtonSolution, gauss_newton_align
from mrslam.align.result import AlignmentResult
from mrslam.arrays import FloatArray, IntArray
from mrslam.config import _NOT_BOOL, InputModel, NonNegInt, Pos, PosInt, Probability
from mrslam.errors import InputError
from mrslam.geometry import rot
from mrslam.maps.landmark_map import LandmarkMap

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

logger = logging.getLogger(__name__)


_DEGENERATE_M = 1e-9


class RansacConfig(InputModel):
    """Thresholds and switches of :func:`ransac_align` (defaults: the paper's values).

    Attributes:
        signature_threshold_m: ``th0``, candidate signature distance [m] (strictly below).
        geometric_threshold: ``th1`` of eq. 2 ([m] for the distance form, [m^2] for the squared).
        geometric_constraint: ``"distance"`` (``| |u'| - |u| | < th1``) or ``"squared"`` (eq. 2 as
            printed).
        support_threshold_m: ``th2``, support distance [m] (strictly below).
        candidates: ``"min"`` (paper: nearest signature only) or ``"within"`` (every landmark
            within ``th0``).
        max_candidates_per_landmark: with ``"within"``, keep only this many nearest signatures per
            landmark of ``m'`` (None: all).
        min_supports: a winner with fewer supports is reported as a failure.
        max_pairs: upper bound on candidate pairs examined; above it the call fails with a reason
            instead of exhausting memory and time (the paper's "every pair" is kept otherwise).
        batch_points: transformed points per scoring batch (memory/speed trade-off).
        refine: run the Gauss-Newton refinement.
        refine_iterations: Gauss-Newton steps per round.
        refine_rounds: association + Gauss-Newton rounds (re-associating supports each round).
        huber_k: Huber threshold on Mahalanobis residuals in the refinement (None: plain LS).
        distinct_factor: a hypothesis is "distinct" from the winner if it moves the winner's
            supported landmarks of ``m'`` by a median of more than ``distinct_factor * th2``.
        workers: KD-tree query threads (``-1``: all cores); results do not depend on it.
        search: ``"exhaustive"`` (the paper: every pair), ``"sampled"`` (random pairs, adaptive
            count) or ``"auto"`` (exhaustive up to ``exhaustive_max_pairs`` pairs).
        exhaustive_max_pairs: the ``"auto"`` switch-over.
        confidence: sampled search: probability of having drawn at least one all-inlier pair.
        min_hypotheses: sampled search: score at least this many admissible hypotheses (for the
            winner and a meaningful ``runner_up_score``), if ``max_samples`` allows.
        max_samples: sampled search: most candidate pairs drawn.
        seed: the sampled search's generator seed (results are deterministic).
    """

    signature_threshold_m: Pos = 1.0
    geometric_threshold: Pos = 0.8
    geometric_constraint: Literal["distance", "squared"] = "distance"
    support_threshold_m: Pos = 1.0
    candidates: Literal["min", "within"] = "min"
    max_candidates_per_landmark: PosInt | None = None
    min_supports: PosInt = 3
    max_pairs: PosInt = 50_000_000
    batch_points: PosInt = 1_000_000
    refine: bool = True
    refine_iterations: NonNegInt = 10
    refine_rounds: PosInt = 2
    huber_k: Pos | None = 3.0
    distinct_factor: Pos = 2.0
    workers: Annotated[int, _NOT_BOOL] = 1
    search: Literal["auto", "exhaustive", "sampled"] = "auto"
    exhaustive_max_pairs: NonNegInt = 200_000
    confidence: Probability = 0.9999
    min_hypotheses: PosInt = 100
    max_samples: PosInt = 100_000
    seed: NonNegInt = 0

    @field_validator("workers")
    @classmethod
    def _nonzero(cls, v: int) -> int:
        if v == 0:
            raise ValueError("must be a nonzero int (-1: all cores)")
        return v


# ----------------------------------------------------------------------------------- candidates
def candidate_correspondences(
    signatures_m: FloatArray, signatures_o: FloatArray, config: RansacConfig = RansacConfig()
) -> IntArray:
    """Step a): candidate correspondences by signature distance.

    Args:
        signatures_m: ``(N, 2)`` signatures ``(width, z)`` [m] of ``m``.
        signatures_o: ``(N', 2)`` signatures of ``m'``.
        config: ``th0`` and the candidate rule.

    Returns:
        ``(C, 2)`` int64 rows ``(index in m, index in m')``, sorted by the index in ``m'`` and then
        by signature distance.
    """
    sm = np.asarray(signatures_m, dtype=float).reshape(-1, 2)
    so = np.asarray(signatures_o, dtype=float).reshape(-1, 2)
    if sm.shape[0] == 0 or so.shape[0] == 0:
        return np.zeros((0, 2), np.int64)
    from scipy.spatial import cKDTree  # lazily (import cost)

    th0 = config.signature_threshold_m
    tree = cKDTree(sm)
    if config.candidates == "min":
        dist, idx = tree.query(so, k=1)
        keep = dist < th0
        return np.stack([idx[keep], np.flatnonzero(keep)], axis=1).astype(np.int64)
    if config.max_candidates_per_landmark is not None:
        k = min(config.max_candidates_per_landmark, sm.shape[0])
        dist, idx = tree.query(so, k=k, distance_upper_bound=th0)
        dist = dist.reshape(so.shape[0], k)
        idx = idx.reshape(so.shape[0], k)
        keep = dist < th0
        rows = np.broadcast_to(np.arange(so.shape[0])[:, None], keep.shape)
        return np.stack([idx[keep], rows[keep]], axis=1).astype(np.int64)
    sdm = tree.sparse_distance_matrix(cKDTree(so), th0, output_type="ndarray")
    sdm = sdm[sdm["v"] < th0]
    order = np.lexsort((sdm["i"], sdm["v"], sdm["j"]))
    sdm = sdm[order]
    return np.stack([sdm["i"], sdm["j"]], axis=1).astype(np.int64)


# --------------------------------------------------------------------------------- hypotheses
def count_candidate_pairs(n_candidates: int) -> int:
    """Number of unordered pairs of ``n_candidates`` candidates."""
    return n_candidates * (n_candidates - 1) // 2


def _pair_blocks(n: int, max_block: int) -> Iterator[tuple[IntArray, IntArray]]:
    """All pairs ``(a, b)``, ``a < b < n``, in blocks of about ``max_block`` pairs."""
    start = 0
    while start < n - 1:
        # rows start..stop-1 contribute (n-1-row) pairs each
        lengths_all = n - 1 - np.arange(start, n - 1)
        cum = np.cumsum(lengths_all)
        stop = start + max(1, int(np.searchsorted(cum, max_block, side="right")))
        stop = min(stop, n - 1)
        rows = np.arange(start, stop)
        lengths = n - 1 - rows
        total = int(lengths.sum())
        a = np.repeat(rows, lengths)
        offsets = np.repeat(np.cumsum(lengths) - lengths, lengths)
        b = np.arange(total) - offsets + a + 1
        yield a.astype(np.int64), b.astype(np.int64)
        start = stop


def pair_hypotheses(
    means_m: FloatArray,
    means_o: FloatArray,
    candidates: IntArray,
    config: RansacConfig = RansacConfig(),
    block_pairs: int = 2_000_000,
) -> tuple[FloatArray, IntArray]:
    """Step b): every admissible pair of candidates and its two-pair transform (eq. 2-6).

    Args:
        means_m: ``(N, 2)`` positions of ``m`` [m].
        means_o: ``(N', 2)`` positions of ``m'`` [m].
        candidates: ``(C, 2)`` from :func:`candidate_correspondences`.
        config: ``th1`` and the constraint form.
        block_pairs: pairs processed at once (memory bound).

    Returns:
        ``(T, pairs)``: ``(H, 3)`` hypotheses ``(dx, dy, theta)`` and ``(H, 2)`` the candidate
        rows ``(a, b)`` (``a < b``) that produced them, in generation order.
    """
    pm = means_m[candidates[:, 0]]
    po = means_o[candidates[:, 1]]
    T_blocks: list[FloatArray] = []
    pair_blocks: list[IntArray] = []
    for a, b in _pair_blocks(candidates.shape[0], block_pairs):
        T, ab = _two_pair_transforms(pm, po, a, b, config)
        if T.shape[0]:
            T_blocks.append(T)
            pair_blocks.append(ab)
    if not T_blocks:
        return np.zeros((0, 3)), np.zeros((0, 2), np.int64)
    return np.concatenate(T_blocks), np.concatenate(pair_blocks)


def _two_pair_transforms(pm: FloatArray, po: FloatArray, a: IntArray, b: IntArray,
                         config: RansacConfig) -> tuple[FloatArray, IntArray]:
    """Transforms (eq. 3-6) of the candidate pairs ``(a, b)`` that pass eq. 2, and the pairs."""
    th1 = config.geometric_threshold
    A = po[a, 0] - po[b, 0]
    B = po[a, 1] - po[b, 1]
    C = pm[a, 0] - pm[b, 0]
    D = pm[a, 1] - pm[b, 1]
    len2_o = A * A + B * B
    len2_m = C * C + D * D
    if config.geometric_constraint == "squared":
        ok = np.abs(len2_o - len2_m) < th1
    else:
        ok = np.abs(np.sqrt(len2_o) - np.sqrt(len2_m)) < th1
    ok &= (len2_o > _DEGENERATE_M**2) & (len2_m > _DEGENERATE_M**2)
    a, b, A, B, C, D = a[ok], b[ok], A[ok], B[ok], C[ok], D[ok]
    theta = np.arctan2(A * D - B * C, A * C + B * D)
    c, s = np.cos(theta), np.sin(theta)
    xo, yo = po[a, 0], po[a, 1]
    dx = pm[a, 0] - (c * xo - s * yo)
    dy = pm[a, 1] - (s * xo + c * yo)
    return np.stack([dx, dy, theta], axis=1), np.stack([a, b], axis=1).astype(np.int64)


def sampled_hypotheses(
    means_m: FloatArray,
    means_o: FloatArray,
    candidates: IntArray,
    tree_m: cKDTree,
    config: RansacConfig = RansacConfig(),
    batch: int = 1024,
) -> tuple[FloatArray, IntArray, FloatArray, int]:
    """Step b) and c) by sampling: random candidate pairs, scored in batches, until the adaptive
    count ``log(1 - confidence) / log(1 - w^2)`` (``w``: best support count / candidates) or
    ``max_samples`` pairs have been drawn, and at least ``min_hypotheses`` admissible hypotheses
    scored.

    Returns:
        ``(T (H, 3), counts (H,), sums (H,), drawn)``: the admissible hypotheses in generation
        order, their support counts and sums of support distances, and the pairs drawn.
    """
    rng = np.random.default_rng(config.seed)
    pm = means_m[candidates[:, 0]]
    po = means_o[candidates[:, 1]]
    n = candidates.shape[0]
    T_all: list[FloatArray] = []
    c_all: list[IntArray] = []
    s_all: list[FloatArray] = []
    drawn = 0
    best = 0
    needed = np.inf
    scored = 0
    log_fail = float(np.log1p(-config.confidence))
    while drawn < config.max_samples and (drawn < needed or scored < config.min_hypotheses):
        a = rng.integers(0, n, batch)
        b = rng.integers(0, n - 1, batch)
        b = b + (b >= a)  # a != b
        drawn += batch
        T, _ = _two_pair_transforms(pm, po, a, b, config)
        if T.shape[0] == 0:
            continue
        counts, sums = score_hypotheses(T, means_o, tree_m, config.support_threshold_m,
                                        batch_points=config.batch_points, workers=config.workers)
        scored += T.shape[0]
        T_all.append(T)
        c_all.append(counts)
        s_all.append(sums)
        best = max(best, int(counts.max()))
        w = min(best / n, 1.0)
        p_good = w * w
        needed = (0.0 if p_good >= 1.0 else
                  np.inf if p_good <= 0.0 else log_fail / float(np.log1p(-p_good)))
    if not T_all:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0), drawn
    return np.concatenate(T_all), np.concatenate(c_all), np.concatenate(s_all), drawn


# ------------------------------------------------------------------------------------ scoring
def score_hypotheses(
    T: FloatArray,
    means_o: FloatArray,
    tree_m: cKDTree,
    support_threshold_m: float,
    *,
    batch_points: int = 1_000_000,
    workers: int = 1,
) -> tuple[IntArray, FloatArray]:
    """Step c): support count and sum of support distances of every hypothesis.

    Args:
        T: ``(H, 3)`` hypotheses.
        means_o: ``(N', 2)`` positions of ``m'`` [m].
        tree_m: KD-tree over the positions of ``m``.
        support_threshold_m: ``th2`` [m] (strictly below).
        batch_points: transformed points per KD-tree query.
        workers: KD-tree query threads.

    Returns:
        ``(counts (H,) int64, sum_dist (H,) float [m])``.
    """
    H = T.shape[0]
    n = means_o.shape[0]
    counts = np.zeros(H, np.int64)
    sums = np.zeros(H)
    per = max(1, batch_points // max(n, 1))
    for start in range(0, H, per):
        Tb = T[start : start + per]
        c, s = np.cos(Tb[:, 2]), np.sin(Tb[:, 2])
        x = c[:, None] * means_o[None, :, 0] - s[:, None] * means_o[None, :, 1] + Tb[:, 0, None]
        y = s[:, None] * means_o[None, :, 0] + c[:, None] * means_o[None, :, 1] + Tb[:, 1, None]
        pts = np.stack([x.ravel(), y.ravel()], axis=1)
        dist, _ = tree_m.query(pts, k=1, distance_upper_bound=support_threshold_m, workers=workers)
        dist = dist.reshape(Tb.shape[0], n)
        sup = dist < support_threshold_m
        counts[start : start + per] = sup.sum(axis=1)
        sums[start : start + per] = np.where(sup, dist, 0.0).sum(axis=1)
    return counts, sums


def _median_displacement(T: FloatArray, T_ref: FloatArray, points: FloatArray) -> FloatArray:
    """``median_j || f(T_h, p_j) - f(T_ref, p_j) ||`` for each ``T_h`` of ``(H, 3)`` [m]."""
    R_ref = rot(T_ref[2])
    ref = points @ R_ref.T + T_ref[:2]
    c, s = np.cos(T[:, 2]), np.sin(T[:, 2])
    x = c[:, None] * points[None, :, 0] - s[:, None] * points[None, :, 1] + T[:, 0, None]
    y = s[:, None] * points[None, :, 0] + c[:, None] * points[None, :, 1] + T[:, 1, None]
    return np.sqrt(np.median((x - ref[None, :, 0]) ** 2 + (y - ref[None, :, 1]) ** 2, axis=1))


def _runner_up(
    T: FloatArray,
    counts: IntArray,
    winner: int,
    points: FloatArray,
    distinct_m: float,
    batch_points: int,
) -> int:
    """Highest support count among hypotheses distinct from the winner.

    A hypothesis is distinct when it moves the median of ``points`` (the winner's supported
    landmarks of ``m'``) by more than ``distinct_m`` relative to the winner: slightly perturbed
    copies of the winner keep most of its supports in place and are not distinct; a competing
    explanation (e.g. a grid shifted by one cell) moves them all. Hypotheses are examined in
    order of decreasing support count, stopping at the first distinct one.
    """
    order = np.argsort(-counts, kind="stable")
    per = max(1, batch_points // max(points.shape[0], 1))
    for start in range(0, order.shape[0], per):
        idx = order[start : start + per]
        far = _median_displacement(T[idx], T[winner], points) > distinct_m
        if np.any(far):
            return int(counts[idx[np.argmax(far)]])
    return 0


# ------------------------------------------------------------------------------- association
def nearest_supports(
    T: FloatArray, means_m_tree: cKDTree, means_o: FloatArray, support_threshold_m: float
) -> tuple[IntArray, FloatArray]:
    """One-to-one supports of one transform.

    Each landmark of ``m'`` is paired with its nearest landmark of ``m`` if closer than ``th2``;
    when several landmarks of ``m'`` pick the same landmark of ``m`` only the closest is kept.

    Returns:
        ``(pairs (K, 2) int64 (index in m, index in m'), distances (K,) [m])`` sorted by the index
        in ``m'``.
    """
    pts = means_o @ rot(T[2]).T + T[:2]
    dist, idx = means_m_tree.query(pts, k=1, distance_upper_bound=support_threshold_m)
    j = np.flatnonzero(dist < support_threshold_m)
    i = idx[j]
    d = dist[j]
    order = np.lexsort((d, i))
    first = np.ones(order.shape[0], bool)
    first[1:] = i[order][1:] != i[order][:-1]
    keep = np.sort(order[first])
    return np.stack([i[keep], j[keep]], axis=1).astype(np.int64), d[keep]


# ------------------------------------------------------------------------------------- driver
_METHOD: Literal["data_association"] = "data_association"


def ransac_align(
    map_m: LandmarkMap, map_o: LandmarkMap, config: RansacConfig = RansacConfig()
) -> AlignmentResult:
    """Align ``map_o`` (``m'``) into ``map_m`` (``m``) by RANSAC data association (III.A).

    Args:
        map_m: the self (leader) map ``m``.
        map_o: the other map ``m'``.
        config: thresholds and switches.

    Returns:
        ``AlignmentResult`` with ``method="data_association"``; ``T`` is ``T_m_m'``. Too few
        landmarks, no candidate, no admissible pair or too few supports give ``success=False``
        with the reason.

    Raises:
        InputError: an argument is not a :class:`LandmarkMap` or a config.
    """
    check_map(map_m, "map_m")
    check_map(map_o, "map_o")
    if not isinstance(config, RansacConfig):
        raise InputError(f"config: expected RansacConfig, got {type(config).__name__}")
    for name, mp in (("map_m", map_m), ("map_o", map_o)):
        if len(mp) < 2:
            return AlignmentResult.failure(
                _METHOD, f"{name} has {len(mp)} landmark(s); RANSAC needs at least 2 in each map"
            )
    # a) candidate correspondences by signature
    cands = candidate_correspondences(map_m.signatures, map_o.signatures, config)
    if cands.shape[0] < 2:
        return AlignmentResult.failure(
            _METHOD,
            f"only {cands.shape[0]} candidate correspondence(s) by signature "
            f"(th0={config.signature_threshold_m} m); need 2",
        )
    # b) one hypothesis per admissible candidate pair (eq. 2), exhaustive or sampled
    hyp = _hypotheses(map_m, map_o, cands, config)
    if isinstance(hyp, AlignmentResult):
        return hyp
    # c) the supports of every hypothesis and the winner
    win = _winner(hyp, map_o, cands, config)
    if win.score < config.min_supports:
        return AlignmentResult.failure(
            _METHOD,
            f"best of {hyp.count} hypotheses has {win.score} support(s) < "
            f"min_supports={config.min_supports}",
            **win.extra,
        )
    # beyond the paper: Gauss-Newton refinement of the winner over its one-to-one supports
    sol, pairs, how_refined = _refine(map_m, map_o, hyp.tree_m, win, config)
    if sol is None or pairs.shape[0] < 2:
        return AlignmentResult.failure(
            _METHOD, f"only {pairs.shape[0]} one-to-one support(s) under the winning hypothesis",
            supports=pairs, **win.extra,
        )
    return _success(sol, pairs, hyp, win, cands, how_refined)


@dataclass(frozen=True)
class _Hypotheses:
    """Step b)'s hypotheses: ``T`` ``(H, 3)``, the KD-tree of ``m``'s means, whether they were
    sampled (then ``counts``/``sums``, their supports, were scored while drawing) and how many
    candidate pairs were examined."""

    T: FloatArray
    tree_m: cKDTree
    sampled: bool
    drawn: int
    counts: IntArray | None = None
    sums: FloatArray | None = None

    @property
    def count(self) -> int:
        return int(self.T.shape[0])


@dataclass(frozen=True)
class _Winner:
    """Step c)'s winner: its supports count ``score``, its transform, its one-to-one supports
    ``pairs``, the runner-up's score and the result fields every outcome reports (``extra``)."""

    score: int
    T: FloatArray
    pairs: IntArray
    runner_up: int
    extra: dict[str, object]


def _hypotheses(
    map_m: LandmarkMap, map_o: LandmarkMap, cands: IntArray, config: RansacConfig
) -> _Hypotheses | AlignmentResult:
    """Step b): the hypotheses of every admissible candidate pair (exhaustive up to
    ``exhaustive_max_pairs`` with ``search="auto"``), or of sampled pairs, scored as they are
    drawn; a failure when there are too many pairs to enumerate or none is admissible."""
    n_pairs = count_candidate_pairs(cands.shape[0])
    sampled = config.search == "sampled" or (
        config.search == "auto" and n_pairs > config.exhaustive_max_pairs)
    if n_pairs > config.max_pairs and not sampled:
        return AlignmentResult.failure(
            _METHOD,
            f"{cands.shape[0]} candidates give {n_pairs} pairs > max_pairs={config.max_pairs}; "
            "lower th0, cap max_candidates_per_landmark or use candidates='min'",
        )
    from scipy.spatial import cKDTree

    tree_m = cKDTree(map_m.means)
    if sampled:
        T_h, counts, sums, drawn = sampled_hypotheses(map_m.means, map_o.means, cands, tree_m,
                                                      config)
        hyp = _Hypotheses(T_h, tree_m, True, drawn, counts, sums)
    else:
        T_h, _ = pair_hypotheses(map_m.means, map_o.means, cands, config)
        hyp = _Hypotheses(T_h, tree_m, False, n_pairs)
    if hyp.count == 0:
        return AlignmentResult.failure(
            _METHOD,
            f"no admissible pair among {cands.shape[0]} candidates ({hyp.drawn} pairs examined) "
            f"satisfies the geometric constraint (eq. 2, th1={config.geometric_threshold})",
        )
    return hyp


def _winner(hyp: _Hypotheses, map_o: LandmarkMap, cands: IntArray,
            config: RansacConfig) -> _Winner:
    """Step c): every hypothesis' supports (already counted when sampled), the winner (most
    supports, then smallest sum of support distances, then generation order), its one-to-one
    supports and the best hypothesis clearly distinct from it (the runner-up)."""
    if hyp.counts is not None and hyp.sums is not None:
        counts, sums = hyp.counts, hyp.sums
    else:
        counts, sums = score_hypotheses(
            hyp.T,
            map_o.means,
            hyp.tree_m,
            config.support_threshold_m,
            batch_points=config.batch_points,
            workers=config.workers,
        )
    H = hyp.count
    # most supports, then smallest sum of support distances, then generation order
    winner = int(np.lexsort((np.arange(H), sums, -counts))[0])
    score = int(counts[winner])
    T_win = hyp.T[winner].copy()
    pairs, _ = nearest_supports(T_win, hyp.tree_m, map_o.means, config.support_threshold_m)
    runner_up = _runner_up(
        hyp.T, counts, winner, map_o.means[pairs[:, 1]] if pairs.shape[0] else map_o.means,
        config.distinct_factor * config.support_threshold_m, config.batch_points,
    )
    logger.debug(
        "RANSAC: %d candidates, %d admissible hypotheses, best %d supports (runner-up %d)",
        cands.shape[0], H, score, runner_up,
    )
    extra: dict[str, object] = {
        "score": score,
        "n_hypotheses": H,
        "runner_up_score": runner_up,
        "T_hypothesis": T_win,
    }
    return _Winner(score, T_win, pairs, runner_up, extra)


def _fit(map_m: LandmarkMap, map_o: LandmarkMap, pairs: IntArray, T: FloatArray,
         iterations: int, config: RansacConfig) -> GaussNewtonSolution:
    """Gauss-Newton over ``pairs`` from ``T``, weighted by the maps' shape covariances
    (:attr:`LandmarkMap.fit_covs`)."""
    return gauss_newton_align(
        map_m.means[pairs[:, 0]], map_m.fit_covs[pairs[:, 0]],
        map_o.means[pairs[:, 1]], map_o.fit_covs[pairs[:, 1]],
        T, iterations=iterations, huber_k=config.huber_k,
    )


def _final(map_m: LandmarkMap, map_o: LandmarkMap, pairs: IntArray, T: FloatArray,
           config: RansacConfig) -> GaussNewtonSolution:
    """The solution reported at ``T``: its residual statistics on shape, its covariance with the
    maps' frame covariances (``covs``): the transform's uncertainty in the leader's frame, which
    the merge inflates the follower's landmarks with (the maps' common drift included, as the
    frame covariances of the merged map need)."""
    shape = _fit(map_m, map_o, pairs, T, 0, config)
    if map_m.shape_covs is None and map_o.shape_covs is None:
        return shape
    frame = gauss_newton_align(
        map_m.means[pairs[:, 0]], map_m.covs[pairs[:, 0]],
        map_o.means[pairs[:, 1]], map_o.covs[pairs[:, 1]],
        T, iterations=0, huber_k=config.huber_k,
    )
    return GaussNewtonSolution(T=shape.T, cov=frame.cov, chi2=shape.chi2,
                               rms_residual_m=shape.rms_residual_m, iterations=0)


#: the chi-square(2) 99.9 % quantile: the cost of a support that ``T`` does not explain
_MSAC_GATE = 13.815510557964274


def support_cost(map_m: LandmarkMap, map_o: LandmarkMap, pairs: IntArray, T: FloatArray,
                 config: RansacConfig) -> tuple[int, float]:
    """How well ``T`` explains the supports ``pairs``: ``(n, cost)``, ``n`` the supports closer
    than ``th2`` under ``T`` and ``cost`` their truncated (MSAC) squared Mahalanobis residuals
    with the shape covariances, ``sum_k min(r_k^T S_k^-1 r_k, g)``, a support farther than
    ``th2`` costing ``g`` (the chi-square(2) 99.9 % quantile). Less ``cost`` is better: RANSAC's
    own count and distances, with each map's knowledge of its shape."""
    if pairs.shape[0] == 0:
        return 0, 0.0
    p_m = map_m.means[pairs[:, 0]]
    p_o = map_o.means[pairs[:, 1]]
    R = rot(T[2])
    r = p_m - (p_o @ R.T + T[:2])
    S = map_m.fit_covs[pairs[:, 0]] + R @ map_o.fit_covs[pairs[:, 1]] @ R.T
    m2 = np.einsum("ki,ki->k", r, np.linalg.solve(S, r[..., None])[..., 0])
    inside = np.einsum("ki,ki->k", r, r) < config.support_threshold_m ** 2
    rho = np.where(inside, np.minimum(m2, _MSAC_GATE), _MSAC_GATE)
    return int(np.sum(inside)), float(np.sum(rho))


def _refine(
    map_m: LandmarkMap, map_o: LandmarkMap, tree_m: cKDTree, win: _Winner, config: RansacConfig
) -> tuple[GaussNewtonSolution | None, IntArray, str]:
    """The winner refined by Gauss-Newton on shape over its one-to-one supports, when
    ``refine``, in ``refine_rounds`` rounds of re-association (else the covariance at the
    hypothesis, no iteration); the solution (None with fewer than two supports) and the
    support set, on which the covariance and residual statistics are taken.

    Refinement may only improve on the hypothesis: the weights are the maps' shape covariances
    (each map's own error relative to itself, not the drift of its frame, which the rigid fit
    removes); a re-association is taken whole if it has at least as many supports (a wrong
    association of a coarse hypothesis may give way to the right one), else it only adds
    supports whose landmarks are not yet used: the set never shrinks; and the refined transform
    replaces the hypothesis only if it explains the
    hypothesis' supports at least as well (:func:`support_cost`: no larger truncated cost).
    The third value says which, for the result's reason."""
    pairs0 = win.pairs
    if pairs0.shape[0] < 2:
        return None, pairs0, "not refined"
    hyp_sol = _final(map_m, map_o, pairs0, win.T, config)
    if not config.refine:
        return hyp_sol, pairs0, "not refined"
    T, pairs = win.T, pairs0
    for _round in range(config.refine_rounds):
        sol = _fit(map_m, map_o, pairs, T, config.refine_iterations, config)
        T = sol.T
        new_pairs, _ = nearest_supports(T, tree_m, map_o.means, config.support_threshold_m)
        grown = new_pairs if new_pairs.shape[0] >= pairs.shape[0] else _grow(pairs, new_pairs)
        if np.array_equal(grown, pairs):
            break
        pairs = grown
    n0, c0 = support_cost(map_m, map_o, pairs0, win.T, config)
    n1, c1 = support_cost(map_m, map_o, pairs0, T, config)
    if c1 > c0 * (1.0 + 1e-9) + 1e-12:
        return hyp_sol, pairs0, (
            f"refinement rejected ({n1} supports within th2, cost {c1:.3g}, against the "
            f"hypothesis' {n0}, {c0:.3g}): the hypothesis kept")
    return _final(map_m, map_o, pairs, T, config), pairs, (
        f"refined over {pairs.shape[0]} supports (cost on the hypothesis' supports {c1:.3g} "
        f"<= {c0:.3g})")


def _grow(pairs: IntArray, new_pairs: IntArray) -> IntArray:
    """``pairs`` ``(K, 2)`` with the rows of ``new_pairs`` whose landmarks (in either map) no
    row of ``pairs`` uses: the support set only grows, and stays one-to-one. Sorted by the
    index in ``m'``."""
    used_m = set(pairs[:, 0].tolist())
    used_o = set(pairs[:, 1].tolist())
    add = [row for row in new_pairs.tolist() if row[0] not in used_m and row[1] not in used_o]
    if not add:
        return pairs
    out = np.concatenate([pairs, np.asarray(add, dtype=np.int64).reshape(-1, 2)])
    return out[np.argsort(out[:, 1], kind="stable")]


def _success(sol: GaussNewtonSolution, pairs: IntArray, hyp: _Hypotheses, win: _Winner,
             cands: IntArray, how_refined: str) -> AlignmentResult:
    """The aligned result: the fitted transform and covariance, how the winner was found."""
    H, score, runner_up = hyp.count, win.score, win.runner_up
    how = f"sampled ({hyp.drawn} pairs drawn)" if hyp.sampled else "exhaustive"
    reason = (f"{how}: best of {H} hypotheses from {cands.shape[0]} candidates: {score} "
              f"supports (runner-up {runner_up}); {how_refined}")
    return AlignmentResult(
        T=sol.T,
        cov=sol.cov,
        method=_METHOD,
        success=True,
        reason=reason,
        supports=pairs,
        rms_residual_m=sol.rms_residual_m,
        chi2=sol.chi2,
        **win.extra,  # type: ignore[arg-type]
    )
