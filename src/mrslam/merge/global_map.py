"""The global map in the leader's frame, with the robots each landmark came from (eq. 10-13).

Merging a follower map ``m'`` into the global map under ``T_leader_follower``:

1. transform means ``p = R p' + d`` (eq. 10) and covariances ``R S' R^T`` (eq. 11 corrected),
   optionally inflated by the transform's own uncertainty ``J_T cov_T J_T^T`` (beyond the paper;
   first order, transform and landmark errors independent, and the correlation the shared
   transform induces between landmarks is neglected);
2. find duplicates one-to-one (:func:`mrslam.align.associate_landmarks`: Euclidean or Mahalanobis
   gate plus signature compatibility); with ``match_ids`` (known association: every robot's
   landmark ids are the true ids) the duplicates are the same-id landmarks, so a landmark is
   never duplicated (the transform is checked before it is merged); each same-id pair is gated
   first: when the two estimates disagree beyond their covariances (``d^2 = r^T (S_g + S_f)^-1 r
   > chi2_2(outlier_gate_probability)`` and ``|r| > outlier_distance_m``, the rule of the
   transform check, :mod:`mrslam.align.verify`) the follower's landmark is an *outlier*: it is
   neither fused nor added, and is recorded in :attr:`GlobalMap.outliers`;
3. fuse duplicates with the Kalman update (eq. 12-13); their signatures become the
   count-weighted mean and their counts add up;
4. append the remaining follower landmarks as new landmarks.

Global landmark ids are ``0..N-1`` in creation order (leader landmarks first, in the leader's
order, then each follower's new landmarks in its order); ``sources`` keeps each global landmark's
local ids per robot.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from mrslam.align._checks import check_covariance, check_map, check_vector
from mrslam.align.associate import AssociationConfig, associate_landmarks
from mrslam.align.refine import gauss_newton_align, transformed_covariances
from mrslam.arrays import FloatArray, IntArray
from mrslam.config import InputModel, NonNeg, Probability
from mrslam.errors import InputError, MergeError
from mrslam.geometry import transform_points
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.merge.fusion import covariance_intersection, fusion_gains, kalman_fuse

LandmarkKind = Literal["leader_only", "follower_only", "fused"]


class MergeConfig(InputModel):
    """How follower maps are merged.

    Attributes:
        association: duplicate detection (gate, signature compatibility, one-to-one rule).
        inflate_transform_uncertainty: add ``J_T cov_T J_T^T`` to the transformed covariances when
            a transform covariance is given.
        match_ids: duplicates are the landmarks with the same local id (known association),
            gated by ``outlier_gate_probability`` and ``outlier_distance_m``; ``association``
            is then not used.
        outlier_gate_probability: chi-square(2) probability of the same-id gate (None: no
            gate, every same-id pair is fused whatever its distance).
        outlier_distance_m: a same-id pair closer than this is never an outlier [m] (the
            transform check's support distance: particle-filter maps are often overconfident).
        fusion: ``"kalman"`` (eq. 12-13: the maps taken as independent) or
            ``"covariance_intersection"`` (consistent whatever their correlation:
            :func:`~mrslam.merge.fusion.covariance_intersection`).
    """

    association: AssociationConfig = AssociationConfig()
    inflate_transform_uncertainty: bool = True
    match_ids: bool = False
    outlier_gate_probability: Probability | None = 0.999
    outlier_distance_m: NonNeg = 1.0
    fusion: Literal["kalman", "covariance_intersection"] = "kalman"


@dataclass(frozen=True)
class Outlier:
    """A follower landmark that disagreed with its same-id global landmark (not fused).

    Attributes:
        robot_id, local_id: the follower and its landmark's id.
        global_index: the global landmark it disagreed with.
        distance_m: ``|r|`` between the two estimates [m].
        d2: the squared Mahalanobis distance ``r^T (S_g + S_f)^-1 r``.
    """

    robot_id: int
    local_id: int
    global_index: int
    distance_m: float
    d2: float


@dataclass(frozen=True, eq=False)
class GlobalMap:
    """A merged map in the leader's frame.

    Attributes:
        map: the landmarks (``robot_id`` = the leader's id; ids ``0..N-1``).
        sources: per global landmark, a read-only mapping ``robot_id -> local landmark id``.
        leader_id: the leader's robot id.
        outliers: the follower landmarks refused by the same-id gate, in merge order.
    """

    map: LandmarkMap
    sources: tuple[Mapping[int, int], ...]
    leader_id: int
    outliers: tuple[Outlier, ...] = ()

    def __post_init__(self) -> None:
        if len(self.sources) != len(self.map):
            raise InputError(
                f"GlobalMap.sources: {len(self.sources)} entries for {len(self.map)} landmarks"
            )
        frozen = tuple(MappingProxyType(dict(s)) for s in self.sources)
        object.__setattr__(self, "sources", frozen)

    def __len__(self) -> int:
        return len(self.map)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GlobalMap):
            return NotImplemented
        return (
            self.leader_id == other.leader_id
            and self.map == other.map
            and [dict(s) for s in self.sources] == [dict(s) for s in other.sources]
        )

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def from_leader(cls, leader: LandmarkMap) -> GlobalMap:
        """The leader's map alone, renumbered ``0..N-1``."""
        check_map(leader, "leader")
        n = len(leader)
        m = LandmarkMap(
            ids=np.arange(n, dtype=np.int64), means=leader.means, covs=leader.covs,
            signatures=leader.signatures, counts=leader.counts, robot_id=leader.robot_id,
            shape_covs=leader.shape_covs,
        )
        src = tuple({leader.robot_id: int(i)} for i in leader.ids)
        return cls(map=m, sources=src, leader_id=leader.robot_id)

    @property
    def robots(self) -> tuple[int, ...]:
        """Sorted ids of every robot contributing a landmark."""
        return tuple(sorted({r for s in self.sources for r in s}))

    def kind(self, index: int) -> LandmarkKind:
        """``"fused"`` (two or more robots), ``"leader_only"`` or ``"follower_only"``."""
        src = self.sources[index]
        if len(src) >= 2:
            return "fused"
        return "leader_only" if self.leader_id in src else "follower_only"

    def kinds(self) -> tuple[LandmarkKind, ...]:
        """:meth:`kind` of every landmark."""
        return tuple(self.kind(i) for i in range(len(self)))

    def local_ids(self, robot_id: int) -> IntArray:
        """``(N,)`` each global landmark's local id in ``robot_id``'s map, ``-1`` where absent."""
        return np.array([s.get(robot_id, -1) for s in self.sources], dtype=np.int64)


def _check_transform(
    T_leader_follower: ArrayLike, cov_T: ArrayLike | None
) -> tuple[FloatArray, FloatArray | None]:
    T = check_vector(T_leader_follower, (3,), "T_leader_follower")
    C = None if cov_T is None else check_covariance(cov_T, 3, "cov_T")
    return T, C


def merge_into(
    global_map: GlobalMap,
    follower: LandmarkMap,
    T_leader_follower: ArrayLike,
    cov_T: ArrayLike | None = None,
    config: MergeConfig = MergeConfig(),
) -> GlobalMap:
    """Merge one follower map into a global map (eq. 10-13); returns a new :class:`GlobalMap`.

    Args:
        global_map: the current global map (leader frame).
        follower: the follower's map in its own frame.
        T_leader_follower: ``(3,)`` transform from the follower's frame into the leader's.
        cov_T: ``(3, 3)`` covariance of the transform, or None.
        config: duplicate detection and covariance inflation.

    Raises:
        InputError: bad shapes, NaN/inf, non-PSD ``cov_T``.
        MergeError: the follower's robot already contributes to ``global_map`` (merging it again
            would count its evidence twice; use :class:`MapMerger` to replace a follower map).
    """
    if not isinstance(global_map, GlobalMap):
        raise InputError(f"global_map: expected GlobalMap, got {type(global_map).__name__}")
    check_map(follower, "follower")
    if not isinstance(config, MergeConfig):
        raise InputError(f"config: expected MergeConfig, got {type(config).__name__}")
    T, C = _check_transform(T_leader_follower, cov_T)
    rid = follower.robot_id
    if rid == global_map.leader_id or rid in global_map.robots:
        raise MergeError(
            f"follower: robot {rid} already contributes to the global map; merging it again would "
            "count its evidence twice"
        )
    g = global_map.map
    means_f = transform_points(T, follower.means)
    covs_f = transformed_covariances(
        T, follower.means, follower.covs, C if config.inflate_transform_uncertainty else None
    )
    outliers: tuple[Outlier, ...] = ()
    if config.match_ids:
        pairs = _same_id_pairs(global_map, follower)
        pairs, outliers = _gate_pairs(pairs, g, means_f, covs_f, follower, config)
    else:
        pairs, _ = associate_landmarks(g.means, g.covs, g.signatures, means_f, covs_f,
                                       follower.signatures, config.association)
    means = g.means.copy()
    covs = g.covs.copy()
    sigs = g.signatures.copy()
    counts = g.counts.copy()
    sources = [dict(s) for s in global_map.sources]
    shape, shape_f = _shape_parts(g, follower, T, pairs)
    fuse = kalman_fuse if config.fusion == "kalman" else covariance_intersection
    if pairs.shape[0]:
        gi, fj = pairs[:, 0], pairs[:, 1]
        means[gi], covs[gi] = fuse(g.means[gi], g.covs[gi], means_f[fj], covs_f[fj])
        if shape is not None and shape_f is not None:
            # the shape errors go into the fused mean with the gains of the means' fusion
            A, B = fusion_gains(g.covs[gi], covs_f[fj], config.fusion)
            shape[gi] = (A @ shape[gi] @ np.swapaxes(A, 1, 2)
                         + B @ shape_f[fj] @ np.swapaxes(B, 1, 2))
        wg = g.counts[gi].astype(float)[:, None]
        wf = follower.counts[fj].astype(float)[:, None]
        tot = np.where(wg + wf > 0, wg + wf, 1.0)
        w_g = np.where(wg + wf > 0, wg / tot, 0.5)
        sigs[gi] = w_g * g.signatures[gi] + (1.0 - w_g) * follower.signatures[fj]
        counts[gi] = g.counts[gi] + follower.counts[fj]
        for a, b in zip(gi.tolist(), fj.tolist(), strict=True):
            sources[a][rid] = int(follower.ids[b])
    new = np.ones(len(follower), bool)
    new[pairs[:, 1]] = False
    if outliers:
        new[[int(np.flatnonzero(follower.ids == o.local_id)[0]) for o in outliers]] = False
    nn = int(new.sum())
    merged = LandmarkMap(
        ids=np.arange(len(g) + nn, dtype=np.int64),
        means=np.concatenate([means, means_f[new]]),
        covs=np.concatenate([covs, covs_f[new]]),
        signatures=np.concatenate([sigs, follower.signatures[new]]),
        counts=np.concatenate([counts, follower.counts[new]]),
        robot_id=g.robot_id,
        shape_covs=(None if shape is None or shape_f is None
                    else np.concatenate([shape, shape_f[new]])),
    )
    sources.extend({rid: int(i)} for i in follower.ids[new])
    return GlobalMap(map=merged, sources=tuple(sources), leader_id=global_map.leader_id,
                     outliers=global_map.outliers + outliers)


def _gate_pairs(pairs: IntArray, g: LandmarkMap, means_f: FloatArray, covs_f: FloatArray,
                follower: LandmarkMap, config: MergeConfig
                ) -> tuple[IntArray, tuple[Outlier, ...]]:
    """The same-id ``pairs`` that pass the gate (module docstring, step 2), and the outliers."""
    if config.outlier_gate_probability is None or pairs.shape[0] == 0:
        return pairs, ()
    from scipy.stats import chi2

    gi, fj = pairs[:, 0], pairs[:, 1]
    r = g.means[gi] - means_f[fj]
    S = g.covs[gi] + covs_f[fj]
    d2 = np.einsum("ni,ni->n", r, np.linalg.solve(S, r[..., None])[..., 0])
    dist = np.sqrt(np.einsum("ni,ni->n", r, r))
    bad = (d2 > float(chi2.ppf(config.outlier_gate_probability, 2))) & (
        dist > config.outlier_distance_m)
    out = tuple(Outlier(follower.robot_id, int(follower.ids[j]), int(i), float(dd), float(m))
                for i, j, dd, m in zip(gi[bad], fj[bad], dist[bad], d2[bad], strict=True))
    return pairs[~bad], out


def _shape_parts(g: LandmarkMap, follower: LandmarkMap, T: FloatArray,
                 pairs: IntArray) -> tuple[FloatArray | None, FloatArray | None]:
    """The global map's shape covariances (a copy) and the follower's in the leader's frame,
    None where a map has none (:attr:`LandmarkMap.shape_covs`).

    Where the follower's map sits relative to the leader's is part of the merged map's shape:
    the follower's landmarks carry the transform's uncertainty on shape, the Gauss-Newton
    covariance of ``T`` over the duplicate ``pairs`` ``(global, follower)`` with both maps'
    shape covariances, scaled up by their misfit ``chi2 / (2K - 3)`` when above 1 (with fewer
    than two pairs, none). The entry's own ``cov_T`` is in the leader's frame, with the maps'
    drift: metres where the placement is known to centimetres."""
    if g.shape_covs is None or follower.shape_covs is None:
        return None, None
    C_shape = None
    if pairs.shape[0] >= 2:
        gi, fj = pairs[:, 0], pairs[:, 1]
        sol = gauss_newton_align(g.means[gi], g.shape_covs[gi], follower.means[fj],
                                 follower.shape_covs[fj], T, iterations=0, huber_k=None)
        dof = 2 * pairs.shape[0] - 3
        scale = max(1.0, sol.chi2 / dof) if dof > 0 else 1.0
        C_shape = sol.cov * scale if np.all(np.isfinite(sol.cov)) else None
    return g.shape_covs.copy(), transformed_covariances(T, follower.means, follower.shape_covs,
                                                        C_shape)


def _same_id_pairs(global_map: GlobalMap, follower: LandmarkMap) -> IntArray:
    """``(K, 2)`` (global index, follower index) of the landmarks sharing a local id."""
    index: dict[int, int] = {}
    for gi, src in enumerate(global_map.sources):
        for local in src.values():
            index.setdefault(int(local), gi)
    pairs = [(index[int(i)], j) for j, i in enumerate(follower.ids.tolist()) if int(i) in index]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class FollowerEntry:
    """A follower's latest map and the latest transform into the leader's frame.

    Attributes:
        map: the follower's map (its own frame).
        T_leader_follower: ``(3,)`` transform.
        cov_T: ``(3, 3)`` covariance of the transform or None.
    """

    map: LandmarkMap
    T_leader_follower: FloatArray
    cov_T: FloatArray | None = None

    def __post_init__(self) -> None:
        check_map(self.map, "follower")
        T, C = _check_transform(self.T_leader_follower, self.cov_T)
        object.__setattr__(self, "T_leader_follower", T)
        object.__setattr__(self, "cov_T", C)


def merge_maps(
    leader: LandmarkMap,
    followers: Mapping[int, FollowerEntry],
    config: MergeConfig = MergeConfig(),
) -> GlobalMap:
    """The global map: the leader's map combined with every follower's entry, by robot id.

    Args:
        leader: the leader's map (defines the frame).
        followers: ``robot_id -> FollowerEntry``; merged in increasing robot id.
        config: merging settings.

    Raises:
        InputError: a key differs from its map's ``robot_id`` or equals the leader's id.
    """
    check_map(leader, "leader")
    gm = GlobalMap.from_leader(leader)
    for rid in sorted(followers):
        entry = followers[rid]
        if not isinstance(entry, FollowerEntry):
            raise InputError(
                f"followers[{rid}]: expected FollowerEntry, got {type(entry).__name__}"
            )
        if entry.map.robot_id != rid:
            raise InputError(f"followers[{rid}]: map has robot_id {entry.map.robot_id}")
        if rid == leader.robot_id:
            raise InputError(f"followers[{rid}]: robot {rid} is the leader")
        gm = merge_into(gm, entry.map, entry.T_leader_follower, entry.cov_T, config)
    return gm


def equal_weight_intersection(global_map: GlobalMap) -> GlobalMap:
    """The global map with covariance intersection's equal weights in place of the Kalman
    product: each landmark's covariance times the number of robots it was fused from.

    The Kalman fusion (eq. 12-13) of ``n`` maps is the information sum
    ``S^-1 = sum_i S_i^-1`` (order-independent); covariance intersection with weights ``1/n``
    has the same mean and ``S^-1 = sum_i S_i^-1 / n``, i.e. ``n S``. It stays consistent
    whatever the correlation between the robots' maps (a transform fitted to the same maps,
    measurement biases the robots share), where the Kalman product is consistent only if they
    are independent. Unlike the determinant-optimal weights of
    :func:`~mrslam.merge.fusion.covariance_intersection`, which tend to pick one map, it keeps
    the averaging of every map's mean.
    """
    n = np.array([max(len(s), 1) for s in global_map.sources], dtype=float)
    m = global_map.map
    out = LandmarkMap(ids=m.ids, means=m.means, covs=m.covs * n[:, None, None],
                      signatures=m.signatures, counts=m.counts, robot_id=m.robot_id,
                      meta=dict(m.meta),
                      shape_covs=None if m.shape_covs is None else m.shape_covs * n[:, None, None])
    return GlobalMap(map=out, sources=global_map.sources, leader_id=global_map.leader_id,
                     outliers=global_map.outliers)
