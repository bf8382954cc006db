"""Map alignment: RANSAC data association (III.A), inter-robot observations (III.B), overlap and
method selection (VI, Fig. 3), and a fused estimate with a consistency test (beyond the paper).

Every transform is ``T_self_other = (dx, dy, theta)`` mapping points of the other map ``m'`` into
the self map ``m``: ``p_m = R(theta) p_m' + d`` (NOTES.md).
"""

from mrslam.align.associate import AssociationConfig, associate_landmarks
from mrslam.align.fusion import (
    Consistency,
    ConsistencyConfig,
    FusionConfig,
    check_consistency,
    fuse_alignments,
    ransac_reliability,
)
from mrslam.align.overlap import OverlapConfig, count_overlap, overlap_true, signature_matches
from mrslam.align.ransac import (
    RansacConfig,
    candidate_correspondences,
    pair_hypotheses,
    ransac_align,
    score_hypotheses,
)
from mrslam.align.refine import (
    GaussNewtonSolution,
    gauss_newton_align,
    point_jacobian,
    transformed_covariances,
)
from mrslam.align.rendezvous import (
    Z_FIELDS,
    Rendezvous,
    RendezvousObservation,
    observe_rendezvous,
    rendezvous_jacobian,
    rendezvous_model,
    rendezvous_transform,
)
from mrslam.align.result import AlignmentMethod, AlignmentResult
from mrslam.align.select import Selection, SelectionConfig, align_maps, choose_method
from mrslam.align.synthetic import MapPair, make_map_pair

__all__ = [
    "Z_FIELDS",
    "AlignmentMethod",
    "AlignmentResult",
    "AssociationConfig",
    "Consistency",
    "ConsistencyConfig",
    "FusionConfig",
    "GaussNewtonSolution",
    "MapPair",
    "OverlapConfig",
    "RansacConfig",
    "Rendezvous",
    "RendezvousObservation",
    "Selection",
    "SelectionConfig",
    "align_maps",
    "associate_landmarks",
    "candidate_correspondences",
    "check_consistency",
    "choose_method",
    "count_overlap",
    "fuse_alignments",
    "gauss_newton_align",
    "make_map_pair",
    "observe_rendezvous",
    "overlap_true",
    "pair_hypotheses",
    "point_jacobian",
    "ransac_align",
    "ransac_reliability",
    "rendezvous_jacobian",
    "rendezvous_model",
    "rendezvous_transform",
    "score_hypotheses",
    "signature_matches",
    "transformed_covariances",
]
