"""Landmark maps and single maps from a particle set (section V.A, eq. 14-15)."""

from mrslam.maps.combine import CombineMethod, combined_map, max_weight_map
from mrslam.maps.landmark_map import LandmarkMap

__all__ = ["CombineMethod", "LandmarkMap", "combined_map", "max_weight_map"]
