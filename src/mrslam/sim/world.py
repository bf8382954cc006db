"""Worlds of point landmarks with signatures, loaded or generated."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.config import GeneratorConfig, SignatureConfig
from mrslam.errors import InputError
from mrslam.events import World


def world_from_arrays(xy: ArrayLike, rng: np.random.Generator, signature: SignatureConfig,
                      z: ArrayLike | None = None, width: ArrayLike | None = None) -> World:
    """A world from positions, drawing the missing signatures from ``signature``."""
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    if n == 0:
        raise InputError("a world needs at least one landmark")
    w = (rng.uniform(signature.width_min_m, signature.width_max_m, n) if width is None
         else np.asarray(width, dtype=float))
    zz = (rng.uniform(signature.z_min_m, signature.z_max_m, n) if z is None
          else np.asarray(z, dtype=float))
    return World(ids=np.arange(n, dtype=np.int64), xy=p, z=zz, width=w)


def _polyline_points(path: FloatArray, s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Points at arc lengths ``s`` along ``path`` and the unit tangents there."""
    seg = np.diff(path, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - cum[i]) / np.where(seg_len[i] > 0, seg_len[i], 1.0)
    tangent = seg[i] / np.where(seg_len[i] > 0, seg_len[i], 1.0)[:, None]
    return path[i] + t[:, None] * seg[i], tangent


def generate_landmarks(cfg: GeneratorConfig, rng: np.random.Generator,
                       default_path: ArrayLike | None = None) -> FloatArray:
    """Landmark positions ``(count, 2)`` [m] as ``cfg`` describes.

    ``gradual_crowding`` places landmarks within ``corridor_m`` of a polyline with density
    proportional to ``(s / L) ** power`` along it (arc length ``s``, total ``L``): sparse at the
    start, crowded at the end, as the paper's section VI.A world.
    """
    n = cfg.count
    if cfg.kind == "uniform":
        assert cfg.bounds_m is not None
        x0, x1, y0, y1 = cfg.bounds_m
        pts = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
    elif cfg.kind == "clustered":
        assert cfg.bounds_m is not None
        x0, x1, y0, y1 = cfg.bounds_m
        centres = np.column_stack([rng.uniform(x0, x1, cfg.clusters),
                                   rng.uniform(y0, y1, cfg.clusters)])
        which = rng.integers(0, cfg.clusters, n)
        pts = centres[which] + rng.normal(0.0, cfg.cluster_std_m, (n, 2))
    else:
        path_src = cfg.path_m if cfg.path_m is not None else default_path
        if path_src is None:
            raise InputError("gradual_crowding needs path_m or a robot route to follow")
        path = np.asarray(path_src, dtype=float).reshape(-1, 2)
        if len(path) < 2:
            raise InputError("gradual_crowding needs a path of at least two points")
        L = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        # inverse CDF of a density proportional to (s/L)^p
        s = L * rng.random(n) ** (1.0 / (cfg.power + 1.0))
        base, tangent = _polyline_points(path, s)
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        offset = rng.uniform(-cfg.corridor_m, cfg.corridor_m, n)
        pts = base + offset[:, None] * normal
    if cfg.min_separation_m > 0:
        pts = _thin(pts, cfg.min_separation_m)
    return pts


def _thin(pts: FloatArray, min_sep: float) -> FloatArray:
    """Drop points closer than ``min_sep`` to an earlier kept point (greedy, in order)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(pts)
    keep = np.ones(len(pts), bool)
    for i, j in sorted(tree.query_pairs(min_sep)):
        if keep[i] and keep[j]:
            keep[j] = False
    return pts[keep]
