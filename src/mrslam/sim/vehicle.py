"""The simulated vehicle's controller: Bailey's waypoint following (``compute_steering``).

The vehicle drives with Bailey's bicycle model, :mod:`mrslam.motion.bicycle` (the simulator
steps it with :func:`mrslam.motion.bicycle.predict_true`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrslam.geometry import wrap_angle_scalar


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
        delta = wrap_angle_scalar(delta)
        max_delta = self.max_steer_rate_rad_s * dt_s
        if abs(delta) > max_delta:
            delta = math.copysign(max_delta, delta)
        g = self.steer_rad + delta
        if abs(g) > self.max_steer_rad:
            g = math.copysign(self.max_steer_rad, g)
        self.steer_rad = g
        return g
