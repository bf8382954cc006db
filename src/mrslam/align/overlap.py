"""How many landmarks two maps share (paper section VI), from signatures or true ids.

The paper counts overlap from the landmarks' signatures (their width) before any alignment. Here a
landmark of ``m'`` and one of ``m`` are counted as the same landmark when they are mutual nearest
neighbours in signature space and closer than ``signature_threshold_m``; mutual nearest avoids
counting one landmark twice. ``components="width_z"`` (default) uses the full signature
``(width, z)``, ``"width"`` the paper's width only. Signatures of different landmarks can be
similar, so this count is an estimate: it grows with the map size even without true overlap
(about ``N * density * pi * threshold^2`` false matches for density of signatures per m^2).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from mrslam.align._checks import check_map
from mrslam.arrays import IntArray
from mrslam.config import InputModel, Pos
from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap


class OverlapConfig(InputModel):
    """Signature overlap rule.

    Attributes:
        signature_threshold_m: maximum signature distance of a shared landmark [m] (about three
            standard deviations of the signature difference for 0.05 m signature noise).
        components: ``"width_z"`` or ``"width"`` (the paper's).
    """

    signature_threshold_m: Pos = 0.15
    components: Literal["width_z", "width"] = "width_z"


def signature_matches(
    signatures_a: ArrayLike, signatures_b: ArrayLike, config: OverlapConfig = OverlapConfig()
) -> IntArray:
    """Mutual-nearest signature pairs closer than the threshold.

    Args:
        signatures_a: ``(Na, 2)`` signatures ``(width, z)`` [m].
        signatures_b: ``(Nb, 2)``.

    Returns:
        ``(K, 2)`` int64 rows ``(index in a, index in b)`` sorted by the index in ``b``.
    """
    sa = np.asarray(signatures_a, dtype=float).reshape(-1, 2)
    sb = np.asarray(signatures_b, dtype=float).reshape(-1, 2)
    if sa.shape[0] == 0 or sb.shape[0] == 0:
        return np.zeros((0, 2), np.int64)
    if config.components == "width":
        sa, sb = sa[:, :1], sb[:, :1]
    from scipy.spatial import cKDTree  # lazily (import cost)

    d_ba, nn_ba = cKDTree(sa).query(sb, k=1)
    _, nn_ab = cKDTree(sb).query(sa, k=1)
    jb = np.arange(sb.shape[0])
    ok = (nn_ab[nn_ba] == jb) & (d_ba < config.signature_threshold_m)
    return np.stack([nn_ba[ok], jb[ok]], axis=1).astype(np.int64)


def count_overlap(
    map_a: LandmarkMap, map_b: LandmarkMap, config: OverlapConfig = OverlapConfig()
) -> int:
    """Number of landmarks ``map_a`` and ``map_b`` share by signature (section VI)."""
    check_map(map_a, "map_a")
    check_map(map_b, "map_b")
    if not isinstance(config, OverlapConfig):
        raise InputError(f"config: expected OverlapConfig, got {type(config).__name__}")
    return int(signature_matches(map_a.signatures, map_b.signatures, config).shape[0])


def overlap_true(ids_a: ArrayLike, ids_b: ArrayLike) -> int:
    """Number of true landmark ids the two maps share (for evaluation under known ids)."""
    a = np.asarray(ids_a)
    b = np.asarray(ids_b)
    for name, arr in (("ids_a", a), ("ids_b", b)):
        if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
            if not (arr.size == 0 and arr.ndim == 1):
                raise InputError(
                    f"{name}: expected a 1-d integer array, got {arr.dtype} {arr.shape}"
                )
    return int(np.intersect1d(a, b).shape[0])
