"""Synthetic pairs of overlapping landmark maps with a known transform (tests and benchmarks)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.align._checks import check_int, check_positive, check_vector
from mrslam.geometry import inverse, transform_points
from mrslam.maps.landmark_map import LandmarkMap


@dataclass(frozen=True, eq=False)
class MapPair:
    """Two maps of one world and the truth behind them.

    Attributes:
        map_self: map ``m`` (frame of the self robot).
        map_other: map ``m'`` (frame of the other robot).
        T_self_other: ``(3,)`` the true transform ``T_m_m'``.
        shared: ``(K, 2)`` int64 true correspondences ``(index in m, index in m')``.
    """

    map_self: LandmarkMap
    map_other: LandmarkMap
    T_self_other: NDArray[np.float64]
    shared: NDArray[np.int64]


def make_map_pair(
    rng: np.random.Generator,
    n_shared: int,
    n_only_self: int = 0,
    n_only_other: int = 0,
    T_self_other: ArrayLike = (10.0, -5.0, 0.5),
    *,
    density_per_m2: float = 0.04,
    position_sigma_m: float = 0.05,
    signature_sigma_m: float = 0.05,
    width_range_m: tuple[float, float] = (0.2, 2.0),
    z_range_m: tuple[float, float] = (0.0, 3.0),
    self_robot_id: int = 1,
    other_robot_id: int = 2,
) -> MapPair:
    """Draw a world of landmarks, observe it into two maps and express the second in its frame.

    Landmarks lie uniformly in a square of side ``sqrt(N / density)`` (``N`` all landmarks), with
    signatures uniform in ``width_range_m x z_range_m``. Each map sees its landmarks with
    isotropic position noise ``position_sigma_m`` (stated as its covariance) and signature noise
    ``signature_sigma_m``. Ids are the true landmark indices, and map rows are shuffled.
    """
    check_int(n_shared, "n_shared", minimum=0)
    check_int(n_only_self, "n_only_self", minimum=0)
    check_int(n_only_other, "n_only_other", minimum=0)
    T = check_vector(T_self_other, (3,), "T_self_other")
    check_positive(density_per_m2, "density_per_m2")
    check_positive(position_sigma_m, "position_sigma_m")
    check_positive(signature_sigma_m, "signature_sigma_m", allow_zero=True)
    n = n_shared + n_only_self + n_only_other
    side = float(np.sqrt(max(n, 1) / density_per_m2))
    world = rng.uniform(0.0, side, size=(n, 2))
    sig = np.stack([rng.uniform(*width_range_m, n), rng.uniform(*z_range_m, n)], axis=1)
    ids = np.arange(n, dtype=np.int64)
    in_self = np.concatenate([ids[:n_shared], ids[n_shared : n_shared + n_only_self]])
    in_other = np.concatenate([ids[:n_shared], ids[n_shared + n_only_self :]])

    def observe(sel: NDArray[np.int64], pts_frame: NDArray[np.float64], robot: int) -> LandmarkMap:
        k = sel.shape[0]
        order = rng.permutation(k)
        sel = sel[order]
        means = pts_frame[sel] + position_sigma_m * rng.standard_normal((k, 2))
        sigs = sig[sel] + signature_sigma_m * rng.standard_normal((k, 2))
        covs = np.broadcast_to(position_sigma_m**2 * np.eye(2), (k, 2, 2)).copy()
        return LandmarkMap(ids=sel, means=means, covs=covs, signatures=sigs,
                           counts=np.ones(k, np.int64), robot_id=robot)

    # the world is map m's frame; map m' sees the world through T_m'_m = inverse(T_m_m')
    world_in_other = transform_points(inverse(T), world)
    m = observe(in_self, world, self_robot_id)
    mo = observe(in_other, world_in_other, other_robot_id)
    pos_m = {int(i): r for r, i in enumerate(m.ids)}
    shared = np.array(
        [(pos_m[int(i)], r) for r, i in enumerate(mo.ids) if int(i) in pos_m], dtype=np.int64
    ).reshape(-1, 2)
    return MapPair(map_self=m, map_other=mo, T_self_other=np.array(T), shared=shared)


def repeating_grid_pair(
    rng: np.random.Generator,
    *,
    T_self_other: ArrayLike = (7.0, -3.0, 0.6),
    spacing_m: float = 4.0,
    position_sigma_m: float = 0.02,
    other_ids: ArrayLike | None = None,
) -> MapPair:
    """Two maps of a 6 x 6 grid of identical landmarks (signatures all (1, 1)): ``m`` sees the
    whole grid, ``m'`` four columns of it (-1..2, one outside ``m``), in its own frame. Shifting
    by a column or two explains more landmarks (24) than the truth (18): RANSAC's best
    hypothesis is wrong and ambiguous, the case where robot-robot observations must decide.

    ``other_ids`` gives ``m'``'s landmark ids (default ``0..23``, the same numbers as ``m``'s
    first rows, which name different landmarks: ids are each robot's own). ``shared`` holds the
    true correspondences of the 18 grid points both maps see.
    """
    T = check_vector(T_self_other, (3,), "T_self_other")
    check_positive(spacing_m, "spacing_m")
    check_positive(position_sigma_m, "position_sigma_m")
    xs, ys = np.meshgrid(np.arange(6) * spacing_m, np.arange(6) * spacing_m)
    grid = np.stack([xs.ravel(), ys.ravel()], axis=1)
    xo, yo = np.meshgrid(np.arange(-1, 3) * spacing_m, np.arange(6) * spacing_m)
    seen = np.stack([xo.ravel(), yo.ravel()], axis=1)
    ids_o = (np.arange(seen.shape[0], dtype=np.int64) if other_ids is None
             else np.asarray(other_ids, dtype=np.int64).reshape(-1))
    if ids_o.shape != (seen.shape[0],):
        raise ValueError(f"other_ids: needs {seen.shape[0]} ids, got {ids_o.shape[0]}")

    def as_map(means: NDArray[np.float64], ids: NDArray[np.int64], robot: int) -> LandmarkMap:
        k = means.shape[0]
        return LandmarkMap(ids=ids, means=means,
                           covs=np.broadcast_to(position_sigma_m**2 * np.eye(2), (k, 2, 2)).copy(),
                           signatures=np.ones((k, 2)), counts=np.ones(k, np.int64),
                           robot_id=robot)

    m = as_map(grid + position_sigma_m * rng.standard_normal(grid.shape),
               np.arange(grid.shape[0], dtype=np.int64), 1)
    mo = as_map(transform_points(inverse(T), seen) + position_sigma_m
                * rng.standard_normal(seen.shape), ids_o, 2)
    key = {(round(p[0] / spacing_m), round(p[1] / spacing_m)): r for r, p in enumerate(grid)}
    shared = np.array([(key[(round(p[0] / spacing_m), round(p[1] / spacing_m))], r)
                       for r, p in enumerate(seen)
                       if (round(p[0] / spacing_m), round(p[1] / spacing_m)) in key],
                      dtype=np.int64).reshape(-1, 2)
    return MapPair(map_self=m, map_other=mo, T_self_other=np.array(T), shared=shared)
