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

Margins relative to the robot (closed loop): a landmark the robot has observed also has an
estimate of its position *relative to the robot* (:class:`RelativeEstimates`, from
:class:`~mrslam.planning.relative.RelativeLandmarks`), whose covariance is the covariance of
``e_l - e_r`` itself, free of the map's common-mode error. :func:`select_relative` uses it in
place of ``(map mean, landmark_cov + robot_cov)`` when its largest eigenvalue is the smaller of
the two; either pair bounds the collision probability by ``p_max`` on its own, so the choice per
landmark keeps the bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning.discs import Discs, max_std_m


@dataclass(frozen=True, eq=False)
class RelativeEstimates:
    """Landmarks estimated relative to the robot, expressed in the map's frame.

    Attributes:
        rows: ``(K,)`` map rows of the landmarks.
        means: ``(K, 2)`` their positions in the map's frame through the robot's estimate [m].
        covs: ``(K, 2, 2)`` covariances of the landmark's position relative to the robot [m^2].
    """

    rows: NDArray[np.int64]
    means: FloatArray
    covs: FloatArray


def relative_is_tighter(map_covs: FloatArray, relative: RelativeEstimates
                        ) -> NDArray[np.bool_]:
    """Per row of ``relative``, whether its covariance has a smaller largest eigenvalue than the
    map's ``map_covs[row]`` (``(N, 2, 2)``, the robot's covariance already added)."""
    rows = np.asarray(relative.rows, dtype=np.int64)
    if np.any((rows < 0) | (rows >= map_covs.shape[0])):
        raise InputError(f"relative: rows must index the map's {map_covs.shape[0]} landmarks")
    return np.asarray(max_std_m(relative.covs) < max_std_m(map_covs[rows]), dtype=bool)


def select_relative(landmarks: LandmarkMap, robot_cov_xy: ArrayLike | None = None,
                    relative: RelativeEstimates | None = None
                    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Per landmark, the centre and the covariance of its position relative to the robot.

    Returns ``(centres (N, 2), covs (N, 2, 2), relative_used (N,))``: the map mean with
    ``landmark_cov + robot_cov``, or, for a row of ``relative`` whose covariance has the smaller
    largest eigenvalue, the relative estimate.
    """
    centres = np.asarray(landmarks.means, dtype=float).reshape(-1, 2).copy()
    covs = np.asarray(landmarks.covs, dtype=float).reshape(-1, 2, 2).copy()
    if robot_cov_xy is not None:
        rc = np.asarray(robot_cov_xy, dtype=float)
        if rc.shape != (2, 2) or not np.all(np.isfinite(rc)):
            raise InputError(f"robot_cov_xy must be a finite (2, 2), got shape {rc.shape}")
        covs = covs + 0.5 * (rc + rc.T)[None]
    used = np.zeros(centres.shape[0], dtype=bool)
    if relative is not None and relative.rows.size:
        better = relative_is_tighter(covs, relative)
        r = relative.rows[better]
        centres[r] = relative.means[better]
        covs[r] = relative.covs[better]
        used[r] = True
    return centres, covs, used


def z_for_probability(collision_probability: float) -> float:
    """``Phi^-1(1 - p)``: standard deviations that bound a one-sided tail by ``p``."""
    p = float(collision_probability)
    if not (math.isfinite(p) and 0.0 < p < 0.5):
        raise InputError(f"collision probability must be in (0, 0.5), got {collision_probability}")
    return NormalDist().inv_cdf(1.0 - p)


def chance_discs(landmarks: LandmarkMap, robot_radius_m: float, collision_probability: float,
                 robot_cov_xy: ArrayLike | None = None, tracking_margin_m: float = 0.0,
                 relative: RelativeEstimates | None = None) -> Discs:
    """Landmark discs that keep the per-landmark collision probability below a bound.

    Args:
        landmarks: the map (widths in signature column 0, position covariances).
        robot_radius_m: robot radius [m].
        collision_probability: the bound ``p_max`` per landmark, in ``(0, 0.5)``.
        robot_cov_xy: ``(2, 2)`` covariance of the robot's position estimate [m^2] (``None``: 0).
        tracking_margin_m: extra margin for the path tracker [m].
        relative: landmarks estimated relative to the robot (see :func:`select_relative`).

    Returns:
        Discs of radius ``width / 2 + robot + tracking margin + z sqrt(lambda_max)``, centred on
        the map means or, where chosen, the relative estimates.
    """
    if robot_radius_m < 0.0 or not math.isfinite(robot_radius_m):
        raise InputError(f"robot_radius_m must be finite and >= 0, got {robot_radius_m}")
    if tracking_margin_m < 0.0 or not math.isfinite(tracking_margin_m):
        raise InputError(f"tracking_margin_m must be finite and >= 0, got {tracking_margin_m}")
    z = z_for_probability(collision_probability)
    centres, covs, _ = select_relative(landmarks, robot_cov_xy, relative)
    widths = np.maximum(landmarks.signatures[:, 0], 0.0)
    radii = 0.5 * widths + robot_radius_m + tracking_margin_m
    if len(landmarks):
        radii = radii + z * max_std_m(covs)
    return Discs(centres=centres, radii=radii, ids=landmarks.ids.copy())
