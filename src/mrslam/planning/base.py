"""The planning interface: :class:`Path`, the :class:`Planner` protocol and the planner registry.

Policy for goals that cannot be reached, shared by all planners:

- When a planner *proves* that no collision-free path exists in its model of the map (start or
  goal inside an inflated disc, goal enclosed), it raises :class:`UnreachableGoalError`, a
  :class:`~mrslam.errors.PlanningError` whose message names the landmark ids involved.
- When a plan exists (or the planner is reactive and makes no claim) but the vehicle does not get
  within the goal tolerance in its step budget, ``plan`` returns a :class:`Path` with
  ``reached=False`` and a ``reason`` saying so. Never reaching is a result, not an exception.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.errors import InputError, PlanningError
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning.discs import Discs, point_polyline_distance, polyline_clearance

if TYPE_CHECKING:
    from mrslam.planning.drive import DriveConfig
    from mrslam.planning.margins import RelativeEstimates


UnreachableKind = Literal["start_inside", "goal_inside", "enclosed", "not_drivable"]
#: how :func:`~mrslam.planning.closed_loop.drive_closed_loop` guides the robot with a planner
Guidance = Literal["pursuit", "reactive"]


class UnreachableGoalError(PlanningError):
    """No collision-free path exists in the planner's model of the map.

    Attributes:
        kind: ``"start_inside"``, ``"goal_inside"`` (the point lies inside an inflated disc) or
            ``"enclosed"`` (start and goal lie in different connected parts of free space) or
            ``"not_drivable"`` (a curvature-bounded search ended without a path the vehicle
            can drive; not a proof that no path exists for a point robot).
        landmark_ids: the landmarks responsible (the disc containing the point, or the discs
            bounding the enclosed region).
    """

    def __init__(self, message: str, *, kind: UnreachableKind, landmark_ids: tuple[int, ...]):
        super().__init__(message)
        self.kind: UnreachableKind = kind
        self.landmark_ids = landmark_ids


@dataclass(frozen=True, eq=False)
class Path:
    """A plan and the drive that followed it.

    Attributes:
        waypoints: ``(K, 2)`` the geometric plan [m] (densified for the tangent planner; the
            points where the paper's planner changed its commanded direction, start and goal
            included, for the reactive planner).
        driven: ``(T, 3)`` poses ``(x [m], y [m], heading [rad])`` the vehicle model drove,
            start pose first.
        length_m: length of the driven path [m].
        planned_length_m: length of the geometric plan [m] (exact arc + segment length for the
            tangent planner, polyline length of ``waypoints`` otherwise).
        clearance_m: minimum signed gap [m] between the driven path (robot centre) and the map's
            landmark discs of radius ``width / 2 + robot radius`` (no uncertainty); negative when
            the robot body overlaps a landmark as the map places it. ``inf`` for an empty map.
        reached: whether the vehicle got within the goal tolerance.
        planning_time_s: wall time of planning [s] (the geometric search for the tangent
            planner; the whole reactive loop, driving included, for the paper's planner).
        max_deviation_m: largest distance [m] from a driven position to the ``waypoints``
            polyline (closed loop: to the plan that guided the robot there,
            :meth:`~mrslam.planning.closed_loop.ClosedLoopResult.tracking_deviation_m`).
        planner: registry name of the planner.
        reason: one line on the outcome.
    """

    waypoints: FloatArray
    driven: FloatArray
    length_m: float
    planned_length_m: float
    clearance_m: float
    reached: bool
    planning_time_s: float
    max_deviation_m: float
    planner: str
    reason: str

    def __post_init__(self) -> None:
        for name in ("waypoints", "driven"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


@runtime_checkable
class Planner(Protocol):
    """Anything that plans a path on a landmark map and drives it with the vehicle model.

    ``guidance`` says how the closed loop (:func:`~mrslam.planning.closed_loop.drive_closed_loop`)
    drives with it: ``"pursuit"``, pure pursuit on its geometric plan, replanned as the robot
    goes (the planner is then a :class:`PursuitPlanner`); ``"reactive"``, its rule applied to
    the estimated pose each control period (a :class:`ReactivePlanner`).
    """

    name: str
    guidance: Guidance

    def plan(
        self,
        map: LandmarkMap,
        start: tuple[float, float, float],
        goal: tuple[float, float],
    ) -> Path:
        """Plan from ``start = (x [m], y [m], heading [rad])`` to ``goal = (x [m], y [m])``.

        Raises:
            UnreachableGoalError: the planner proved there is no collision-free path.
        """
        ...

    def configured(self, drive: DriveConfig, *, k_sigma: float,
                   collision_probability: float) -> Planner:
        """A planner of this kind driving with ``drive`` (a mission's vehicle), its other
        settings kept, with the margin it uses of a planning request: ``k_sigma`` standard
        deviations (fixed inflation) or ``collision_probability`` (a chance constraint)."""
        ...


@dataclass(frozen=True, eq=False)
class Obstacles:
    """What a :class:`PursuitPlanner` plans among (:meth:`PursuitPlanner.obstacles`).

    Attributes:
        discs: the discs the plan keeps out of.
        body: what even an escape from the start must not enter, when the plan may start
            inside ``discs`` (``None``: it may not).
        bare: the bare bodies (grown by the robot's radius only), row for row with ``body``:
            what an escape from a start already inside ``body`` must not enter (``None``: such a
            start is refused).
    """

    discs: Discs
    body: Discs | None = None
    bare: Discs | None = None


@runtime_checkable
class PursuitPlanner(Planner, Protocol):
    """A planner with a geometric plan the closed loop follows (``guidance = "pursuit"``).

    ``relative_margins``: its margins can use the landmarks the robot tracks relative to itself
    (:class:`~mrslam.planning.relative.RelativeLandmarks`; ``ClosedLoopConfig.relative_margins``).
    """

    relative_margins: bool

    def discs(self, map: LandmarkMap, robot_cov_xy: ArrayLike | None = None,
              relative: RelativeEstimates | None = None) -> Discs:
        """The discs the plan keeps out of, for a robot position covariance ``(2, 2)`` and
        landmarks estimated relative to the robot (a planner may ignore either)."""
        ...

    def obstacles(self, map: LandmarkMap, robot_cov_xy: ArrayLike | None = None,
                  relative: RelativeEstimates | None = None) -> Obstacles:
        """What :meth:`plan_route` plans among (arguments as :meth:`discs`)."""
        ...

    def plan_route(self, obstacles: Obstacles, start: tuple[float, float, float],
                   goal: ArrayLike) -> tuple[FloatArray, float]:
        """The geometric plan among ``obstacles``: ``(waypoints (K, 2), length [m])``.

        Raises:
            UnreachableGoalError: no path among them.
        """
        ...

    def safety_radii(self, widths: FloatArray, covs: FloatArray) -> FloatArray:
        """The radii ``(N,)`` of the discs kept around landmarks of ``widths`` ``(N,)`` whose
        positions relative to the robot have covariances ``covs`` ``(N, 2, 2)``."""
        ...


class HeadingRule(Protocol):
    """A reactive planner's rule, with its state, applied each control period."""

    def heading(self, pose: tuple[float, float, float], points: FloatArray) -> float:
        """The commanded world heading [rad] at ``pose`` among the landmarks ``points``."""
        ...


@runtime_checkable
class ReactivePlanner(Planner, Protocol):
    """A planner whose rule the closed loop applies to the estimate (``guidance = "reactive"``)."""

    def heading_rule(self, goal: tuple[float, float],
                     start: tuple[float, float, float]) -> HeadingRule:
        """The rule, fresh, for a drive from ``start`` to ``goal``."""
        ...


PlannerFactory = Callable[[], Planner]
_REGISTRY: dict[str, PlannerFactory] = {}


def register_planner(name: str, factory: PlannerFactory) -> None:
    """Make ``get_planner(name)`` build a planner with ``factory()`` (replaces an old entry)."""
    if not name or not name.strip():
        raise InputError("register_planner: the name must not be empty")
    _REGISTRY[name] = factory


def available_planners() -> tuple[str, ...]:
    """Names accepted by :func:`get_planner`, in the order they were registered (the built-in
    ones: ``paper``, ``tangent``, ``safe``)."""
    return tuple(_REGISTRY)


def get_planner(name: str) -> Planner:
    """A planner with its default configuration, by registry name ("paper", "tangent", ...).

    Build one with a custom configuration directly, e.g. ``TangentPlanner(TangentConfig(...))``.
    """
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise InputError(
            f"unknown planner '{name}'; available: {', '.join(available_planners())}"
        ) from None
    return factory()


def as_start(start: ArrayLike) -> tuple[float, float, float]:
    """Validate a start pose ``(x, y, heading_rad)``."""
    s = np.asarray(start, dtype=float).reshape(-1)
    if s.shape != (3,) or not np.all(np.isfinite(s)):
        raise InputError(f"start must be a finite (x, y, heading_rad), got {start!r}")
    return (float(s[0]), float(s[1]), float(s[2]))


def as_goal(goal: ArrayLike) -> tuple[float, float]:
    """Validate a goal position ``(x, y)``."""
    g = np.asarray(goal, dtype=float).reshape(-1)
    if g.shape != (2,) or not np.all(np.isfinite(g)):
        raise InputError(f"goal must be a finite (x, y), got {goal!r}")
    return (float(g[0]), float(g[1]))


def polyline_length(points: ArrayLike) -> float:
    """Length [m] of a polyline ``(K, 2)`` (or the xy part of ``(K, 3)`` poses)."""
    p = np.asarray(points, dtype=float)
    if p.shape[0] < 2:
        return 0.0
    return float(np.hypot(*np.diff(p[:, :2], axis=0).T).sum())


def max_deviation(driven: ArrayLike, waypoints: ArrayLike) -> float:
    """Largest distance [m] from the driven positions ``(T, 2|3)`` to the plan ``(K, 2)``."""
    d = np.asarray(driven, dtype=float)
    w = np.asarray(waypoints, dtype=float)
    if d.shape[0] == 0 or w.shape[0] == 0:
        return 0.0
    return float(point_polyline_distance(d[:, :2], w).max())


def map_clearance(driven: ArrayLike, landmarks: LandmarkMap, robot_radius_m: float) -> float:
    """``Path.clearance_m``: signed gap from the driven path to discs ``width / 2 + robot``."""
    widths = np.maximum(landmarks.signatures[:, 0], 0.0)
    discs = Discs(landmarks.means, 0.5 * widths + robot_radius_m, landmarks.ids)
    xy = np.asarray(driven, dtype=float)[:, :2]
    return polyline_clearance(xy, discs)[0]


@dataclass(frozen=True)
class PathEvaluation:
    """A driven path measured against the true world.

    Attributes:
        min_clearance_m: smallest signed gap [m] between the robot body (centre + radius) and a
            true landmark body (disc of radius width / 2); negative means contact.
        collisions: number of distinct true landmarks the robot body overlaps at some point.
        colliding_indices: indices (into the true arrays) of those landmarks.
    """

    min_clearance_m: float
    collisions: int
    colliding_indices: tuple[int, ...]


def evaluate_path(
    path: Path | ArrayLike,
    true_positions: ArrayLike,
    true_widths: ArrayLike,
    robot_radius: float,
) -> PathEvaluation:
    """Clearance and collisions of a driven path in the true world.

    Args:
        path: a :class:`Path` (its ``driven`` poses are used) or a ``(T, 2|3)`` array.
        true_positions: ``(N, 2)`` true landmark positions [m].
        true_widths: ``(N,)`` true landmark widths [m] (disc diameter).
        robot_radius: robot radius [m].

    The driven polyline (segments between consecutive poses, measured exactly) is compared with
    the discs of radius ``width / 2 + robot_radius``; a landmark counts as a collision when the
    polyline enters its disc (distance below the radius by more than 1e-9 m).
    """
    driven = path.driven if isinstance(path, Path) else np.asarray(path, dtype=float)
    pos = np.asarray(true_positions, dtype=float).reshape(-1, 2)
    widths = np.asarray(true_widths, dtype=float).reshape(-1)
    if widths.shape[0] != pos.shape[0]:
        raise InputError(
            f"evaluate_path: {pos.shape[0]} positions but {widths.shape[0]} widths"
        )
    if robot_radius < 0.0 or not math.isfinite(robot_radius):
        raise InputError(f"evaluate_path: robot_radius must be finite and >= 0, got {robot_radius}")
    if driven.ndim != 2 or driven.shape[0] == 0 or driven.shape[1] not in (2, 3):
        raise InputError(f"evaluate_path: driven path must be (T, 2|3), got {driven.shape}")
    discs = Discs(pos, 0.5 * np.maximum(widths, 0.0) + robot_radius, np.arange(pos.shape[0]))
    m, per_disc = polyline_clearance(driven[:, :2], discs)
    hit = np.flatnonzero(per_disc < -1e-9)
    return PathEvaluation(
        min_clearance_m=m, collisions=int(hit.size), colliding_indices=tuple(int(i) for i in hit)
    )
