"""Range-bearing sensors: landmarks (with signatures) and other robots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrslam.arrays import FloatArray
from mrslam.config import InterRobotSensorConfig, SensorConfig
from mrslam.geometry import wrap_angle
from mrslam.sim.world import World


@dataclass(frozen=True)
class LandmarkObservations:
    """One scan: ``K`` observations.

    Attributes:
        ids: ``(K,)`` true landmark ids.
        z: ``(K, 2)`` (range [m], bearing [rad] relative to the heading).
        signatures: ``(K, 2)`` measured (width [m], z [m]).
    """

    ids: NDArray[np.int64]
    z: FloatArray
    signatures: FloatArray


def visible(pose: tuple[float, float, float] | FloatArray, xy: FloatArray, max_range_m: float,
            fov_rad: float) -> NDArray[np.bool_]:
    """Which of the points ``(N, 2)`` are within range and field of view of ``pose``.

    The field of view is centred on the heading; 180 degrees is Bailey's semicircle ahead.
    """
    dx = xy[:, 0] - pose[0]
    dy = xy[:, 1] - pose[1]
    in_range = dx * dx + dy * dy <= max_range_m * max_range_m
    if fov_rad >= 2.0 * np.pi:
        return in_range
    bearing = wrap_angle(np.arctan2(dy, dx) - pose[2])
    return in_range & (np.abs(bearing) <= 0.5 * fov_rad)


def observe_landmarks(pose: tuple[float, float, float], world: World, sensor: SensorConfig,
                      rng: np.random.Generator, noise: bool = True) -> LandmarkObservations:
    """Noisy range-bearing-signature observations of the visible landmarks from ``pose``."""
    vis = np.flatnonzero(visible(pose, world.xy, sensor.max_range_m, sensor.fov_rad))
    dx = world.xy[vis, 0] - pose[0]
    dy = world.xy[vis, 1] - pose[1]
    z = np.column_stack([np.hypot(dx, dy), wrap_angle(np.arctan2(dy, dx) - pose[2])])
    sig = np.column_stack([world.width[vis], world.z[vis]])
    if noise and vis.size:
        z = z + rng.standard_normal((vis.size, 2)) * [sensor.sigma_range_m,
                                                       sensor.sigma_bearing_rad]
        z[:, 1] = wrap_angle(z[:, 1])
        z[:, 0] = np.abs(z[:, 0])  # a range is never negative (matters at large noise)
        sig = sig + rng.standard_normal((vis.size, 2)) * [sensor.sigma_width_m, sensor.sigma_z_m]
    return LandmarkObservations(ids=world.ids[vis], z=z, signatures=sig)


def observe_robot(pose_self: FloatArray, pose_other: FloatArray, sensor: InterRobotSensorConfig,
                  rng: np.random.Generator, noise: bool = True) -> FloatArray | None:
    """Range [m] and bearing [rad] of the other robot seen from ``pose_self``, or ``None``."""
    dx = float(pose_other[0] - pose_self[0])
    dy = float(pose_other[1] - pose_self[1])
    rho = float(np.hypot(dx, dy))
    bearing = float(wrap_angle(np.arctan2(dy, dx) - pose_self[2]))
    if rho > sensor.max_range_m or abs(bearing) > 0.5 * sensor.fov_rad + 1e-12:
        return None
    if noise:
        rho = abs(rho + float(rng.standard_normal()) * sensor.sigma_range_m)
        bearing = float(wrap_angle(bearing + rng.standard_normal() * sensor.sigma_bearing_rad))
    return np.array([rho, bearing])
