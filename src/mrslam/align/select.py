"""Choosing the alignment method (paper section VI, Fig. 3) and running it.

``strategy="paper"``: count the overlap by signature; ``overlap >= overlap_threshold`` selects
RANSAC data association, otherwise the inter-robot observation. If RANSAC is selected but fails,
the inter-robot observation is used instead (when a rendezvous is given); if the inter-robot
observation is selected but no rendezvous is given, RANSAC is tried. The reason says so.

``strategy="fused"`` (beyond the paper): run both methods when possible, test their consistency
and use the fused estimate, or the trusted one when they disagree (see
:mod:`mrslam.align.fusion`).

Every decision is logged with ``logging.getLogger(__name__)``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

from mrslam.align._checks import check_int, check_map
from mrslam.align.fusion import (
    Consistency,
    ConsistencyConfig,
    FusionConfig,
    check_consistency,
    fuse_alignments,
)
from mrslam.align.overlap import OverlapConfig, count_overlap
from mrslam.align.ransac import RansacConfig, ransac_align
from mrslam.align.rendezvous import Rendezvous, rendezvous_transform
from mrslam.align.result import AlignmentMethod, AlignmentResult
from mrslam.config import InputModel, NonNegInt
from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap

logger = logging.getLogger(__name__)

PaperMethod = Literal["data_association", "inter_robot"]


class SelectionConfig(InputModel):
    """Settings of :func:`align_maps`.

    Attributes:
        overlap_threshold: ``thr`` of Fig. 3 (landmarks shared by signature).
        strategy: ``"paper"`` (Fig. 3) or ``"fused"``.
        overlap: the signature overlap rule.
        ransac: RANSAC thresholds.
        fusion: fused-estimate settings.
        consistency: consistency test and trust rule.
    """

    overlap_threshold: NonNegInt = 10
    strategy: Literal["paper", "fused"] = "paper"
    overlap: OverlapConfig = OverlapConfig()
    ransac: RansacConfig = RansacConfig()
    fusion: FusionConfig = FusionConfig()
    consistency: ConsistencyConfig = ConsistencyConfig()


@dataclass(frozen=True)
class Selection:
    """What :func:`align_maps` decided and produced.

    Attributes:
        decision: the Fig. 3 choice from the overlap alone.
        method: the method of ``result`` (differs from ``decision`` after a fallback or fusion).
        overlap: landmarks shared by signature.
        threshold: ``thr`` used.
        reason: the explanation (also logged).
        result: the alignment (check ``result.success``).
        fallback: True when the selected method failed or was unavailable and another was used.
        consistency: the consistency test (``strategy="fused"`` with both methods available).
        ransac: the RANSAC alignment with ``config.ransac`` when the selection ran it (a
            caller that wants it too reuses it: it is seeded, the same every run), else None.
    """

    decision: PaperMethod
    method: AlignmentMethod
    overlap: int
    threshold: int
    reason: str
    result: AlignmentResult
    fallback: bool = False
    consistency: Consistency | None = None
    ransac: AlignmentResult | None = None


def choose_method(overlap: int, threshold: int = 10) -> PaperMethod:
    """Fig. 3: ``"data_association"`` if ``overlap >= threshold`` else ``"inter_robot"``."""
    check_int(overlap, "overlap", minimum=0)
    check_int(threshold, "threshold", minimum=0)
    return "data_association" if overlap >= threshold else "inter_robot"


def _paper(
    map_self: LandmarkMap,
    map_other: LandmarkMap,
    rendezvous: Rendezvous | None,
    decision: PaperMethod,
    head: str,
    config: SelectionConfig,
) -> tuple[AlignmentResult, str, bool]:
    """The Fig. 3 choice (``strategy="paper"``) and its fallbacks."""
    if decision == "data_association":
        res = ransac_align(map_self, map_other, config.ransac)
        if res.success:
            return res, f"{head}: map alignment using data association", False
        if rendezvous is None:
            return res, (f"{head}: data association selected but RANSAC failed ({res.reason}); "
                         "no rendezvous available to fall back on"), False
        rv = rendezvous_transform(rendezvous)
        return rv, (f"{head}: data association selected but RANSAC failed ({res.reason}); "
                    "fell back to the inter-robot observation"), True
    if rendezvous is not None:
        return rendezvous_transform(rendezvous), (
            f"{head}: map alignment using inter-robot observations"), False
    res = ransac_align(map_self, map_other, config.ransac)
    state = "succeeded" if res.success else f"failed ({res.reason})"
    return res, (f"{head}: inter-robot observation selected but no rendezvous measurement "
                 f"comes with this map (a map message between encounters); tried data "
                 f"association, which {state}"), True


def _fused(
    map_self: LandmarkMap,
    map_other: LandmarkMap,
    rendezvous: Rendezvous | None,
    decision: PaperMethod,
    overlap: int,
    head: str,
    config: SelectionConfig,
) -> tuple[AlignmentResult, str, bool, Consistency | None]:
    ransac = ransac_align(map_self, map_other, config.ransac)
    if rendezvous is None:
        state = "" if ransac.success else f" and RANSAC failed ({ransac.reason})"
        return ransac, f"{head}: no rendezvous available; data association only{state}", (
            decision != "data_association"), None
    rv = rendezvous_transform(rendezvous)
    if not ransac.success:
        return rv, f"{head}: RANSAC failed ({ransac.reason}); inter-robot observation only", (
            decision != "inter_robot"), None
    cons = check_consistency(ransac, rv, overlap, config.consistency)
    if cons.trusted == "fused":
        res = fuse_alignments(map_self, map_other, rv, ransac, config.fusion)
    elif cons.trusted == "data_association":
        res = ransac
    else:
        res = rv
    return res, f"{head}: {cons.reason}", False, cons


def align_maps(
    map_self: LandmarkMap,
    map_other: LandmarkMap,
    rendezvous: Rendezvous | None = None,
    config: SelectionConfig = SelectionConfig(),
) -> Selection:
    """Align ``map_other`` into ``map_self``'s frame with the method Fig. 3 selects.

    Args:
        map_self: the self (leader) map ``m``.
        map_other: the other (follower) map ``m'``.
        rendezvous: the inter-robot observation of this meeting, if any.
        config: thresholds, strategy and per-method settings.

    Returns:
        The :class:`Selection`; ``selection.result.T`` is ``T_self_other`` when successful.
    """
    check_map(map_self, "map_self")
    check_map(map_other, "map_other")
    if rendezvous is not None and not isinstance(rendezvous, Rendezvous):
        raise InputError(
            f"rendezvous: expected Rendezvous or None, got {type(rendezvous).__name__}"
        )
    if not isinstance(config, SelectionConfig):
        raise InputError(f"config: expected SelectionConfig, got {type(config).__name__}")
    overlap = count_overlap(map_self, map_other, config.overlap)
    thr = config.overlap_threshold
    decision = choose_method(overlap, thr)
    head = f"overlap {overlap} {'>=' if overlap >= thr else '<'} thr {thr}"
    consistency = None
    ransac: AlignmentResult | None = None
    if config.strategy == "paper":
        result, reason, fallback = _paper(map_self, map_other, rendezvous, decision, head, config)
        if decision == "data_association" or rendezvous is None:  # (_paper ran RANSAC)
            ransac = result if result.method == "data_association" else None
    else:
        result, reason, fallback, consistency = _fused(
            map_self, map_other, rendezvous, decision, overlap, head, config
        )
    # a warning when no transform came out, or when RANSAC failed and the inter-robot
    # observation stood in; a map message without a measurement aligned by data association
    # is the normal case between encounters (info)
    if not result.success or (fallback and decision == "data_association"):
        logger.warning("robot %d <- robot %d: %s", map_self.robot_id, map_other.robot_id, reason)
    else:
        logger.info("robot %d <- robot %d: %s", map_self.robot_id, map_other.robot_id, reason)
    return Selection(
        decision=decision,
        method=result.method,
        overlap=overlap,
        threshold=thr,
        reason=reason,
        result=result,
        fallback=fallback,
        consistency=consistency,
        ransac=ransac,
    )
