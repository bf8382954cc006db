"""Landmark maps and single maps from a particle set (section V.A, eq. 14-15)."""

from mrslam.maps.landmark_map import LandmarkMap

__all__ = ["LandmarkMap"]
