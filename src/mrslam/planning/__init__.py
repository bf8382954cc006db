"""Path planning on landmark maps (paper section VII): planners behind one interface.

``get_planner(name).plan(map, start, goal) -> Path`` for ``name`` in :func:`available_planners`:

- ``"paper"``: the paper's reactive planner (:mod:`mrslam.planning.paper`);
- ``"tangent"``: the exact shortest path among inflated landmark discs on the tangent visibility
  graph (:mod:`mrslam.planning.tangent`);
- ``"safe"``: hybrid A* over arcs no tighter than the vehicle can drive, among landmark discs
  sized by a chance constraint on the collision probability (:mod:`mrslam.planning.curvature`,
  :mod:`mrslam.planning.margins`).

Closed-loop execution (the robot localising on the map with an EKF while it tracks the plan in
the true world) is :func:`drive_closed_loop` (:mod:`mrslam.planning.closed_loop`); there the safe
planner's margins come from the landmarks' positions relative to the robot where it has seen them
(:mod:`mrslam.planning.relative`).

All drive their plan with Bailey's bicycle model. A planner that proves the goal unreachable
raises :class:`UnreachableGoalError` (a :class:`~mrslam.errors.PlanningError`); a goal not reached
by the vehicle gives ``Path.reached = False`` (see :mod:`mrslam.planning.base`).
"""

from mrslam.planning.base import (
    HeadingRule,
    Obstacles,
    Path,
    PathEvaluation,
    Planner,
    PursuitPlanner,
    ReactivePlanner,
    UnreachableGoalError,
    available_planners,
    evaluate_path,
    get_planner,
    register_planner,
)
from mrslam.planning.closed_loop import ClosedLoopConfig, ClosedLoopResult, drive_closed_loop
from mrslam.planning.curvature import (
    ArcPath,
    SafeConfig,
    SafePlanner,
    menger_curvature,
    min_turning_radius,
)
from mrslam.planning.discs import Discs, landmark_discs, max_std_m
from mrslam.planning.drive import DriveConfig, DriveResult, drive_along, steer_towards_heading
from mrslam.planning.localise import EkfLocaliser, id_association
from mrslam.planning.margins import (
    RelativeEstimates,
    chance_discs,
    select_relative,
    z_for_probability,
)
from mrslam.planning.paper import (
    PaperConfig,
    PaperHeadingRule,
    PaperPlanner,
    SteeringDecision,
    check_steering,
    compute_steering,
)
from mrslam.planning.relative import RelativeLandmarks
from mrslam.planning.tangent import (
    DiscPath,
    TangentConfig,
    TangentPlanner,
    shortest_path_among_discs,
    true_shortest_path,
    truth_map,
)

register_planner("paper", PaperPlanner)
register_planner("tangent", TangentPlanner)
register_planner("safe", SafePlanner)

__all__ = [
    "ArcPath",
    "ClosedLoopConfig",
    "ClosedLoopResult",
    "DiscPath",
    "Discs",
    "DriveConfig",
    "DriveResult",
    "EkfLocaliser",
    "HeadingRule",
    "Obstacles",
    "PaperConfig",
    "PaperHeadingRule",
    "PaperPlanner",
    "Path",
    "PathEvaluation",
    "Planner",
    "PursuitPlanner",
    "ReactivePlanner",
    "RelativeEstimates",
    "RelativeLandmarks",
    "SafeConfig",
    "SafePlanner",
    "SteeringDecision",
    "TangentConfig",
    "TangentPlanner",
    "UnreachableGoalError",
    "available_planners",
    "chance_discs",
    "check_steering",
    "compute_steering",
    "drive_along",
    "drive_closed_loop",
    "evaluate_path",
    "get_planner",
    "id_association",
    "landmark_discs",
    "max_std_m",
    "menger_curvature",
    "min_turning_radius",
    "register_planner",
    "select_relative",
    "shortest_path_among_discs",
    "steer_towards_heading",
    "true_shortest_path",
    "truth_map",
    "z_for_probability",
]
