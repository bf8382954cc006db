"""Driving a plan with the vehicle model (Bailey's bicycle model and steering limits).

The steering rule is the one of :class:`mrslam.sim.vehicle.WaypointFollower` (Bailey's
``compute_steering``): the steering angle moves towards the bearing error of the target, by at
most ``max_steer_rate * dt`` per control period, and is clipped to ``max_steer``. The target is
chosen by pure pursuit along the densified plan: the plan point ``lookahead_m`` of arc length
beyond the plan point nearest the vehicle (searched forwards only, so the vehicle never skips
ahead to a later, nearby part of the plan).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mrslam.arrays import FloatArray
from mrslam.config import VehicleConfig
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle_scalar
from mrslam.motion.bicycle import predict_true


class DriveConfig(BaseModel):
    """How a plan is driven.

    Attributes:
        vehicle: speed, wheelbase, steering angle and rate limits, robot radius.
        dt_s: control period [s] (Bailey's ``DT_CONTROLS``).
        goal_tolerance_m: the goal counts as reached within this distance [m].
        lookahead_m: pure-pursuit lookahead along the plan [m].
        max_steps: hard bound on control periods.
        max_length_factor: stop (not reached) after driving this many times the planned length
            plus ``max_length_extra_m``.
        max_length_extra_m: see ``max_length_factor`` [m].
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    vehicle: VehicleConfig = VehicleConfig()
    dt_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 0.025
    goal_tolerance_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1.0
    lookahead_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 2.0
    max_steps: Annotated[int, Field(ge=1)] = 200_000
    max_length_factor: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] = 4.0
    max_length_extra_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 50.0

    def step_budget(self, planned_length_m: float) -> int:
        """Number of control periods allowed for a plan of the given length [m]."""
        budget_m = self.max_length_factor * planned_length_m + self.max_length_extra_m
        per_step = self.vehicle.speed_mps * self.dt_s
        return int(min(self.max_steps, math.ceil(budget_m / per_step)))


def steer_towards_heading(
    pose: tuple[float, float, float],
    heading_rad: float,
    steer_rad: float,
    dt_s: float,
    max_steer_rad: float,
    max_steer_rate_rad_s: float,
) -> float:
    """New steering angle [rad] turning the vehicle towards a world heading [rad].

    Bailey's rule: the steering angle approaches the heading error, rate- and angle-limited.
    """
    delta = heading_rad - pose[2] - steer_rad
    delta = wrap_angle_scalar(delta)
    max_delta = max_steer_rate_rad_s * dt_s
    if abs(delta) > max_delta:
        delta = math.copysign(max_delta, delta)
    g = steer_rad + delta
    if abs(g) > max_steer_rad:
        g = math.copysign(max_steer_rad, g)
    return g


@dataclass(frozen=True)
class DriveResult:
    """Outcome of :func:`drive_along`.

    Attributes:
        driven: ``(T, 3)`` poses, start first.
        reached: within the goal tolerance at the end.
        reason: one line on the outcome.
    """

    driven: FloatArray
    reached: bool
    reason: str


def drive_along(
    waypoints: FloatArray,
    start: tuple[float, float, float],
    config: DriveConfig,
    planned_length_m: float | None = None,
) -> DriveResult:
    """Drive the vehicle model along a densified plan ``(K, 2)`` whose last point is the goal.

    Pure pursuit (see the module docstring) with Bailey's steering limits, ``predict_true`` for
    the motion, no noise. Stops when within ``goal_tolerance_m`` of the last waypoint or when the
    step budget (:meth:`DriveConfig.step_budget`) is spent.
    """
    wp = np.asarray(waypoints, dtype=float).reshape(-1, 2)
    if wp.shape[0] == 0:
        raise InputError("drive_along: no waypoints")
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
    total = float(s[-1]) if planned_length_m is None else planned_length_m
    veh = config.vehicle
    V, WB, dt = veh.speed_mps, veh.wheelbase_m, config.dt_s
    g_max, rate = veh.max_steer_rad, veh.max_steer_rate_rad_s
    goal = (float(wp[-1, 0]), float(wp[-1, 1]))
    tol2 = config.goal_tolerance_m**2
    window_m = max(4.0 * config.lookahead_m, 4.0 * V * dt, 5.0)
    budget = config.step_budget(max(total, math.hypot(goal[0] - start[0], goal[1] - start[1])))
    poses = np.empty((budget + 1, 3))
    pose = start
    poses[0] = pose
    steer = 0.0
    idx = 0
    n = wp.shape[0]
    closest = math.inf
    for k in range(budget):
        dgx, dgy = goal[0] - pose[0], goal[1] - pose[1]
        d2 = dgx * dgx + dgy * dgy
        closest = min(closest, d2)
        if d2 < tol2:
            return DriveResult(poses[: k + 1].copy(), True, "reached the goal")
        hi = int(np.searchsorted(s, s[idx] + window_m, side="right"))
        seg = wp[idx : max(hi, idx + 1)]
        idx += int(np.argmin((seg[:, 0] - pose[0]) ** 2 + (seg[:, 1] - pose[1]) ** 2))
        j = min(n - 1, int(np.searchsorted(s, s[idx] + config.lookahead_m, side="left")))
        tx, ty = wp[j]
        heading = math.atan2(ty - pose[1], tx - pose[0])
        steer = steer_towards_heading(pose, heading, steer, dt, g_max, rate)
        pose = predict_true(pose, V, steer, WB, dt)
        poses[k + 1] = pose
    dgx, dgy = goal[0] - pose[0], goal[1] - pose[1]
    d2 = dgx * dgx + dgy * dgy
    if d2 < tol2:
        return DriveResult(poses, True, "reached the goal")
    return DriveResult(
        poses,
        False,
        f"did not reach the goal within {budget} control steps "
        f"({budget * V * dt:.1f} m driven); closest approach {math.sqrt(min(closest, d2)):.2f} m",
    )


def unwind_steering(pose: tuple[float, float, float], steer_rad: float, vehicle: VehicleConfig,
                    dt_s: float) -> FloatArray:
    """The poses ``(K + 1, 3)`` (``pose`` first) the vehicle drives, noise free, while its
    steering returns from ``steer_rad`` to straight at the steering rate limit: a plan made from
    the last one starts where the car's curvature is the plan's (zero), and its heading is the
    car's direction of motion (Bailey's model moves along ``heading + steer``)."""
    out = [pose]
    rate = vehicle.max_steer_rate_rad_s * dt_s
    g = steer_rad
    while abs(g) > 1e-9:
        g = math.copysign(max(0.0, abs(g) - rate), g)
        out.append(predict_true(out[-1], vehicle.speed_mps, g, vehicle.wheelbase_m, dt_s))
    return np.asarray(out, dtype=float)
