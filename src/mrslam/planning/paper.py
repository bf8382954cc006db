"""The paper's reactive planner (section VII pseudo-code), driven with the vehicle model.

Reading of the pseudo-code (NOTES.md, "Section VII"), with every convention fixed here:

- Angles are counter-clockwise positive; a landmark's *bearing* is
  ``wrap(atan2(y_l - y, x_l - x) - heading)``, so a negative bearing is to the robot's right.
- The paper's steering angle ``Theta_s`` is read as a *commanded world heading*: with a constant
  wheel angle the bicycle model drives circles, and the pseudo-code holds ``Theta_s`` between
  decisions. The wheel angle follows the commanded heading with Bailey's rate- and
  angle-limited rule (:func:`~mrslam.planning.drive.steer_towards_heading`).
- ``compute_steering``: the commanded heading points straight at the target. It is re-evaluated
  every control period while no sub-target is active (the pseudo-code computes it once and holds
  it; with steering lag that would miss the target).
- ``check_steering``: landmarks within ``rmax`` in the half plane ahead (``|bearing| <= 90 deg``)
  whose bearing lies in ``(-dead_ahead, +dead_ahead)`` (1 degree) are candidates; the nearest
  becomes the sub-target. If its bearing is in ``(-Theta, 0)`` the commanded heading turns *left*
  by ``Theta`` (``+Theta``); if in ``[0, Theta]`` it turns *right* (``-Theta``), exactly as the
  notes' rule says (the paper's own figure and sign words disagree with each other; this rule
  turns away from the side the landmark is on). The new heading is then held.
- The sub-target is passed when it is behind the robot (``|bearing| > 90 deg``) or within
  ``pass_tolerance_m``; the commanded heading then points at the target again.
- "P_robot == P_target" is ``distance < goal_tolerance_m``. The number of control periods is
  bounded (:meth:`DriveConfig.step_budget`); running out returns ``reached=False``.

Landmark size, robot size and map uncertainty are ignored, as in the paper; ``Path.clearance_m``
and :func:`~mrslam.planning.base.evaluate_path` measure what that costs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial import cKDTree

from mrslam.arrays import FloatArray
from mrslam.geometry import wrap_angle
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.motion.bicycle import predict_true
from mrslam.planning.base import (
    Guidance,
    Path,
    as_goal,
    as_start,
    map_clearance,
    max_deviation,
    polyline_length,
)
from mrslam.planning.drive import DriveConfig, steer_towards_heading


class PaperConfig(BaseModel):
    """Configuration of the paper's planner.

    Attributes:
        rmax_m: radius of the semicircle ahead that is searched for landmarks [m].
        turn_deg: the turn ``Theta`` applied to the commanded heading [deg].
        dead_ahead_deg: a landmark within this bearing of straight ahead is a sub-target [deg].
        pass_tolerance_m: the sub-target counts as passed within this distance [m].
        robot_radius_m: robot radius for ``Path.clearance_m`` [m]; ``None`` takes the vehicle's.
        drive: vehicle, control period, goal tolerance and step budget.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    rmax_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 10.0
    turn_deg: Annotated[float, Field(gt=0.0, le=180.0)] = 30.0
    dead_ahead_deg: Annotated[float, Field(gt=0.0, le=90.0)] = 1.0
    pass_tolerance_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1.0
    robot_radius_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] | None = None
    drive: DriveConfig = DriveConfig()

    @property
    def robot_radius(self) -> float:
        r = self.robot_radius_m
        return self.drive.vehicle.radius_m if r is None else r


def bearings(pose: tuple[float, float, float], points: ArrayLike) -> FloatArray:
    """Bearings [rad] of points ``(N, 2)`` from a pose, counter-clockwise, in ``[-pi, pi)``."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    b = np.arctan2(p[:, 1] - pose[1], p[:, 0] - pose[0]) - pose[2]
    return wrap_angle(b)


def compute_steering(pose: tuple[float, float, float], target: tuple[float, float]) -> float:
    """Commanded world heading [rad] straight at the target."""
    return math.atan2(target[1] - pose[1], target[0] - pose[0])


@dataclass(frozen=True)
class SteeringDecision:
    """Result of :func:`check_steering`.

    Attributes:
        heading_cmd_rad: the (possibly turned) commanded world heading [rad].
        sub_target: index of the landmark that became the sub-target, or ``None``.
        bearing_rad: its bearing [rad], or ``None``.
        turn: ``"left"`` (heading + Theta), ``"right"`` (heading - Theta) or ``"none"``.
    """

    heading_cmd_rad: float
    sub_target: int | None
    bearing_rad: float | None
    turn: Literal["left", "right", "none"]


def check_steering(
    pose: tuple[float, float, float],
    landmarks_xy: ArrayLike,
    heading_cmd_rad: float,
    rmax_m: float,
    turn_rad: float,
    dead_ahead_rad: float,
    ignore: int | None = None,
    candidates: ArrayLike | None = None,
) -> SteeringDecision:
    """The paper's ``check_steering`` (rules in the module docstring).

    Args:
        pose: robot pose ``(x [m], y [m], heading [rad])``.
        landmarks_xy: ``(N, 2)`` landmark positions [m].
        heading_cmd_rad: current commanded world heading [rad].
        rmax_m: search radius ahead [m].
        turn_rad: ``Theta`` [rad].
        dead_ahead_rad: half-width of the "straight ahead" gate [rad] (1 degree in the paper).
        ignore: a landmark index that cannot become the sub-target (the current one).
        candidates: optional indices to consider (e.g. from a KD-tree query); all if ``None``.
    """
    pts = np.asarray(landmarks_xy, dtype=float).reshape(-1, 2)
    idx = np.arange(pts.shape[0]) if candidates is None else np.asarray(candidates, np.int64)
    none = SteeringDecision(heading_cmd_rad, None, None, "none")
    if idx.size == 0:
        return none
    if ignore is not None:
        idx = idx[idx != ignore]
    d = np.hypot(pts[idx, 0] - pose[0], pts[idx, 1] - pose[1])
    b = bearings(pose, pts[idx])
    ok = (d <= rmax_m) & (np.abs(b) <= 0.5 * math.pi) & (np.abs(b) < dead_ahead_rad)
    if not np.any(ok):
        return none
    k = int(np.flatnonzero(ok)[np.argmin(d[ok])])
    sub, bb = int(idx[k]), float(b[k])
    if -turn_rad < bb < 0.0:
        return SteeringDecision(heading_cmd_rad + turn_rad, sub, bb, "left")
    if 0.0 <= bb <= turn_rad:
        return SteeringDecision(heading_cmd_rad - turn_rad, sub, bb, "right")
    return SteeringDecision(heading_cmd_rad, sub, bb, "none")


class PaperPlanner:
    """The paper's planner: head for the goal, dodge landmarks dead ahead by ``Theta``.

    Never raises for an unreachable goal (it makes no claim about free space); a goal it does not
    reach within its step budget gives ``reached=False``. ``Path.waypoints`` holds the start, the
    positions where the commanded heading was turned or re-targeted, and the goal.
    """

    name = "paper"
    #: closed loop: its rule applied to the estimated pose each control period
    guidance: Guidance = "reactive"

    def __init__(self, config: PaperConfig | None = None) -> None:
        self.config = config or PaperConfig()

    def configured(self, drive: DriveConfig, *, k_sigma: float,
                   collision_probability: float) -> PaperPlanner:
        """This planner driving with ``drive`` (it has no margins: ``k_sigma`` and
        ``collision_probability`` are not used)."""
        return PaperPlanner(PaperConfig(**{**dict(self.config), "drive": drive}))

    def heading_rule(self, goal: tuple[float, float],
                     start: tuple[float, float, float]) -> PaperHeadingRule:
        """The rule for a drive from ``start`` to ``goal``, heading straight at the goal."""
        return PaperHeadingRule(self.config, goal, compute_steering(start, goal))

    def plan(self, map: LandmarkMap, start: tuple[float, float, float],
             goal: tuple[float, float]) -> Path:
        """Run the reactive loop with the vehicle model (see the module docstring)."""
        cfg = self.config
        drive, veh = cfg.drive, cfg.drive.vehicle
        st, gl = as_start(start), as_goal(goal)
        t0 = time.perf_counter()
        pts = np.asarray(map.means, dtype=float)
        tree = cKDTree(pts) if len(map) else None
        turn, gate = math.radians(cfg.turn_deg), math.radians(cfg.dead_ahead_deg)
        V, WB, dt = veh.speed_mps, veh.wheelbase_m, drive.dt_s
        budget = drive.step_budget(math.hypot(gl[0] - st[0], gl[1] - st[1]))
        tol2 = drive.goal_tolerance_m**2
        poses = np.empty((budget + 1, 3))
        poses[0] = st
        pose, steer = st, 0.0
        heading_cmd = compute_steering(pose, gl)
        sub: int | None = None
        decisions: list[tuple[float, float]] = [(st[0], st[1])]
        n_avoided = 0
        reached = False
        closest2 = math.inf
        k = 0
        for k in range(budget + 1):
            d2 = (gl[0] - pose[0]) ** 2 + (gl[1] - pose[1]) ** 2
            closest2 = min(closest2, d2)
            if d2 < tol2:
                reached = True
                break
            if k == budget:
                break
            if sub is not None:
                sx, sy = pts[sub]
                b_sub = float(bearings(pose, pts[sub])[0])
                if abs(b_sub) > 0.5 * math.pi or math.hypot(sx - pose[0], sy - pose[1]) < (
                    cfg.pass_tolerance_m
                ):
                    sub = None
                    decisions.append((pose[0], pose[1]))
            if sub is None:
                heading_cmd = compute_steering(pose, gl)
            if tree is not None:
                near = tree.query_ball_point((pose[0], pose[1]), cfg.rmax_m)
                if near:
                    dec = check_steering(pose, pts, heading_cmd, cfg.rmax_m, turn, gate,
                                         ignore=sub, candidates=near)
                    if dec.sub_target is not None:
                        sub = dec.sub_target
                        heading_cmd = dec.heading_cmd_rad
                        n_avoided += 1
                        decisions.append((pose[0], pose[1]))
            steer = steer_towards_heading(pose, heading_cmd, steer, dt, veh.max_steer_rad,
                                          veh.max_steer_rate_rad_s)
            pose = predict_true(pose, V, steer, WB, dt)
            poses[k + 1] = pose
        driven = poses[: k + 1].copy()
        elapsed = time.perf_counter() - t0
        waypoints = np.asarray([*decisions, gl], dtype=float)
        if reached:
            reason = f"reached the goal; {n_avoided} sub-target(s) avoided"
        else:
            reason = (
                f"did not reach the goal within {budget} control steps "
                f"({budget * V * dt:.1f} m driven); closest approach "
                f"{math.sqrt(closest2):.2f} m; {n_avoided} sub-target(s) avoided"
            )
        return Path(
            waypoints=waypoints,
            driven=driven,
            length_m=polyline_length(driven),
            planned_length_m=polyline_length(waypoints),
            clearance_m=map_clearance(driven, map, cfg.robot_radius),
            reached=reached,
            planning_time_s=elapsed,
            max_deviation_m=max_deviation(driven, waypoints),
            planner=self.name,
            reason=reason,
        )


@dataclass
class PaperHeadingRule:
    """The paper's rule applied to a pose each control period, with its state (the commanded
    heading and the sub-target), as :meth:`PaperPlanner.plan` runs it: the closed loop
    (:func:`~mrslam.planning.closed_loop.drive_closed_loop`) applies it to the estimate."""

    config: PaperConfig
    goal: tuple[float, float]
    heading_cmd: float = 0.0
    sub: int | None = None

    def heading(self, pose: tuple[float, float, float], points: FloatArray) -> float:
        """The commanded world heading [rad] at ``pose`` among the landmarks ``points``."""
        cfg = self.config
        if self.sub is not None:
            sx, sy = points[self.sub]
            b_sub = float(bearings(pose, points[self.sub])[0])
            if abs(b_sub) > 0.5 * math.pi or math.hypot(sx - pose[0], sy - pose[1]) < (
                    cfg.pass_tolerance_m):
                self.sub = None
        if self.sub is None:
            self.heading_cmd = compute_steering(pose, self.goal)
        if points.shape[0]:
            d = np.hypot(points[:, 0] - pose[0], points[:, 1] - pose[1])
            near = np.flatnonzero(d <= cfg.rmax_m)
            if near.size:
                dec = check_steering(pose, points, self.heading_cmd, cfg.rmax_m,
                                     math.radians(cfg.turn_deg), math.radians(cfg.dead_ahead_deg),
                                     ignore=self.sub, candidates=near)
                if dec.sub_target is not None:
                    self.sub = dec.sub_target
                    self.heading_cmd = dec.heading_cmd_rad
        return self.heading_cmd
