"""Following a plan in the closed loop (:mod:`mrslam.planning.closed_loop`): the route being
driven and how it is made (the planner's margins relaxed in turn, a goal inside a margin moved to
its nearest safe point), pure pursuit along it, and the checks that call for a replan (a new
obstacle's disc, or a relative estimate's, on the rest of the route)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle_scalar
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning.base import Planner, PursuitPlanner, ReactivePlanner, UnreachableGoalError
from mrslam.planning.crowded import nearest_safe_point
from mrslam.planning.discs import (
    TOL_M,
    point_polyline_distance,
    point_segment_distance,
    segments_blocked,
)
from mrslam.planning.localise import EkfLocaliser
from mrslam.planning.margins import RelativeEstimates, relative_is_tighter
from mrslam.planning.relative import RelativeLandmarks


@dataclass
class Route:
    """A plan being followed: its waypoints and arc length, the planner (the one asked, or one
    of its ``relaxations``, ``level`` > 0) and the goal it ends at (``substitute``: the nearest
    safe point of a goal inside a margin), with a line on what was relaxed."""

    waypoints: FloatArray
    length_m: float
    s: FloatArray
    planner: PursuitPlanner
    goal: FloatArray
    level: int = 0
    substitute: bool = False
    note: str = ""
    idx: int = 0

    @property
    def degraded(self) -> bool:
        """Planned with a relaxed margin or to a substitute goal (retried as the robot goes)."""
        return self.level > 0 or self.substitute


def robot_cov(pose_cov: FloatArray) -> tuple[int, FloatArray]:
    """The localisation position std rounded up to 5 cm (so replans can reuse the grid)."""
    steps = math.ceil(math.sqrt(max(float(np.linalg.eigvalsh(pose_cov[:2, :2])[-1]), 0.0))
                      / 0.05)
    return steps, np.eye(2) * (0.05 * steps) ** 2


def pursuit_or_reactive(planner: Planner) -> tuple[PursuitPlanner | None, ReactivePlanner | None]:
    """``(planner, None)`` for a pursuit planner, ``(None, planner)`` for a reactive one, as its
    ``guidance`` declares (InputError when it declares none or lacks what that needs)."""
    kind = getattr(planner, "guidance", None)
    if kind == "pursuit" and isinstance(planner, PursuitPlanner):
        return planner, None
    if kind == "reactive" and isinstance(planner, ReactivePlanner):
        return None, planner
    raise InputError(f"closed loop: planner '{getattr(planner, 'name', planner)}' has no "
                     "closed-loop guidance (guidance 'pursuit' with a geometric plan, or "
                     "'reactive' with a heading rule)")


def plan_levels(planner: PursuitPlanner) -> list[tuple[PursuitPlanner, str]]:
    """The planner, then its ``relaxations()`` (looser margins; none when it has none)."""
    relax = getattr(planner, "relaxations", None)
    return [(planner, ""), *(relax() if callable(relax) else [])]


def plan_from(planner: PursuitPlanner, landmarks: LandmarkMap, pose: FloatArray, goal: FloatArray,
           pose_cov: FloatArray, cache: dict[str, object],
           tracker: RelativeLandmarks | None = None, relax: bool = True,
           body_goal: bool = False, lead: FloatArray | None = None) -> Route:
    """A plan from the estimated pose (raises UnreachableGoalError). The planner's margins are
    relaxed in turn (``relaxations()``) before giving up; a goal inside the loosest margin but
    outside the bare bodies (``Obstacles.bare``) is replaced by its nearest safe point
    (:func:`~mrslam.planning.crowded.nearest_safe_point`); one inside a body stays refused,
    unless ``body_goal`` (a replan: the goal was free when the drive began, and a landmark the
    robot has since mapped, or re-estimated, covers it): then it too goes to its nearest safe
    point, and the note says the goal is no longer reachable as given.
    The obstacles are reused while the map, the rounded localisation covariance and the
    relative estimates are. ``lead`` ``(K, 3)``: the poses the car drives first (its steering
    unwinding, :func:`~mrslam.planning.drive.unwind_steering`, from ``pose``); the plan starts
    at the last and the route is the lead followed by the plan."""
    st0 = pose if lead is None else lead[-1]
    st = (float(st0[0]), float(st0[1]), float(st0[2]))
    head = np.zeros((0, 2)) if lead is None else np.asarray(lead, dtype=float)[:-1, :2]
    steps, cov = robot_cov(pose_cov)
    version = None if tracker is None else (tracker.version, tuple(np.round(pose, 6)))
    if (cache.get("map") is not landmarks or cache.get("steps") != steps
            or cache.get("version") != version):
        cache.update(map=landmarks, steps=steps, version=version, obstacles={},
                     rel=None if tracker is None else tracker.in_map_frame(pose))
    built = cache["obstacles"]
    assert isinstance(built, dict)
    cached_rel = cache["rel"]
    assert cached_rel is None or isinstance(cached_rel, RelativeEstimates)
    rel: RelativeEstimates | None = cached_rel

    def attempt(level: int, p: PursuitPlanner, what: str, to: FloatArray) -> Route:
        if level not in built:
            built[level] = p.obstacles(landmarks, cov, rel)
        wp, length = p.plan_route(built[level], st, to)
        wp = np.concatenate([head, np.asarray(wp, dtype=float)])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
        length = float(length) + float(s[head.shape[0]])
        note = "; ".join(n for n in (what, getattr(p, "note", "")) if n)
        return Route(np.asarray(wp, dtype=float), float(length), s, p, np.asarray(to, float),
                      level, note=note)

    levels = plan_levels(planner) if relax else [(planner, "")]
    err: UnreachableGoalError | None = None
    for level, (p, what) in enumerate(levels):
        try:
            return attempt(level, p, what, goal)
        except UnreachableGoalError as exc:
            err = exc
    assert err is not None
    level = len(levels) - 1
    bare = built[level].bare if level in built else None
    in_body = bare is not None and bool(np.any(np.hypot(*(bare.centres - goal).T) < bare.radii))
    if err.kind != "goal_inside" or not relax or bare is None or (in_body and not body_goal):
        raise err  # not a goal only within a margin: inside a body, or no bodies known
    p, what = levels[level]
    safe = nearest_safe_point(built[level].discs, goal)
    if safe is None:
        raise err
    r = attempt(level, p, what, safe)
    r.substitute = True
    where = ("now lies inside a mapped landmark's body, unreachable as given" if in_body
             else "lies inside a landmark's safety margin")
    r.note = "; ".join(n for n in (
        f"goal ({goal[0]:.1f}, {goal[1]:.1f}) {where} ({err}): planned to the nearest safe "
        f"point ({safe[0]:.1f}, {safe[1]:.1f}), {float(np.hypot(*(safe - goal))):.2f} m from it",
        r.note) if n)
    return r


def pursuit_target(route: Route, pose: FloatArray, lookahead_m: float) -> tuple[float, float]:
    """The pure-pursuit target: the plan point ``lookahead_m`` of arc length past the plan
    point nearest ``pose`` (searched ahead of the last one, ``route.idx`` advanced to it).
    Past the plan's end the plan goes on straight along its last piece (:func:`end_direction`):
    the robot drives on towards the goal the plan ended near, instead of turning back to a
    point behind it."""
    wp, s = route.waypoints, route.s
    hi = int(s.searchsorted(s[route.idx] + 4.0 * lookahead_m + 5.0, side="right"))
    seg = wp[route.idx: max(hi, route.idx + 1)]
    d = seg - pose[:2]
    route.idx += int((d * d).sum(axis=1).argmin())
    over = s[route.idx] + lookahead_m - s[-1]
    if over > 0.0:
        u = end_direction(wp)
        # past the end the nearest plan point stays the last one: measure along the last piece
        beyond = max(float(np.dot(pose[:2] - wp[-1], u)), 0.0)
        t = wp[-1] + (over + beyond) * u
        return float(t[0]), float(t[1])
    j = min(wp.shape[0] - 1, int(s.searchsorted(s[route.idx] + lookahead_m, side="left")))
    return float(wp[j, 0]), float(wp[j, 1])


def end_direction(waypoints: FloatArray) -> FloatArray:
    """Unit direction ``(2,)`` of a plan's last piece (its last two distinct points; +x for a
    plan of one point)."""
    d = np.diff(waypoints, axis=0)
    n = np.hypot(d[:, 0], d[:, 1]) if d.shape[0] else np.zeros(0)
    k = np.flatnonzero(n > 1e-9)
    if k.size == 0:
        return np.array([1.0, 0.0])
    return d[k[-1]] / n[k[-1]]


def extended(waypoints: FloatArray, length_m: float) -> FloatArray:
    """The plan with a straight piece of ``length_m`` added along its last piece: what
    :func:`pursuit_target` follows past the end."""
    if waypoints.shape[0] == 0:
        return waypoints
    return np.concatenate([waypoints, waypoints[-1:] + length_m * end_direction(waypoints)])


def pure_pursuit_steer(pose: FloatArray, target: tuple[float, float], steer_rad: float,
                       wheelbase_m: float, max_steer_rad: float, max_delta_rad: float) -> float:
    """Steering angle [rad] after one period of pure pursuit towards ``target``."""
    dx, dy = target[0] - pose[0], target[1] - pose[1]
    dist = math.hypot(dx, dy)
    if dist < 1e-9:
        return steer_rad
    alpha = math.atan2(dy, dx) - pose[2] - steer_rad
    alpha = wrap_angle_scalar(alpha)
    kappa = 2.0 * math.sin(alpha) / dist
    s_max = math.sin(max_steer_rad)
    cmd = math.asin(max(-s_max, min(s_max, wheelbase_m * kappa)))
    if abs(alpha) > 0.5 * math.pi:  # target behind the direction of motion: turn fully
        cmd = math.copysign(max_steer_rad, alpha)
    delta = max(-max_delta_rad, min(max_delta_rad, cmd - steer_rad))
    return max(-max_steer_rad, min(max_steer_rad, steer_rad + delta))


def blocked_ahead(planner: PursuitPlanner, route: Route, landmarks: LandmarkMap,
                   first_new: int, loc: EkfLocaliser) -> bool:
    """Whether a disc of the landmarks from row ``first_new`` on meets the rest of the plan."""
    rest = route.waypoints[route.idx:]
    if rest.shape[0] < 2:
        return False
    new = landmarks.subset(np.arange(first_new, len(landmarks)))
    discs = planner.discs(new, loc.pose_cov[:2, :2])
    d = point_polyline_distance(discs.centres, rest)
    if np.any(d < discs.radii):
        return True
    return bool(segments_blocked(rest[:-1], rest[1:], discs).any())


def tracked_blocked(planner: PursuitPlanner, route: Route, landmarks: LandmarkMap,
                     loc: EkfLocaliser, tracker: RelativeLandmarks) -> bool:
    """Whether the rest of the plan enters the safety disc of a landmark whose disc comes from
    its relative estimate (those move with every scan; the others are the ones planned on)."""
    if not len(tracker) or not planner.relative_margins:
        return False
    _, cov = robot_cov(loc.pose_cov)
    rel = tracker.in_map_frame(loc.pose)
    used = relative_is_tighter(landmarks.covs + cov[None], rel)
    if not used.any():
        return False
    rows = rel.rows[used]
    # the planner's discs for the relative estimates
    radii = planner.safety_radii(landmarks.signatures[rows, 0], rel.covs[used])
    # the tracked landmarks lie within max_distance_m of the robot: only the plan within that
    # (plus the largest disc) of path length from the robot can meet their discs
    s = route.s
    hi = int(s.searchsorted(s[route.idx] + tracker.max_distance_m + float(radii.max()),
                            side="right"))
    rest = route.waypoints[route.idx: max(hi, route.idx + 1) + 1]
    if rest.shape[0] < 2:
        return False
    # the exact distance from each centre to the polyline's segments
    d = point_segment_distance(rel.means[used][:, None, :], rest[None, :-1, :],
                               rest[None, 1:, :]).min(axis=1)
    return bool(np.any(d < radii - TOL_M))


__all__ = ["Route", "blocked_ahead", "end_direction", "extended", "plan_from", "plan_levels",
           "pure_pursuit_steer", "pursuit_or_reactive", "pursuit_target", "robot_cov",
           "tracked_blocked"]
