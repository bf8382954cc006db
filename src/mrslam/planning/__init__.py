"""Path planning on landmark maps (paper section VII): planners behind one interface.

``get_planner(name).plan(map, start, goal) -> Path`` for ``name`` in :func:`available_planners`:

- ``"paper"``: the paper's reactive planner (:mod:`mrslam.planning.paper`);
- ``"tangent"``: the exact shortest path among inflated landmark discs on the tangent visibility
  graph (:mod:`mrslam.planning.tangent`).

Both drive their plan with Bailey's bicycle model. A planner that proves the goal unreachable
raises :class:`UnreachableGoalError` (a :class:`~mrslam.errors.PlanningError`); a goal not reached
by the vehicle gives ``Path.reached = False`` (see :mod:`mrslam.planning.base`).
"""

from mrslam.planning.base import (
    Path,
    PathEvaluation,
    Planner,
    UnreachableGoalError,
    available_planners,
    evaluate_path,
    get_planner,
    register_planner,
)
from mrslam.planning.discs import Discs, landmark_discs, max_std_m
from mrslam.planning.drive import DriveConfig, DriveResult, drive_along, steer_towards_heading
from mrslam.planning.paper import (
    PaperConfig,
    PaperPlanner,
    SteeringDecision,
    check_steering,
    compute_steering,
)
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

__all__ = [
    "DiscPath",
    "Discs",
    "DriveConfig",
    "DriveResult",
    "PaperConfig",
    "PaperPlanner",
    "Path",
    "PathEvaluation",
    "Planner",
    "SteeringDecision",
    "TangentConfig",
    "TangentPlanner",
    "UnreachableGoalError",
    "available_planners",
    "check_steering",
    "compute_steering",
    "drive_along",
    "evaluate_path",
    "get_planner",
    "landmark_discs",
    "max_std_m",
    "register_planner",
    "shortest_path_among_discs",
    "steer_towards_heading",
    "true_shortest_path",
    "truth_map",
]
