"""Range-bearing observation model, its Jacobians and its inverse (textbook names).

Pose ``x = (x, y, phi)``; landmark ``m = (mx, my)``; observation ``z = (range [m], bearing [rad])``
with the bearing relative to the heading. All functions take one state or a batch: poses
``(..., 3)`` and landmarks ``(..., 2)`` broadcast against each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.geometry import wrap_angle


def h(pose: ArrayLike, landmark: ArrayLike) -> FloatArray:
    """Predicted observation ``(..., 2)`` of ``landmark`` from ``pose``."""
    x = np.asarray(pose, dtype=float)
    m = np.asarray(landmark, dtype=float)
    dx = m[..., 0] - x[..., 0]
    dy = m[..., 1] - x[..., 1]
    return np.stack([np.hypot(dx, dy), wrap_angle(np.arctan2(dy, dx) - x[..., 2])], -1)


def H_m(pose: ArrayLike, landmark: ArrayLike) -> FloatArray:
    """Jacobian of :func:`h` with respect to the landmark, ``(..., 2, 2)``."""
    x = np.asarray(pose, dtype=float)
    m = np.asarray(landmark, dtype=float)
    dx = m[..., 0] - x[..., 0]
    dy = m[..., 1] - x[..., 1]
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    J = np.empty(np.broadcast_shapes(x.shape[:-1], m.shape[:-1]) + (2, 2))
    J[..., 0, 0] = dx / d
    J[..., 0, 1] = dy / d
    J[..., 1, 0] = -dy / d2
    J[..., 1, 1] = dx / d2
    return J


def H_x(pose: ArrayLike, landmark: ArrayLike) -> FloatArray:
    """Jacobian of :func:`h` with respect to the pose, ``(..., 2, 3)``: ``[-H_m | (0, -1)]``."""
    Hm = H_m(pose, landmark)
    J = np.zeros(Hm.shape[:-1] + (3,))
    J[..., :2] = -Hm
    J[..., 1, 2] = -1.0
    return J


def g(pose: ArrayLike, z: ArrayLike) -> FloatArray:
    """Inverse sensor model: landmark position ``(..., 2)`` from a pose and an observation."""
    x = np.asarray(pose, dtype=float)
    zz = np.asarray(z, dtype=float)
    a = zz[..., 1] + x[..., 2]
    return np.stack([x[..., 0] + zz[..., 0] * np.cos(a), x[..., 1] + zz[..., 0] * np.sin(a)], -1)


def G_z(pose: ArrayLike, z: ArrayLike) -> FloatArray:
    """Jacobian of :func:`g` with respect to the observation, ``(..., 2, 2)``."""
    x = np.asarray(pose, dtype=float)
    zz = np.asarray(z, dtype=float)
    a = zz[..., 1] + x[..., 2]
    c, s = np.cos(a), np.sin(a)
    r = zz[..., 0]
    J = np.empty(np.broadcast_shapes(x.shape[:-1], zz.shape[:-1]) + (2, 2))
    J[..., 0, 0] = c
    J[..., 0, 1] = -r * s
    J[..., 1, 0] = s
    J[..., 1, 1] = r * c
    return J


def G_x(pose: ArrayLike, z: ArrayLike) -> FloatArray:
    """Jacobian of :func:`g` with respect to the pose, ``(..., 2, 3)``."""
    x = np.asarray(pose, dtype=float)
    zz = np.asarray(z, dtype=float)
    a = zz[..., 1] + x[..., 2]
    r = zz[..., 0]
    J = np.zeros(np.broadcast_shapes(x.shape[:-1], zz.shape[:-1]) + (2, 3))
    J[..., 0, 0] = 1.0
    J[..., 1, 1] = 1.0
    J[..., 0, 2] = -r * np.sin(a)
    J[..., 1, 2] = r * np.cos(a)
    return J


@dataclass(frozen=True)
class FilterNoise:
    """Noise models the filter assumes.

    Attributes:
        motion_cov: ``(2, 2)`` covariance of the controls (speed [m/s], steering [rad]); for
            :meth:`FastSlam2.predict_unicycle` the covariance of one odometry step's measured
            (v [m/s], w [rad/s]).
        range_bearing_cov: ``(2, 2)`` covariance of a landmark observation (range [m], bearing
            [rad]).
        wheelbase_m: vehicle wheelbase used by the motion model.
        signature_cov: ``(2, 2)`` covariance of one measured signature (width [m], z [m]); used
            by the signature loop closure of unknown association (None disables it).
    """

    motion_cov: FloatArray
    range_bearing_cov: FloatArray
    wheelbase_m: float
    signature_cov: FloatArray | None = None
