"""Bailey's bicycle (kinematic steering) model and waypoint following.

State ``(x [m], y [m], phi [rad])``; controls speed ``V [m/s]`` and steering angle ``G [rad]``
relative to the heading; wheelbase ``WB [m]``. One step of length ``dt [s]``::

    x'   = x + V dt cos(G + phi)
    y'   = y + V dt sin(G + phi)
    phi' = phi + V dt sin(G) / WB
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.geometry import wrap_angle


def f(pose: ArrayLike, speed_mps: ArrayLike, steer_rad: ArrayLike, wheelbase_m: float,
      dt_s: float) -> NDArray[np.float64]:
    """Motion model, one pose ``(3,)`` or a batch ``(M, 3)``; controls broadcast."""
    x = np.asarray(pose, dtype=float)
    V = np.asarray(speed_mps, dtype=float)
    G = np.asarray(steer_rad, dtype=float)
    a = G + x[..., 2]
    out = np.empty(np.broadcast_shapes(x.shape[:-1], V.shape, G.shape) + (3,))
    out[..., 0] = x[..., 0] + V * dt_s * np.cos(a)
    out[..., 1] = x[..., 1] + V * dt_s * np.sin(a)
    out[..., 2] = wrap_angle(x[..., 2] + V * dt_s * np.sin(G) / wheelbase_m)
    return out


def F_x(pose: ArrayLike, speed_mps: float, steer_rad: float, dt_s: float) -> NDArray[np.float64]:
    """Jacobian of :func:`f` with respect to the pose, ``(..., 3, 3)``."""
    x = np.asarray(pose, dtype=float)
    a = steer_rad + x[..., 2]
    J = np.zeros(x.shape[:-1] + (3, 3))
    J[..., 0, 0] = 1.0
    J[..., 1, 1] = 1.0
    J[..., 2, 2] = 1.0
    J[..., 0, 2] = -speed_mps * dt_s * np.sin(a)
    J[..., 1, 2] = speed_mps * dt_s * np.cos(a)
    return J


def F_u(pose: ArrayLike, speed_mps: float, steer_rad: float, wheelbase_m: float,
        dt_s: float) -> NDArray[np.float64]:
    """Jacobian of :func:`f` with respect to the controls ``(V, G)``, ``(..., 3, 2)``."""
    x = np.asarray(pose, dtype=float)
    a = steer_rad + x[..., 2]
    J = np.zeros(x.shape[:-1] + (3, 2))
    J[..., 0, 0] = dt_s * np.cos(a)
    J[..., 0, 1] = -speed_mps * dt_s * np.sin(a)
    J[..., 1, 0] = dt_s * np.sin(a)
    J[..., 1, 1] = speed_mps * dt_s * np.cos(a)
    J[..., 2, 0] = dt_s * math.sin(steer_rad) / wheelbase_m
    J[..., 2, 1] = speed_mps * dt_s * math.cos(steer_rad) / wheelbase_m
    return J


def predict_true(pose: tuple[float, float, float], speed_mps: float, steer_rad: float,
                 wheelbase_m: float, dt_s: float) -> tuple[float, float, float]:
    """Scalar fast path of :func:`f` for the true vehicle (Bailey's ``vehicle_model``)."""
    x, y, phi = pose
    a = steer_rad + phi
    d = speed_mps * dt_s
    phi_new = phi + d * math.sin(steer_rad) / wheelbase_m
    phi_new = (phi_new + math.pi) % (2.0 * math.pi) - math.pi
    return (x + d * math.cos(a), y + d * math.sin(a), phi_new)


@dataclass
class WaypointFollower:
    """Bailey's ``compute_steering``: steer at the current waypoint with rate and angle limits.

    ``index`` is the current waypoint; it becomes ``-1`` when the last loop is complete.
    """

    waypoints_m: NDArray[np.float64]
    at_waypoint_m: float
    max_steer_rad: float
    max_steer_rate_rad_s: float
    loops: int = 1
    index: int = 0
    steer_rad: float = 0.0

    @property
    def done(self) -> bool:
        return self.index < 0

    def step(self, pose: tuple[float, float, float], dt_s: float) -> float:
        """Update and return the steering angle for the next control period."""
        if self.index < 0:
            return self.steer_rad
        wx, wy = self.waypoints_m[self.index]
        if (wx - pose[0]) ** 2 + (wy - pose[1]) ** 2 < self.at_waypoint_m**2:
            self.index += 1
            if self.index >= len(self.waypoints_m):
                if self.loops > 1:
                    self.loops -= 1
                    self.index = 0
                else:
                    self.index = -1
                    return self.steer_rad
            wx, wy = self.waypoints_m[self.index]
        delta = math.atan2(wy - pose[1], wx - pose[0]) - pose[2] - self.steer_rad
        delta = (delta + math.pi) % (2.0 * math.pi) - math.pi
        max_delta = self.max_steer_rate_rad_s * dt_s
        if abs(delta) > max_delta:
            delta = math.copysign(max_delta, delta)
        g = self.steer_rad + delta
        if abs(g) > self.max_steer_rad:
            g = math.copysign(self.max_steer_rad, g)
        self.steer_rad = g
        return g
