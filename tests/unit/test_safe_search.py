"""The safe planner's hybrid A* search: its cut-off certificate and the escape it skips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mrslam.planning.curvature as curvature
from mrslam.planning import SafeConfig, SafePlanner, UnreachableGoalError
from mrslam.planning.curvature import _HybridAStar, _margins_near, hybrid_astar
from mrslam.planning.discs import Discs
from mrslam.planning.occupancy import Occupancy
from mrslam.planning.tangent import separated_by_grid


def ring(n: int, radius_m: float, gap_m: float, phase_rad: float = 0.0) -> Discs:
    """``n`` equal discs on a circle about the origin, ``gap_m`` apart (edge to edge)."""
    chord = 2.0 * radius_m * math.sin(math.pi / n)
    a = phase_rad + np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return Discs(np.stack([radius_m * np.cos(a), radius_m * np.sin(a)], 1),
                 np.full(n, 0.5 * (chord - gap_m)), np.arange(n))


def test_goal_sealed_on_the_grid_is_answered_after_the_certificate(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # gaps of 0.2 m: open among the discs (no enclosure certificate), closed on the 0.25 m grid
    # (a cell is blocked within radius + 0.18 m): no search on it reaches the goal
    d = ring(16, 12.0, 0.2)
    start, goal = (40.0, 0.0, math.pi), (0.0, 0.0)
    assert separated_by_grid(d, np.array(start[:2]), np.array(goal)) is None
    cfg = SafeConfig(max_expansions=3 * curvature.CERTIFY_AFTER // 2)
    with pytest.raises(UnreachableGoalError, match="not connected to the start's") as info:
        SafePlanner(cfg).plan_among(d, start, goal)
    assert info.value.kind == "not_drivable"
    assert f"after {curvature.CERTIFY_AFTER} expansions" in str(info.value)
    # the same answer as spending the whole budget
    monkeypatch.setattr(curvature, "CERTIFY_AFTER", cfg.max_expansions + 1)
    with pytest.raises(UnreachableGoalError, match="exhausted the budget") as info:
        SafePlanner(cfg).plan_among(d, start, goal)
    assert info.value.kind == "not_drivable"


@settings(max_examples=12, deadline=None)
@given(gap_m=st.floats(0.0, 1.2), n=st.integers(10, 18), ring_m=st.floats(9.0, 15.0),
       start_deg=st.floats(-20.0, 20.0))
def test_a_search_that_finds_the_goal_is_never_certified_cut_off(
        gap_m: float, n: int, ring_m: float, start_deg: float) -> None:
    # a ring about the goal, the start facing the goal from outside: found through gaps the grid
    # keeps open, sealed by the ones it closes; around the threshold both happen
    d = ring(n, ring_m, gap_m, phase_rad=math.pi / n)
    start = (30.0, 30.0 * math.tan(math.radians(start_deg)), math.pi + math.radians(start_deg))
    goal = np.zeros(2)
    cfg = SafeConfig(turning_radius_factor=1.0, max_expansions=4000)
    occ = Occupancy(d, np.stack([np.asarray(start[:2]), goal]), cfg.grid_m, cfg.pad_m)
    search = _HybridAStar(occ, start, goal, cfg, None)
    found, _ = search.run()
    if found is not None:
        assert not search.goal_cut_off()


@pytest.mark.parametrize(("gap_m", "found"), [(0.2, False), (0.8, True)])
def test_gaps_the_grid_closes_are_certified_and_open_ones_found(gap_m: float, found: bool) -> None:
    d = ring(12, 10.0, gap_m, phase_rad=math.pi / 12)
    start, goal = (30.0, 3.0, math.pi - 0.1), np.zeros(2)
    cfg = SafeConfig(turning_radius_factor=1.0, max_expansions=4000)
    occ = Occupancy(d, np.stack([np.asarray(start[:2]), goal]), cfg.grid_m, cfg.pad_m)
    search = _HybridAStar(occ, start, goal, cfg, None)
    assert (search.run()[0] is not None) == found
    assert search.goal_cut_off() == (not found)


def test_certificate_counts_the_escape_zone_as_free() -> None:
    # the start inside a sealed ring's wall: cut off without the escape, not with one that
    # reaches out of the wall
    d = ring(16, 12.0, 0.2)
    start, goal = (12.0, 0.0, 0.0), np.array([40.0, 0.0])
    cfg = SafeConfig(turning_radius_factor=1.0)
    occ = Occupancy(d, np.stack([np.asarray(start[:2]), goal]), cfg.grid_m, cfg.pad_m)
    body = Discs(d.centres, 0.5 * d.radii, d.ids)
    assert _HybridAStar(occ, start, goal, cfg, None).goal_cut_off()
    assert not _HybridAStar(occ, start, goal, cfg, (body, 8.0)).goal_cut_off()


@pytest.mark.parametrize("seed", range(4))
def test_escape_is_skipped_only_where_it_is_the_tight_search_again(seed: int) -> None:
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.0, 60.0, (25, 2))
    radii = rng.uniform(0.5, 2.5, 25)
    d = Discs(centres, radii, np.arange(25))
    body = Discs(centres, 0.6 * radii, d.ids)
    cfg = SafeConfig(turning_radius_factor=1.0, max_expansions=20_000)
    esc_m = 8.0
    seen = set()
    for _ in range(12):
        start = (*rng.uniform(0.0, 60.0, 2), rng.uniform(-math.pi, math.pi))
        goal = rng.uniform(0.0, 60.0, 2)
        if np.any(np.hypot(*(centres - start[:2]).T) < radii + 0.5) or np.any(
                np.hypot(*(centres - goal).T) < radii + 0.5):
            continue
        occ = Occupancy(d, np.stack([np.asarray(start[:2]), goal]), cfg.grid_m, cfg.pad_m)
        near = _margins_near(occ, start, esc_m)
        seen.add(near)
        if near:
            continue
        plans = []
        for esc in (None, (body, esc_m)):
            try:
                plans.append(hybrid_astar(occ, start, goal, cfg, esc).waypoints)
            except UnreachableGoalError as exc:
                plans.append(exc.kind)
        if isinstance(plans[0], str):
            assert plans[0] == plans[1]
        else:
            np.testing.assert_array_equal(plans[0], plans[1])
    # a start beside a disc needs the escape
    j = int(np.argmax(radii))
    beside = (float(centres[j, 0] + radii[j] + 1.0), float(centres[j, 1]), 0.0)
    occ = Occupancy(d, np.stack([np.asarray(beside[:2]), np.zeros(2)]), cfg.grid_m, cfg.pad_m)
    assert _margins_near(occ, beside, esc_m)
    assert False in seen
