"""Map merging (paper section IV, eq. 10-13): transform, find duplicates, Kalman-fuse, add the
rest; a global map that remembers which robots each landmark came from; and a merger that keeps
only each follower's latest evidence."""

from mrslam.align.associate import AssociationConfig
from mrslam.align.refine import point_jacobian, transformed_covariances
from mrslam.merge.fusion import covariance_intersection, kalman_fuse
from mrslam.merge.global_map import (
    FollowerEntry,
    GlobalMap,
    LandmarkKind,
    MergeConfig,
    Outlier,
    equal_weight_intersection,
    merge_into,
    merge_maps,
)
from mrslam.merge.merger import MapMerger

__all__ = [
    "AssociationConfig",
    "FollowerEntry",
    "GlobalMap",
    "LandmarkKind",
    "MapMerger",
    "MergeConfig",
    "Outlier",
    "covariance_intersection",
    "equal_weight_intersection",
    "kalman_fuse",
    "merge_into",
    "merge_maps",
    "point_jacobian",
    "transformed_covariances",
]
