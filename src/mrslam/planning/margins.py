"""Landmark margins from uncertainty as a chance constraint.

A robot centre at estimated position ``p`` (error ``e_r ~ N(0, robot_cov)``) and a landmark at
estimated position ``m`` (error ``e_l ~ N(0, landmark_cov)``) collide when their true distance is
below ``R = width / 2 + robot radius``. Write ``d = |m - p|`` and ``n = (m - p) / d``; a collision
needs the relative error's component along ``-n`` to exceed ``d - R``, so

    P(collision) <= P(n . (e_l - e_r) < -(d - R)) = 1 - Phi((d - R) / sigma_n),
    sigma_n^2 = n^T (landmark_cov + robot_cov) n <= lambda_max(landmark_cov + robot_cov).

Keeping the robot centre outside the disc of radius

    R + z * sqrt(lambda_max(landmark_cov + robot_cov)),   z = Phi^-1(1 - p_max),

therefore bounds the collision probability with that landmark by ``p_max`` at every point of the
path (the half-plane bound of Blackmore et al., "Chance-constrained optimal path planning with
obstacles", IEEE T-RO 2011). ``tracking_margin_m`` is added for the controller's tracking error,
which the bound does not model.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np
from numpy.typing import ArrayLike

from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning.discs import Discs, max_std_m


def z_for_probability(collision_probability: float) -> float:
    """``Phi^-1(1 - p)``: standard deviations that bound a one-sided tail by ``p``."""
    p = float(collision_probability)
    if not (math.isfinite(p) and 0.0 < p < 0.5):
        raise InputError(f"collision probability must be in (0, 0.5), got {collision_probability}")
    return NormalDist().inv_cdf(1.0 - p)


def chance_discs(landmarks: LandmarkMap, robot_radius_m: float, collision_probability: float,
                 robot_cov_xy: ArrayLike | None = None, tracking_margin_m: float = 0.0) -> Discs:
    """Landmark discs that keep the per-landmark collision probability below a bound.

    Args:
        landmarks: the map (widths in signature column 0, position covariances).
        robot_radius_m: robot radius [m].
        collision_probability: the bound ``p_max`` per landmark, in ``(0, 0.5)``.
        robot_cov_xy: ``(2, 2)`` covariance of the robot's position estimate [m^2] (``None``: 0).
        tracking_margin_m: extra margin for the path tracker [m].

    Returns:
        Discs of radius ``width / 2 + robot + tracking margin + z sqrt(lambda_max)``.
    """
    if robot_radius_m < 0.0 or not math.isfinite(robot_radius_m):
        raise InputError(f"robot_radius_m must be finite and >= 0, got {robot_radius_m}")
    if tracking_margin_m < 0.0 or not math.isfinite(tracking_margin_m):
        raise InputError(f"tracking_margin_m must be finite and >= 0, got {tracking_margin_m}")
    z = z_for_probability(collision_probability)
    covs = np.asarray(landmarks.covs, dtype=float).reshape(-1, 2, 2)
    if robot_cov_xy is not None:
        rc = np.asarray(robot_cov_xy, dtype=float)
        if rc.shape != (2, 2) or not np.all(np.isfinite(rc)):
            raise InputError(f"robot_cov_xy must be a finite (2, 2), got shape {rc.shape}")
        covs = covs + 0.5 * (rc + rc.T)[None]
    widths = np.maximum(landmarks.signatures[:, 0], 0.0)
    radii = 0.5 * widths + robot_radius_m + tracking_margin_m
    if len(landmarks):
        radii = radii + z * max_std_m(covs)
    return Discs(centres=landmarks.means.copy(), radii=radii, ids=landmarks.ids.copy())
