"""One-to-one association of two landmark sets in a common frame (used for duplicates when
merging, eq. 10-13, and for correspondences of the fused alignment).

A pair ``(i, j)`` of landmark ``i`` of set ``a`` and landmark ``j`` of set ``b`` is admissible when

- ``gate="euclidean"``: ``||p_i - p_j|| < distance_threshold_m``, or
- ``gate="mahalanobis"``: ``r^T (Sigma_i + Sigma_j)^-1 r < chi2_2(gate_probability)``, and
- the signatures are compatible: ``||s_i - s_j|| < signature_threshold_m`` (unless None).

Among admissible pairs a one-to-one assignment is chosen: ``"hungarian"`` finds, per connected
group of admissible pairs, the assignment with the most pairs and then the least total cost
(``scipy.optimize.linear_sum_assignment``); ``"mutual_nearest"`` keeps pairs that are each other's
lowest-cost partner. The cost is the distance [m] (Euclidean gate) or the squared Mahalanobis
distance (Mahalanobis gate).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from mrslam.arrays import FloatArray, IntArray
from mrslam.config import InputModel, Pos, Probability


class AssociationConfig(InputModel):
    """How two landmark sets are matched one-to-one (see the module docstring).

    Attributes:
        gate: ``"euclidean"`` or ``"mahalanobis"``.
        distance_threshold_m: Euclidean gate [m].
        gate_probability: Mahalanobis gate as a chi-square(2) probability.
        signature_threshold_m: maximum signature distance [m]; None disables the check.
        assignment: ``"hungarian"`` or ``"mutual_nearest"``.
    """

    gate: Literal["euclidean", "mahalanobis"] = "euclidean"
    distance_threshold_m: Pos = 1.0
    gate_probability: Probability = 0.99
    signature_threshold_m: Pos | None = 0.3
    assignment: Literal["hungarian", "mutual_nearest"] = "hungarian"

    @property
    def gate_chi2(self) -> float:
        """The Mahalanobis gate as a squared distance."""
        from scipy.stats import chi2  # lazily: scipy.stats costs ~1 s to import

        return float(chi2.ppf(self.gate_probability, df=2))


def _max_eig_2x2(C: FloatArray) -> FloatArray:
    a, b, d = C[:, 0, 0], C[:, 0, 1], C[:, 1, 1]
    return 0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + b * b)


def _admissible(
    means_a: FloatArray,
    covs_a: FloatArray,
    sigs_a: FloatArray,
    means_b: FloatArray,
    covs_b: FloatArray,
    sigs_b: FloatArray,
    config: AssociationConfig,
) -> tuple[IntArray, IntArray, FloatArray]:
    if config.gate == "euclidean":
        radius = config.distance_threshold_m
    else:
        g = config.gate_chi2
        radius = float(np.sqrt(g * (_max_eig_2x2(covs_a).max() + _max_eig_2x2(covs_b).max())))
    from scipy.spatial import cKDTree  # lazily, as every scipy import here (import cost)

    sdm = cKDTree(means_a).sparse_distance_matrix(cKDTree(means_b), radius, output_type="ndarray")
    i = sdm["i"].astype(np.int64)
    j = sdm["j"].astype(np.int64)
    dist = sdm["v"].astype(float)
    if config.gate == "euclidean":
        keep = dist < config.distance_threshold_m
        i, j, cost = i[keep], j[keep], dist[keep]
    else:
        r = means_b[j] - means_a[i]
        S = covs_a[i] + covs_b[j]
        # squared Mahalanobis distance of 2-vectors in closed form
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        q = (S[:, 1, 1] * r[:, 0] ** 2 - (S[:, 0, 1] + S[:, 1, 0]) * r[:, 0] * r[:, 1]
             + S[:, 0, 0] * r[:, 1] ** 2) / det
        keep = q < config.gate_chi2
        i, j, cost = i[keep], j[keep], q[keep]
    if config.signature_threshold_m is not None and i.shape[0]:
        ds = np.linalg.norm(sigs_a[i] - sigs_b[j], axis=1)
        keep = ds < config.signature_threshold_m
        i, j, cost = i[keep], j[keep], cost[keep]
    return i, j, cost


def _mutual_nearest(i: IntArray, j: IntArray, cost: FloatArray, na: int, nb: int) -> IntArray:
    # best partner per b (lowest cost, then lowest i) and per a
    order_b = np.lexsort((i, cost, j))
    first_b = np.ones(order_b.shape[0], bool)
    first_b[1:] = j[order_b][1:] != j[order_b][:-1]
    best_for_b = np.full(nb, -1, np.int64)
    best_for_b[j[order_b][first_b]] = i[order_b][first_b]
    order_a = np.lexsort((j, cost, i))
    first_a = np.ones(order_a.shape[0], bool)
    first_a[1:] = i[order_a][1:] != i[order_a][:-1]
    best_for_a = np.full(na, -1, np.int64)
    best_for_a[i[order_a][first_a]] = j[order_a][first_a]
    bs = np.flatnonzero(best_for_b >= 0)
    as_ = best_for_b[bs]
    mutual = best_for_a[as_] == bs
    return np.stack([as_[mutual], bs[mutual]], axis=1)


def _hungarian(i: IntArray, j: IntArray, cost: FloatArray, na: int, nb: int) -> IntArray:
    n_edges = i.shape[0]
    from scipy.optimize import linear_sum_assignment
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(n_edges), (i, na + j)), shape=(na + nb, na + nb))
    _, labels = connected_components(graph, directed=False)
    comp = labels[i]
    order = np.argsort(comp, kind="stable")
    i, j, cost, comp = i[order], j[order], cost[order], comp[order]
    bounds = np.flatnonzero(np.diff(comp)) + 1
    starts = np.concatenate([[0], bounds])
    stops = np.concatenate([bounds, [n_edges]])
    single = (stops - starts) == 1
    out = [np.stack([i[starts[single]], j[starts[single]]], axis=1)]
    for s, e in zip(starts[~single], stops[~single], strict=True):
        ci, cj, cc = i[s:e], j[s:e], cost[s:e]
        rows, ri = np.unique(ci, return_inverse=True)
        cols, rj = np.unique(cj, return_inverse=True)
        big = 1.0 + float(cc.sum()) * 2.0 + 1.0
        M = np.full((rows.shape[0], cols.shape[0]), big * (rows.shape[0] + cols.shape[0]))
        M[ri, rj] = cc
        r_sel, c_sel = linear_sum_assignment(M)
        real = M[r_sel, c_sel] < big
        out.append(np.stack([rows[r_sel[real]], cols[c_sel[real]]], axis=1))
    return np.concatenate(out).astype(np.int64)


def associate_landmarks(
    means_a: FloatArray,
    covs_a: FloatArray,
    sigs_a: FloatArray,
    means_b: FloatArray,
    covs_b: FloatArray,
    sigs_b: FloatArray,
    config: AssociationConfig = AssociationConfig(),
) -> tuple[IntArray, FloatArray]:
    """One-to-one association of landmark set ``b`` to set ``a`` (both in the same frame).

    Args:
        means_a: ``(Na, 2)`` positions [m]; ``covs_a`` ``(Na, 2, 2)`` [m^2]; ``sigs_a``
            ``(Na, 2)`` signatures [m].
        means_b: ``(Nb, 2)``; ``covs_b`` ``(Nb, 2, 2)``; ``sigs_b`` ``(Nb, 2)``, already in
            ``a``'s frame.
        config: gate, signature check and assignment rule.

    Returns:
        ``(pairs, cost)``: ``(K, 2)`` int64 rows ``(index in a, index in b)`` sorted by the index
        in ``b``, and their ``(K,)`` costs.
    """
    ma = np.asarray(means_a, dtype=float).reshape(-1, 2)
    mb = np.asarray(means_b, dtype=float).reshape(-1, 2)
    if ma.shape[0] == 0 or mb.shape[0] == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    ca = np.asarray(covs_a, dtype=float).reshape(-1, 2, 2)
    cb = np.asarray(covs_b, dtype=float).reshape(-1, 2, 2)
    sa = np.asarray(sigs_a, dtype=float).reshape(-1, 2)
    sb = np.asarray(sigs_b, dtype=float).reshape(-1, 2)
    i, j, cost = _admissible(ma, ca, sa, mb, cb, sb, config)
    if i.shape[0] == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    if config.assignment == "mutual_nearest":
        pairs = _mutual_nearest(i, j, cost, ma.shape[0], mb.shape[0])
    else:
        pairs = _hungarian(i, j, cost, ma.shape[0], mb.shape[0])
    pairs = pairs[np.argsort(pairs[:, 1], kind="stable")]
    # look the costs up again for the chosen pairs
    key = i * mb.shape[0] + j
    order = np.argsort(key)
    pos = np.searchsorted(key[order], pairs[:, 0] * mb.shape[0] + pairs[:, 1])
    return pairs.astype(np.int64), cost[order][pos]
