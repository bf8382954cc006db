"""A robot's landmark map: what a follower sends and what the leader merges."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.errors import InputError
from mrslam.geometry import transform_covariances, transform_points


def _is_pd(covs: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Positive definiteness of symmetric 2x2 matrices, ``(N, 2, 2) -> (N,)``."""
    a, b, c, d = covs[:, 0, 0], covs[:, 0, 1], covs[:, 1, 0], covs[:, 1, 1]
    sym = np.abs(b - c) <= 1e-9 * (1.0 + np.abs(a) + np.abs(d))
    return sym & (a > 0.0) & (a * d - b * c > 0.0)


@dataclass(frozen=True, eq=False)
class LandmarkMap:
    """Landmarks in one frame.

    Attributes:
        ids: ``(N,)`` int64 landmark ids (true ids under known association, creation tags
            otherwise); unique.
        means: ``(N, 2)`` positions [m] in the map's frame.
        covs: ``(N, 2, 2)`` position covariances [m^2], symmetric positive definite.
        signatures: ``(N, 2)`` estimated (width [m], z [m]) of each landmark.
        counts: ``(N,)`` int64 number of observations behind each landmark.
        robot_id: the robot whose frame the map lives in (0 if none).
        shape_covs: ``(N, 2, 2)`` or None: the covariances with the frame's gauge removed (the
            2x2 blocks of ``P Sigma P^T``, ``Sigma`` the landmarks' joint covariance and ``P``
            the projection that removes the least-squares rigid motion of the whole map, see
            :func:`mrslam.maps.shape.gauge_free_covariances`): how well the map knows its own
            shape, what an SE(2) fit onto other landmarks can test. ``covs`` is what the
            map's own frame claims (it carries the drift common to every landmark). None when
            the estimator cannot tell the two apart; users then fall back on ``covs``.
    """

    ids: NDArray[np.int64]
    means: NDArray[np.float64]
    covs: NDArray[np.float64]
    signatures: NDArray[np.float64]
    counts: NDArray[np.int64]
    robot_id: int = 0
    meta: dict[str, object] = field(default_factory=dict)
    shape_covs: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        n = ids.shape[0]
        means = _as_float(self.means, (n, 2), "means")
        covs = _as_float(self.covs, (n, 2, 2), "covs")
        sigs = _as_float(self.signatures, (n, 2), "signatures")
        counts = np.asarray(self.counts, dtype=np.int64).reshape(-1)
        if counts.shape != (n,):
            raise InputError(f"LandmarkMap.counts: expected shape ({n},), got {counts.shape}")
        if len(np.unique(ids)) != n:
            raise InputError("LandmarkMap.ids: ids must be unique")
        if n and not np.all(_is_pd(covs)):
            bad = int(np.flatnonzero(~_is_pd(covs))[0])
            raise InputError(
                f"LandmarkMap.covs: covariance of landmark id {int(ids[bad])} is not symmetric "
                "positive definite"
            )
        arrays = [("ids", ids), ("means", means), ("covs", covs), ("signatures", sigs),
                  ("counts", counts)]
        if self.shape_covs is not None:
            shape = _as_float(self.shape_covs, (n, 2, 2), "shape_covs")
            if n and not np.all(_is_pd(shape)):
                bad = int(np.flatnonzero(~_is_pd(shape))[0])
                raise InputError(f"LandmarkMap.shape_covs: covariance of landmark id "
                                 f"{int(ids[bad])} is not symmetric positive definite")
            arrays.append(("shape_covs", shape))
        for name, arr in arrays:
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LandmarkMap):
            return NotImplemented
        return (
            self.robot_id == other.robot_id
            and np.array_equal(self.ids, other.ids)
            and np.array_equal(self.means, other.means)
            and np.array_equal(self.covs, other.covs)
            and np.array_equal(self.signatures, other.signatures)
            and np.array_equal(self.counts, other.counts)
        )

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def empty(cls, robot_id: int = 0) -> LandmarkMap:
        return cls(
            ids=np.zeros(0, np.int64),
            means=np.zeros((0, 2)),
            covs=np.zeros((0, 2, 2)),
            signatures=np.zeros((0, 2)),
            counts=np.zeros(0, np.int64),
            robot_id=robot_id,
        )

    def transformed(self, T_a_b: ArrayLike, robot_id: int | None = None) -> LandmarkMap:
        """The map moved into frame ``a`` by ``T_a_b`` (eq. 10-11, corrected)."""
        return LandmarkMap(
            ids=self.ids,
            means=transform_points(T_a_b, self.means),
            covs=transform_covariances(T_a_b, self.covs),
            signatures=self.signatures,
            counts=self.counts,
            robot_id=self.robot_id if robot_id is None else robot_id,
            meta=dict(self.meta),
            shape_covs=None if self.shape_covs is None else transform_covariances(
                T_a_b, self.shape_covs),
        )

    def subset(self, mask_or_index: ArrayLike) -> LandmarkMap:
        """The landmarks selected by a boolean mask or an index array."""
        sel = np.asarray(mask_or_index)
        return LandmarkMap(
            ids=self.ids[sel],
            means=self.means[sel],
            covs=self.covs[sel],
            signatures=self.signatures[sel],
            counts=self.counts[sel],
            robot_id=self.robot_id,
            meta=dict(self.meta),
            shape_covs=None if self.shape_covs is None else self.shape_covs[sel],
        )

    def with_shape_covs(self, shape_covs: ArrayLike | None) -> LandmarkMap:
        """The same map with ``shape_covs`` set (None: removed)."""
        return LandmarkMap(ids=self.ids, means=self.means, covs=self.covs,
                           signatures=self.signatures, counts=self.counts,
                           robot_id=self.robot_id, meta=dict(self.meta),
                           shape_covs=None if shape_covs is None else np.asarray(shape_covs))

    @property
    def fit_covs(self) -> NDArray[np.float64]:
        """The covariances an SE(2) fit of this map should weight by: ``shape_covs`` when the
        map has them, else ``covs``."""
        return self.covs if self.shape_covs is None else self.shape_covs


def _as_float(value: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"LandmarkMap.{name}: not numeric ({exc})") from None
    if shape[0] == 0 and arr.size == 0:
        arr = arr.reshape(shape)
    if arr.shape != shape:
        raise InputError(f"LandmarkMap.{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"LandmarkMap.{name}: contains NaN or infinite values")
    return arr
