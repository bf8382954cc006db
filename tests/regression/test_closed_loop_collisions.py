"""The safe planner's closed-loop collisions and its 23.9 m arrival miss on the planning
experiment's pairs (``mrslam experiment planning`` on the seed-1 missions of
configs/two_robots.toml and configs/four_robots.toml, sampler ``free``, seed 0), driven again.

Before: every collision followed a replan made while the steering was turned the other way (the
new plan's first piece asked for the opposite curvature at once; the steering-rate limited car
strayed 1.0-1.4 m off it, more than the 0.25-0.5 m tracking margin, into a landmark the plan
itself cleared, with localisation errors of 0.04-0.6 m); the 23.9 m miss was a relaxed plan
3.5 m from the goal replaced, twice, by an 80-87 m full-margin detour, until the step budget
ran out. Replans now start where the unwound steering brings the car, and an upgrade of a
degraded plan must be worth it (:mod:`mrslam.planning.closed_loop`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mrslam.experiments.planning import (
    ARRIVAL_TOLERANCE_M,
    PLANNERS,
    T_truth_map,
    closed_loop_config,
    known_association,
    planners_for,
    true_world,
    vehicle_of,
)
from mrslam.geometry import compose
from mrslam.io.folders import MissionFolder, read_mission_folder, write_run
from mrslam.io.scenario import load_scenario
from mrslam.planning import drive_closed_loop, evaluate_path
from mrslam.team import run_mission

#: (mission, pair index, map-frame start, map-frame goal, the landmark hit before (or None), the
#: true goal error before [m]), as the experiment drew them
CASES = {
    "two_robots-93": ("two_robots", 93, [97.39085093444959, -46.12161895240045,
                                         0.5054199939956137],
                      [196.27943777035253, 8.599471387588949], 106, 0.93),
    "two_robots-84": ("two_robots", 84, [204.90862868054109, -50.45222324901488,
                                         2.8218928405329464],
                      [133.95641015213488, -26.96304535643125], None, 23.87),
    "four_robots-56": ("four_robots", 56, [40.431297586850754, 84.61221878074208,
                                           -0.5606805832902633],
                       [231.10873213327838, -35.113768103142085], 167, 1.03),
    "four_robots-59": ("four_robots", 59, [268.89927199432054, 17.869843284381982,
                                           2.8392571343582738],
                       [42.9413281592635, 88.34547225172906], 141, 1.71),
    "four_robots-62": ("four_robots", 62, [229.42237303855234, -11.502832979867087,
                                           2.6145640911583445],
                       [61.10240475838459, 86.44801177367764], 223, 1.52),
}


KALMAN = {"team": {"global_map": "kalman"}}


@pytest.fixture(scope="module")
def missions(tmp_path_factory: pytest.TempPathFactory) -> dict[str, MissionFolder]:
    root = Path(__file__).resolve().parents[2] / "configs"
    out: dict[str, MissionFolder] = {}
    for name in ("two_robots", "four_robots"):
        d = tmp_path_factory.mktemp(name)
        # the pairs above were found on the Kalman-fused global maps (a networked leader's)
        write_run(d, run_mission(load_scenario(root / f"{name}.toml", KALMAN)).run(), "test")
        out[name] = read_mission_folder(d)
    return out


def _drive(folder: MissionFolder, index: int, start: list[float], goal: list[float],
           **update: bool) -> tuple[float, tuple[int, ...], str]:
    """The experiment's closed-loop drive of one pair: (true goal error, landmarks hit, reason)."""
    veh = vehicle_of(folder)
    T = T_truth_map(folder)
    st = np.asarray(start)
    rng = np.random.default_rng([index, PLANNERS.index("safe")])
    cfg = closed_loop_config(folder).model_copy(update=update)
    res = drive_closed_loop(planners_for(veh, ["safe"])["safe"], folder.global_map.map,
                            true_world(folder), compose(T, st), st, np.asarray(goal), cfg, rng,
                            known_association(folder))
    ev = evaluate_path(res.true_poses, folder.true_xy, folder.true_widths, veh.radius_m)
    true_goal = compose(T, np.array([goal[0], goal[1], 0.0]))[:2]
    return float(np.hypot(*(res.true_poses[-1, :2] - true_goal))), ev.colliding_indices, \
        res.reason



@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_the_safe_planners_closed_loop_failures_on_the_experiments_pairs_are_gone(
        missions: dict[str, MissionFolder], case: str) -> None:
    mission, index, start, goal, hit_before, err_before = CASES[case]
    err, hit, reason = _drive(missions[mission], index, start, goal)
    assert hit == (), (case, hit, hit_before, reason)
    assert err <= ARRIVAL_TOLERANCE_M, (case, err, err_before, reason)


@pytest.mark.slow
@pytest.mark.parametrize(("unwind", "worthwhile"), [(False, False), (True, False), (False, True)])
def test_either_fix_alone_keeps_the_replans_off_the_landmark_the_plan_cleared(
        missions: dict[str, MissionFolder], unwind: bool, worthwhile: bool) -> None:
    """The cause, shown on two_robots pair 93: with both fixes off (the old behaviour) the drive
    replans 14 times (forced retries of the full margin that found the same relaxed plan again)
    and hits landmark 106 by 0.74 m, straying 1.4 m off a plan that cleared it, its estimate
    0.04 m off the truth; replans that start with the steering unwound, or no replan that is
    not worth it, each keep it clear."""
    mission, index, start, goal, hit_before, _ = CASES["two_robots-93"]
    _, hit, reason = _drive(missions[mission], index, start, goal, unwind_steering=unwind,
                            worthwhile_upgrades=worthwhile)
    if unwind or worthwhile:
        assert hit == (), reason
    else:
        assert hit_before in hit, reason


@pytest.mark.slow
def test_without_worthwhile_upgrades_the_robot_circles_its_goal_until_the_budget_ends(
        missions: dict[str, MissionFolder]) -> None:
    """two_robots pair 84: a relaxed plan a few metres from the goal replaced by full-margin
    detours of 80 m and more, again and again; unwinding alone does not help."""
    mission, index, start, goal, _, _ = CASES["two_robots-84"]
    err, _, reason = _drive(missions[mission], index, start, goal, worthwhile_upgrades=False)
    assert err > 10.0 and "did not reach the goal" in reason, (err, reason)
