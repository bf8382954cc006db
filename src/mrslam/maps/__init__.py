"""Landmark maps and single maps from a particle set (section V.A, eq. 14-15)."""

from mrslam.maps.combine import (
    CombineMethod,
    HandoffCovariance,
    combined_map,
    handoff_map,
    max_weight_map,
)
from mrslam.maps.landmark_map import LandmarkMap

__all__ = ["CombineMethod", "HandoffCovariance", "LandmarkMap", "combined_map", "handoff_map",
           "max_weight_map"]
