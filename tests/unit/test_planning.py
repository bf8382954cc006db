"""Unit tests of mrslam.planning on hand-made maps with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrslam.errors import InputError, PlanningError
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning import (
    Discs,
    DriveConfig,
    PaperConfig,
    PaperPlanner,
    Path,
    Planner,
    TangentConfig,
    TangentPlanner,
    UnreachableGoalError,
    available_planners,
    check_steering,
    evaluate_path,
    get_planner,
    landmark_discs,
    max_std_m,
    shortest_path_among_discs,
    true_shortest_path,
    truth_map,
)
from mrslam.planning.discs import (
    point_polyline_distance,
    point_segment_distance,
    polyline_clearance,
    segments_blocked,
)
from mrslam.planning.tangent import separated_by_grid

DEG = math.pi / 180.0


def discs(centres: list[tuple[float, float]], radii: list[float]) -> Discs:
    return Discs(np.asarray(centres, float), np.asarray(radii, float), np.arange(len(radii)))


def one_landmark_map(xy: tuple[float, float], width: float, lid: int = 0) -> LandmarkMap:
    return LandmarkMap(
        ids=np.array([lid]), means=np.array([xy], float), covs=np.eye(2)[None] * 1e-6,
        signatures=np.array([[width, 1.0]]), counts=np.array([1]),
    )


def assert_outside(points: np.ndarray, d: Discs, tol: float = 1e-6) -> None:
    gap = np.hypot(*(points[:, None, :] - d.centres[None]).transpose(2, 0, 1)) - d.radii
    assert gap.min() >= -tol, f"plan enters a disc by {-gap.min():.3g} m"


# --- tangent planner: exact lengths -------------------------------------------------------------


@pytest.mark.parametrize("r", [0.5, 1.5, 4.0])
def test_one_disc_between_start_and_goal_has_the_analytic_length(r: float) -> None:
    d = 10.0
    got = shortest_path_among_discs(discs([(0.0, 0.0)], [r]), (-d, 0.0), (d, 0.0))
    alpha = math.acos(r / d)
    assert got.length_m == pytest.approx(2 * math.sqrt(d * d - r * r) + r * (math.pi - 2 * alpha),
                                         rel=1e-9)
    kinds = [k for k, _ in got.pieces]
    assert kinds == ["segment", "arc", "segment"]
    assert_outside(got.waypoints, discs([(0.0, 0.0)], [r]))


def test_off_centre_disc_takes_the_shorter_side() -> None:
    # the disc sits below the line; the path goes over its top, length by the one-disc formula
    c, r, d0 = (0.0, -0.5), 1.5, 10.0
    got = shortest_path_among_discs(discs([c], [r]), (-d0, 0.0), (d0, 0.0))
    assert max(p[1] for p in got.waypoints) > 0.5
    # brute force: tangent from each end point to the disc on the upper side plus the arc between
    s, g, cc = np.array([-d0, 0.0]), np.array([d0, 0.0]), np.array(c)
    ds, dg = np.linalg.norm(s - cc), np.linalg.norm(g - cc)
    a_s = math.atan2(*(s - cc)[::-1]) - math.acos(r / ds)
    a_g = math.atan2(*(g - cc)[::-1]) + math.acos(r / dg)
    expect = math.sqrt(ds**2 - r**2) + math.sqrt(dg**2 - r**2) + r * ((a_s - a_g) % (2 * math.pi))
    assert got.length_m == pytest.approx(expect, rel=1e-9)


def test_two_discs_in_line_have_the_analytic_length() -> None:
    r, d = 2.0, 15.0
    got = shortest_path_among_discs(discs([(-5.0, 0.0), (5.0, 0.0)], [r, r]), (-20, 0), (20, 0))
    expect = 2 * math.sqrt(d * d - r * r) + 2 * r * (math.pi / 2 - math.acos(r / d)) + 10.0
    assert got.length_m == pytest.approx(expect, rel=1e-9)
    assert [k for k, _ in got.pieces] == ["segment", "arc", "segment", "arc", "segment"]


def test_two_discs_on_opposite_sides_use_an_inner_bitangent() -> None:
    # discs above and below the line at staggered x: the path weaves between them
    d = discs([(-4.0, 0.8), (4.0, -0.8)], [1.5, 1.5])
    got = shortest_path_among_discs(d, (-12.0, 0.0), (12.0, 0.0))
    ys = got.waypoints[:, 1]
    assert ys[np.argmin(np.abs(got.waypoints[:, 0] + 4.0))] < -0.6  # below the first disc
    assert ys[np.argmin(np.abs(got.waypoints[:, 0] - 4.0))] > 0.6  # above the second
    assert_outside(got.waypoints, d)
    # brute force over the four upper/lower choices of the two discs
    best = brute_force_two_discs(d, np.array([-12.0, 0.0]), np.array([12.0, 0.0]))
    assert got.length_m == pytest.approx(best, rel=1e-6)


def brute_force_two_discs(d: Discs, s: np.ndarray, g: np.ndarray) -> float:
    """Shortest length over the candidate shapes start-tangent, arc, bitangent, arc,
    goal-tangent (all tangent choices), keeping only collision-free ones, and the one-disc
    shapes; a fine-sampled check rejects colliding candidates."""
    def arc_pts(c: np.ndarray, r: float, a0: float, sweep: float) -> np.ndarray:
        a = a0 + np.linspace(0.0, sweep, 200)
        return c + r * np.stack([np.cos(a), np.sin(a)], 1)

    def free(pts: np.ndarray) -> bool:
        gap = np.hypot(*(pts[:, None] - d.centres[None]).transpose(2, 0, 1)) - d.radii
        return bool(gap.min() > -1e-6)

    def seg_pts(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        t = np.linspace(0.0, 1.0, 400)[:, None]
        return p + t * (q - p)

    def tangents_from(p: np.ndarray, i: int) -> list[float]:
        v = p - d.centres[i]
        base, a = math.atan2(v[1], v[0]), math.acos(d.radii[i] / np.linalg.norm(v))
        return [base + a, base - a]

    def on(i: int, ang: float) -> np.ndarray:
        return d.centres[i] + d.radii[i] * np.array([math.cos(ang), math.sin(ang)])

    best = math.inf
    for order in ((0, 1), (1, 0)):
        i, j = order
        for a_s in tangents_from(s, i):
            for a_g in tangents_from(g, j):
                # bitangent angles between i and j (outer and inner)
                c0, c1 = d.centres[i], d.centres[j]
                dv = c1 - c0
                dd, th = float(np.linalg.norm(dv)), math.atan2(dv[1], dv[0])
                cands = []
                for sign in (1, -1):
                    phi = th + sign * math.acos((d.radii[i] - d.radii[j]) / dd)
                    cands.append((phi, phi))
                    if dd > d.radii[i] + d.radii[j]:
                        phi = th + sign * math.acos((d.radii[i] + d.radii[j]) / dd)
                        cands.append((phi, phi + math.pi))
                for pi_, pj_ in cands:
                    for si in (1, -1):
                        for sj in (1, -1):
                            sw_i = (si * (pi_ - a_s)) % (2 * math.pi) * si
                            sw_j = (sj * (a_g - pj_)) % (2 * math.pi) * sj
                            pts = np.concatenate([
                                seg_pts(s, on(i, a_s)), arc_pts(c0, d.radii[i], a_s, sw_i),
                                seg_pts(on(i, pi_), on(j, pj_)),
                                arc_pts(c1, d.radii[j], pj_, sw_j), seg_pts(on(j, a_g), g),
                            ])
                            if free(pts):
                                length = (np.linalg.norm(on(i, a_s) - s)
                                          + d.radii[i] * abs(sw_i)
                                          + np.linalg.norm(on(j, pj_) - on(i, pi_))
                                          + d.radii[j] * abs(sw_j)
                                          + np.linalg.norm(g - on(j, a_g)))
                                best = min(best, float(length))
    for i in (0, 1):
        for a_s in tangents_from(s, i):
            for a_g in tangents_from(g, i):
                for si in (1, -1):
                    sw = (si * (a_g - a_s)) % (2 * math.pi) * si
                    pts = np.concatenate([seg_pts(s, on(i, a_s)),
                                          arc_pts(d.centres[i], d.radii[i], a_s, sw),
                                          seg_pts(on(i, a_g), g)])
                    if free(pts):
                        length = (np.linalg.norm(on(i, a_s) - s) + d.radii[i] * abs(sw)
                                  + np.linalg.norm(g - on(i, a_g)))
                        best = min(best, float(length))
    return best


def test_free_straight_line_is_returned_directly() -> None:
    got = shortest_path_among_discs(discs([(0.0, 5.0)], [1.0]), (-10, 0), (10, 0))
    assert got.length_m == pytest.approx(20.0)
    assert got.pieces == (("segment", (-10.0, 0.0, 10.0, 0.0)),)


def test_overlapping_discs_are_passed_around_their_union() -> None:
    # a wall of three overlapping discs across the straight line
    d = discs([(0.0, -2.0), (0.0, 0.0), (0.0, 2.0)], [1.5, 1.5, 1.5])
    got = shortest_path_among_discs(d, (-10.0, 0.0), (10.0, 0.0))
    assert_outside(got.waypoints, d)
    # by symmetry it goes around the top (or bottom) disc: one-disc formula about (0, +-2)
    c = np.array([0.0, 2.0])
    s, g = np.array([-10.0, 0.0]), np.array([10.0, 0.0])
    dd = float(np.linalg.norm(s - c))
    a_s = math.atan2(*(s - c)[::-1]) - math.acos(1.5 / dd)
    a_g = math.atan2(*(g - c)[::-1]) + math.acos(1.5 / dd)
    expect = 2 * math.sqrt(dd**2 - 1.5**2) + 1.5 * ((a_s - a_g) % (2 * math.pi))
    assert got.length_m == pytest.approx(expect, rel=1e-9)


def test_tangent_point_inside_another_disc_is_not_used() -> None:
    # a big disc with a small one overlapping its top: the tangent points on the big disc's top
    # lie inside the small disc, so the path must wrap around the small one
    d = discs([(0.0, 0.0), (0.0, 2.6)], [2.5, 1.0])
    got = shortest_path_among_discs(d, (-10.0, 1.0), (10.0, 1.0))
    assert_outside(got.waypoints, d)
    assert got.length_m == pytest.approx(brute_force_two_discs(d, np.array([-10.0, 1.0]),
                                                               np.array([10.0, 1.0])), rel=1e-6)


# --- unreachable goals ------------------------------------------------------------------------


def test_goal_inside_an_inflated_disc_raises_naming_the_landmark() -> None:
    lm = one_landmark_map((5.0, 0.0), 1.0, lid=7)
    with pytest.raises(UnreachableGoalError, match=r"goal .* inside the inflated disc of landmark "
                                                   r"id 7") as info:
        TangentPlanner().plan(lm, (0.0, 0.0, 0.0), (5.5, 0.3))
    assert info.value.kind == "goal_inside"
    assert info.value.landmark_ids == (7,)
    assert isinstance(info.value, PlanningError)


def test_start_inside_an_inflated_disc_raises() -> None:
    lm = one_landmark_map((0.0, 0.0), 1.0, lid=3)
    with pytest.raises(UnreachableGoalError, match=r"start .* landmark id 3") as info:
        TangentPlanner().plan(lm, (0.2, 0.0, 0.0), (10.0, 0.0))
    assert info.value.kind == "start_inside"


def ring(n: int, radius: float, disc_r: float, centre: tuple[float, float] = (0.0, 0.0)) -> Discs:
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    c = np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], 1)
    return Discs(c, np.full(n, disc_r), np.arange(100, 100 + n))


def test_goal_enclosed_by_a_ring_of_discs_is_reported() -> None:
    d = ring(12, 6.0, 2.0)  # neighbouring centres 3.1 m apart, radii 2: closed ring
    with pytest.raises(UnreachableGoalError, match=r"goal .* is enclosed") as info:
        shortest_path_among_discs(d, (20.0, 0.0), (0.0, 0.0))
    assert info.value.kind == "enclosed"
    assert set(info.value.landmark_ids) <= set(range(100, 112))
    assert len(info.value.landmark_ids) >= 6


def test_start_enclosed_is_reported_as_the_start() -> None:
    d = ring(12, 6.0, 2.0, centre=(30.0, 0.0))
    with pytest.raises(UnreachableGoalError, match=r"start .* is enclosed"):
        shortest_path_among_discs(d, (30.0, 0.0), (0.0, 0.0))


def test_grid_certificate_finds_the_enclosed_side() -> None:
    d = ring(12, 6.0, 2.0)
    assert separated_by_grid(d, np.array([20.0, 0.0]), np.array([0.0, 0.0])) == "goal"
    assert separated_by_grid(d, np.array([0.0, 0.0]), np.array([20.0, 0.0])) == "start"
    d_gap = Discs(d.centres[1:], d.radii[1:], d.ids[1:])
    assert separated_by_grid(d_gap, np.array([20.0, 0.0]), np.array([0.0, 0.0])) is None


def test_barely_closed_ring_is_proved_enclosed_by_the_full_graph() -> None:
    # neighbours overlap by 1 mm: the grid certificate leaks, the exact graph search does not
    n, R = 12, 6.0
    chord = 2 * R * math.sin(math.pi / n)
    d = ring(n, R, chord / 2 + 5e-4)
    assert separated_by_grid(d, np.array([20.0, 0.0]), np.array([0.0, 0.0])) is None
    with pytest.raises(UnreachableGoalError, match=r"goal .* is enclosed") as info:
        shortest_path_among_discs(d, (20.0, 0.0), (0.0, 0.0))
    assert set(info.value.landmark_ids) <= set(range(100, 112))


def test_ring_with_a_gap_is_passed_through() -> None:
    d = ring(12, 6.0, 2.0)
    keep = np.arange(12) != 0  # remove the disc on the +x side
    d = Discs(d.centres[keep], d.radii[keep], d.ids[keep])
    got = shortest_path_among_discs(d, (20.0, 0.0), (0.0, 0.0))
    assert got.length_m < 20.5
    assert_outside(got.waypoints, d)


# --- discs and checks -------------------------------------------------------------------------


def test_inflation_uses_width_robot_radius_and_largest_std() -> None:
    lm = LandmarkMap(
        ids=np.array([1, 2]), means=np.zeros((2, 2)) + [[0, 0], [10, 0]],
        covs=np.array([[[0.04, 0.0], [0.0, 0.01]], [[0.02, 0.01], [0.01, 0.02]]]),
        signatures=np.array([[1.0, 0.0], [2.0, 0.0]]), counts=np.array([1, 1]),
    )
    d = landmark_discs(lm, robot_radius_m=0.5, k_sigma=3.0)
    assert d.radii == pytest.approx([0.5 + 0.5 + 3 * 0.2, 1.0 + 0.5 + 3 * math.sqrt(0.03)])
    assert max_std_m(lm.covs) == pytest.approx([0.2, math.sqrt(0.03)])
    assert landmark_discs(lm, 0.0, 0.0).radii == pytest.approx([0.5, 1.0])


def test_kd_tree_collision_path_matches_dense_brute_force() -> None:
    rng = np.random.default_rng(3)
    n, m = 120, 30_000  # m * n above the dense limit: the KD-tree path runs
    d = Discs(rng.uniform(0, 100, (n, 2)), rng.uniform(0.1, 2.5, n), np.arange(n))
    p0, p1 = rng.uniform(0, 100, (m, 2)), rng.uniform(0, 100, (m, 2))
    ex = rng.integers(-1, n, m)
    got = segments_blocked(p0, p1, d, ex, np.full(m, -1))
    dist = point_segment_distance(d.centres[None], p0[:, None], p1[:, None])
    hit = dist < d.radii[None] - 1e-9
    hit[np.arange(m), ex] &= ex < 0
    np.testing.assert_array_equal(got, hit.any(axis=1))


def test_point_polyline_distance_matches_brute_force() -> None:
    rng = np.random.default_rng(4)
    line = np.cumsum(rng.normal(size=(60, 2)) * [3.0, 0.5], axis=0)
    pts = rng.uniform(line.min(0) - 5, line.max(0) + 5, (500, 2))
    brute = point_segment_distance(pts[:, None], line[None, :-1], line[None, 1:]).min(axis=1)
    np.testing.assert_allclose(point_polyline_distance(pts, line), brute, rtol=0, atol=1e-12)


def test_polyline_clearance_is_signed() -> None:
    d = discs([(0.0, 1.0), (5.0, -0.5)], [0.5, 1.0])
    m, per = polyline_clearance(np.array([[-5.0, 0.0], [10.0, 0.0]]), d)
    assert per == pytest.approx([0.5, -0.5])
    assert m == pytest.approx(-0.5)


# --- driving ----------------------------------------------------------------------------------


def test_tangent_plan_is_driven_closely_on_an_easy_map() -> None:
    lm = one_landmark_map((20.0, 1.0), 1.0)
    path = TangentPlanner().plan(lm, (0.0, 0.0, 0.0), (40.0, 0.0))
    assert path.reached
    assert path.max_deviation_m < 0.5
    assert path.length_m == pytest.approx(float(np.hypot(*np.diff(path.driven[:, :2], axis=0).T)
                                                .sum()))
    assert path.planned_length_m >= 40.0
    assert np.linalg.norm(path.driven[-1, :2] - [40.0, 0.0]) < 1.0
    assert path.clearance_m > 0.0
    assert path.planner == "tangent"


def test_tangent_plan_without_landmarks_is_a_straight_drive() -> None:
    path = TangentPlanner().plan(LandmarkMap.empty(), (0.0, 0.0, 0.0), (30.0, 0.0))
    assert path.reached and path.planned_length_m == pytest.approx(30.0)
    assert np.abs(path.driven[:, 1]).max() < 1e-9
    assert path.clearance_m == math.inf


def test_tangent_reports_a_goal_the_vehicle_cannot_reach() -> None:
    # the goal is 2 m to the side: the plan exists but the car (turning radius 8 m) keeps
    # orbiting; the budget runs out and the path says so
    cfg = TangentConfig(drive=DriveConfig(max_length_factor=1.0, max_length_extra_m=60.0))
    path = TangentPlanner(cfg).plan(LandmarkMap.empty(), (0.0, 0.0, 0.0), (0.0, 2.0))
    assert not path.reached
    assert "did not reach the goal" in path.reason


# --- the paper's planner ----------------------------------------------------------------------

TURN = 30 * DEG
GATE = 1 * DEG


@pytest.mark.parametrize(
    ("landmark", "turn", "delta"),
    [
        ((8.0, -0.05), "left", +TURN),  # bearing slightly negative (to the right): turn left
        ((8.0, +0.05), "right", -TURN),  # slightly positive (to the left): turn right
        ((8.0, 0.0), "right", -TURN),  # exactly ahead: bearing 0 is in [0, Theta]: right
    ],
)
def test_check_steering_turns_away_from_a_landmark_dead_ahead(
    landmark: tuple[float, float], turn: str, delta: float
) -> None:
    dec = check_steering((0.0, 0.0, 0.0), np.array([landmark]), 0.3, 10.0, TURN, GATE)
    assert dec.turn == turn
    assert dec.sub_target == 0
    assert dec.heading_cmd_rad == pytest.approx(0.3 + delta)


@pytest.mark.parametrize(
    "landmarks",
    [
        np.zeros((0, 2)),
        np.array([[8.0, 0.5]]),  # 3.6 degrees off: not dead ahead
        np.array([[12.0, 0.0]]),  # beyond rmax
        np.array([[-5.0, 0.0]]),  # behind
    ],
)
def test_check_steering_keeps_the_heading_otherwise(landmarks: np.ndarray) -> None:
    dec = check_steering((0.0, 0.0, 0.0), landmarks, 0.3, 10.0, TURN, GATE)
    assert dec.turn == "none" and dec.sub_target is None
    assert dec.heading_cmd_rad == 0.3


def test_check_steering_uses_the_robot_heading_and_the_nearest_candidate() -> None:
    pose = (1.0, 1.0, math.pi / 2)  # facing +y: "slightly negative" is slightly towards +x
    lms = np.array([[1.05, 8.0], [0.97, 5.0]])
    dec = check_steering(pose, lms, 0.0, 10.0, TURN, GATE)
    assert dec.sub_target == 1 and dec.turn == "right"
    dec = check_steering(pose, lms, 0.0, 10.0, TURN, GATE, ignore=1)
    assert dec.sub_target == 0 and dec.turn == "left"


def test_paper_planner_drives_straight_without_landmarks() -> None:
    path = PaperPlanner().plan(LandmarkMap.empty(), (0.0, 0.0, 0.0), (40.0, 0.0))
    assert path.reached
    assert np.abs(path.driven[:, 1]).max() < 1e-9
    assert path.length_m == pytest.approx(39.0, abs=0.1)  # stops within 1 m of the goal
    assert path.waypoints.tolist() == [[0.0, 0.0], [40.0, 0.0]]


@pytest.mark.parametrize(("y", "side"), [(-0.1, +1.0), (0.1, -1.0)])
def test_paper_planner_avoids_and_retargets(y: float, side: float) -> None:
    lm = one_landmark_map((9.0, y), 0.5)
    path = PaperPlanner().plan(lm, (0.0, 0.0, 0.0), (50.0, 0.0))
    assert path.reached
    assert "1 sub-target" in path.reason
    xy = path.driven[:, :2]
    near = np.abs(xy[:, 0] - 9.0) < 0.1
    assert np.all(side * (xy[near, 1] - y) > 1.0)  # passes the landmark on the far side
    # waypoints: start, turn point, re-target point (landmark behind), goal
    assert path.waypoints.shape == (4, 2)
    k = int(np.argmin(np.linalg.norm(xy - path.waypoints[2], axis=1)))
    pose = path.driven[k]
    bearing = math.atan2(y - pose[1], 9.0 - pose[0]) - pose[2]
    assert abs(math.remainder(bearing, 2 * math.pi)) > 89 * DEG  # it is behind the robot
    # after re-targeting the robot heads back towards the goal
    after = xy[:, 0] > path.waypoints[2, 0] + 15.0
    heading_to_goal = np.arctan2(-xy[after, 1], 50.0 - xy[after, 0])
    assert np.abs(path.driven[after, 2] - heading_to_goal).max() < 10 * DEG


def test_paper_planner_ignores_landmark_size() -> None:
    # a 3 m wide landmark 0.5 m off the line is not "dead ahead": the robot drives into it
    lm = one_landmark_map((10.0, -0.5), 3.0)
    path = PaperPlanner().plan(lm, (0.0, 0.0, 0.0), (30.0, 0.0))
    assert path.reached
    assert path.clearance_m < 0.0
    ev = evaluate_path(path, lm.means, lm.signatures[:, 0], 0.5)
    assert ev.collisions == 1 and ev.min_clearance_m == pytest.approx(path.clearance_m)


def test_paper_planner_reports_failure_instead_of_raising() -> None:
    # goal inside the vehicle's turning circle: it orbits and the step budget runs out
    cfg = PaperConfig(drive=DriveConfig(max_length_factor=1.0, max_length_extra_m=80.0))
    path = PaperPlanner(cfg).plan(LandmarkMap.empty(), (0.0, 0.0, 0.0), (0.0, 3.0))
    assert not path.reached
    assert "did not reach the goal" in path.reason
    assert path.length_m == pytest.approx(83.0, abs=0.2)


# --- interface --------------------------------------------------------------------------------


def test_registry_builds_both_planners() -> None:
    assert {"paper", "tangent"} <= set(available_planners())
    for name in ("paper", "tangent"):
        p = get_planner(name)
        assert isinstance(p, Planner)
        assert p.name == name
        path = p.plan(LandmarkMap.empty(), (0.0, 0.0, 0.0), (10.0, 0.0))
        assert isinstance(path, Path) and path.planner == name


def test_unknown_planner_lists_the_available_ones() -> None:
    with pytest.raises(InputError, match=r"unknown planner 'rrt'.*paper.*tangent"):
        get_planner("rrt")


def test_bad_start_is_an_input_error() -> None:
    with pytest.raises(InputError):
        TangentPlanner().plan(LandmarkMap.empty(), (0.0, 0.0), (1.0, 1.0))  # type: ignore[arg-type]


def test_path_arrays_are_read_only() -> None:
    path = get_planner("tangent").plan(LandmarkMap.empty(), (0.0, 0.0, 0.0), (10.0, 0.0))
    with pytest.raises(ValueError):
        path.waypoints[0, 0] = 1.0


# --- true world -------------------------------------------------------------------------------


def test_true_shortest_path_is_the_tangent_planner_without_uncertainty() -> None:
    pos, widths = np.array([[10.0, 0.2], [20.0, -0.4]]), np.array([1.0, 2.0])
    truth = true_shortest_path(pos, widths, 0.5, (0.0, 0.0, 0.0), (30.0, 0.0))
    geo = shortest_path_among_discs(discs([(10.0, 0.2), (20.0, -0.4)], [1.0, 1.5]),
                                    (0.0, 0.0), (30.0, 0.0))
    assert truth.planned_length_m == pytest.approx(geo.length_m, rel=1e-12)
    lm = truth_map(pos, widths)
    assert lm.ids.tolist() == [0, 1]


def test_evaluate_path_counts_the_true_discs_entered() -> None:
    driven = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    pos = np.array([[5.0, 0.8], [15.0, -3.0], [18.0, 0.2]])
    ev = evaluate_path(driven, pos, np.array([1.0, 1.0, 0.2]), 0.5)
    # gaps: 0.8 - 1.0 = -0.2, 3.0 - 1.0 = 2.0, 0.2 - 0.6 = -0.4
    assert ev.collisions == 2
    assert ev.colliding_indices == (0, 2)
    assert ev.min_clearance_m == pytest.approx(-0.4)
    ev = evaluate_path(driven, pos[1:2], np.array([1.0]), 0.5)
    assert ev.collisions == 0 and ev.min_clearance_m == pytest.approx(2.0)
