"""Property tests of mrslam.planning against a slow, obviously-correct reference."""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from tangent_reference import reference_shortest_path

from mrslam.planning import (
    DiscPath,
    Discs,
    UnreachableGoalError,
    check_steering,
    evaluate_path,
    shortest_path_among_discs,
)

TWO_PI = 2 * math.pi
TOL = 1e-9


def _seg_dist(c: np.ndarray, p: np.ndarray, q: np.ndarray) -> float:
    d = q - p
    L2 = float(d @ d)
    t = 0.0 if L2 == 0.0 else min(1.0, max(0.0, float((c - p) @ d) / L2))
    return float(np.linalg.norm(c - (p + t * d)))


def _arc_dist(c: np.ndarray, centre: np.ndarray, r: float, a0: float, sweep: float) -> float:
    """Distance from ``c`` to the ccw arc of circle (centre, r) from a0 over sweep."""
    v = c - centre
    d = float(np.linalg.norm(v))
    ang = math.atan2(v[1], v[0])
    if d > 0 and (ang - a0) % TWO_PI <= sweep:
        return abs(d - r)
    ends = [centre + r * np.array([math.cos(a), math.sin(a)]) for a in (a0, a0 + sweep)]
    return min(float(np.linalg.norm(c - e)) for e in ends)


def reference_length(d: Discs, s: np.ndarray, g: np.ndarray) -> float:
    """Tangent graph with every pair, every tangent, arcs between *all* node pairs of a disc,
    loop-by-loop collision checks and networkx Dijkstra. ``inf`` when there is no path."""
    n = len(d)
    c, r = d.centres, d.radii
    G = nx.Graph()
    nodes: list[tuple[int, float]] = []  # (disc, angle)
    pos: dict[object, np.ndarray] = {"s": s, "g": g}

    def free_seg(p: np.ndarray, q: np.ndarray, skip: tuple[int, ...]) -> bool:
        return all(_seg_dist(c[k], p, q) >= r[k] - TOL for k in range(n) if k not in skip)

    def add_node(i: int, a: float) -> int:
        nodes.append((i, a % TWO_PI))
        key = len(nodes) - 1
        pos[key] = c[i] + r[i] * np.array([math.cos(a), math.sin(a)])
        return key

    def add_seg(ka: object, kb: object, skip: tuple[int, ...]) -> None:
        p, q = pos[ka], pos[kb]
        if free_seg(p, q, skip):
            G.add_edge(ka, kb, weight=float(np.linalg.norm(q - p)))

    if free_seg(s, g, ()):
        return float(np.linalg.norm(g - s))
    for name, p in (("s", s), ("g", g)):
        for i in range(n):
            v = p - c[i]
            dd = float(np.linalg.norm(v))
            if dd <= r[i]:
                continue
            base, a = math.atan2(v[1], v[0]), math.acos(r[i] / dd)
            for ang in (base + a, base - a):
                add_seg(name, add_node(i, ang), (i,))
    for i, j in itertools.combinations(range(n), 2):
        dv = c[j] - c[i]
        dd = float(np.linalg.norm(dv))
        th = math.atan2(dv[1], dv[0])
        if dd > abs(r[i] - r[j]) + TOL:
            for sg in (1, -1):
                phi = th + sg * math.acos((r[i] - r[j]) / dd)
                add_seg(add_node(i, phi), add_node(j, phi), (i, j))
        if dd > r[i] + r[j] + TOL:
            for sg in (1, -1):
                phi = th + sg * math.acos((r[i] + r[j]) / dd)
                add_seg(add_node(i, phi), add_node(j, phi + math.pi), (i, j))
    for i in range(n):
        on = [k for k, (di, _) in enumerate(nodes) if di == i and k in G]
        for ka, kb in itertools.permutations(on, 2):
            a0, a1 = nodes[ka][1], nodes[kb][1]
            sweep = (a1 - a0) % TWO_PI
            if all(_arc_dist(c[k], c[i], r[i], a0, sweep) >= r[k] - 1e-7
                   for k in range(n) if k != i):
                w = r[i] * sweep
                if not G.has_edge(ka, kb) or G[ka][kb]["weight"] > w:
                    G.add_edge(ka, kb, weight=w)
    if "s" not in G or "g" not in G:
        return math.inf
    try:
        return float(nx.dijkstra_path_length(G, "s", "g"))
    except nx.NetworkXNoPath:
        return math.inf


@st.composite
def small_maps(draw: st.DrawFn, max_discs: int = 6) -> tuple[Discs, np.ndarray, np.ndarray]:
    n = draw(st.integers(1, max_discs))
    xy = st.floats(-8.0, 8.0, allow_nan=False)
    centres = np.array([[draw(xy), draw(st.floats(-4.0, 4.0))] for _ in range(n)])
    radii = np.array([draw(st.floats(0.3, 3.0)) for _ in range(n)])
    s = np.array([draw(st.floats(-12.0, 0.0)), draw(st.floats(-3.0, 3.0))])
    g = np.array([12.0, draw(st.floats(-3.0, 3.0))])
    return Discs(centres, radii, np.arange(n)), s, g


def _outside(points: np.ndarray, d: Discs, tol: float) -> float:
    gap = np.hypot(*(points[:, None, :] - d.centres[None]).transpose(2, 0, 1)) - d.radii
    return float(gap.min())


def _clear_of(d: Discs, p: np.ndarray, margin: float = 1e-3) -> bool:
    return bool(np.all(np.hypot(*(d.centres - p).T) - d.radii > margin))


@settings(max_examples=50, deadline=None)
@given(small_maps())
def test_tangent_length_equals_the_slow_reference(case: tuple[Discs, np.ndarray, np.ndarray]
                                                  ) -> None:
    d, s, g = case
    assume(_clear_of(d, s) and _clear_of(d, g))
    ref = reference_length(d, s, g)
    try:
        got = shortest_path_among_discs(d, s, g)
    except UnreachableGoalError as exc:
        assert exc.kind == "enclosed"
        assert ref == math.inf
        return
    assert got.length_m == pytest.approx(ref, rel=1e-7, abs=1e-7)
    assert got.length_m >= float(np.linalg.norm(g - s)) - 1e-9


def _same_answer(got: DiscPath, ref: DiscPath) -> None:
    """Same length, same pieces (segments and arcs), same densified waypoints."""
    assert got.length_m == pytest.approx(ref.length_m, rel=1e-9, abs=1e-9)
    assert [k for k, _ in got.pieces] == [k for k, _ in ref.pieces]
    for (_, a), (_, b) in zip(got.pieces, ref.pieces, strict=True):
        assert np.allclose(a, b, rtol=0.0, atol=1e-7)
    assert got.waypoints.shape == ref.waypoints.shape
    assert np.allclose(got.waypoints, ref.waypoints, rtol=0.0, atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(5, 60), st.integers(1, 4))
def test_planned_geometry_never_enters_a_disc_and_matches_the_unpruned_planner(
    seed: int, n: int, neighbours: int
) -> None:
    rng = np.random.default_rng(seed)
    side = 6.0 * math.sqrt(n)
    big = rng.uniform(size=n) < 0.15  # a few large discs next to small ones
    d = Discs(rng.uniform(0, side, (n, 2)),
              np.where(big, rng.uniform(2.0, 8.0, n), rng.uniform(0.3, 2.0, n)), np.arange(n))
    s, g = np.array([-9.0, -9.0]), np.array([side + 9.0, side + 9.0])
    assume(_clear_of(d, s) and _clear_of(d, g))
    try:
        pruned = shortest_path_among_discs(d, s, g, spacing_m=0.1)
    except UnreachableGoalError as exc:
        with pytest.raises(UnreachableGoalError) as ref_exc:
            reference_shortest_path(d, s, g, neighbours=n)
        assert ref_exc.value.kind == exc.kind
        return
    # the planner before visibility pruning, with every pair in its first phase and with few
    full = reference_shortest_path(d, s, g, neighbours=n, spacing_m=0.1)
    _same_answer(pruned, full)
    _same_answer(pruned, reference_shortest_path(d, s, g, neighbours=neighbours, spacing_m=0.1))
    assert _outside(pruned.waypoints, d, 1e-6) >= -1e-6
    # the pieces join up and their length is the reported one
    w = pruned.waypoints
    assert np.allclose(w[0], s) and np.allclose(w[-1], g)
    assert np.hypot(*np.diff(w, axis=0).T).max() <= 0.1 + 1e-9
    assert pruned.length_m >= float(np.hypot(*np.diff(w, axis=0).T).sum()) - 1e-9


def _landmark_field(n: int, seed: int) -> tuple[Discs, np.ndarray, np.ndarray]:
    """``n`` discs at the density of the mission maps (one per 64 m^2), radii 0.6-3 m (width,
    robot and 3 sigma) and one in ten up to 18 m (a landmark seen once, as the merged maps
    have), start and goal near opposite corners outside every disc."""
    rng = np.random.default_rng(seed)
    side = 8.0 * math.sqrt(n)
    c = rng.uniform(0.0, side, (n, 2))
    r = np.where(rng.uniform(size=n) < 0.1, rng.uniform(3.0, 18.0, n), rng.uniform(0.6, 3.0, n))
    s, g = np.array([0.03 * side, 0.05 * side]), np.array([0.97 * side, 0.9 * side])
    keep = (np.hypot(*(c - s).T) > r + 0.5) & (np.hypot(*(c - g).T) > r + 0.5)
    return Discs(c[keep], r[keep], np.flatnonzero(keep)), s, g


@pytest.mark.parametrize("n", [35, 60, 100, 200])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pruned_tangent_planner_gives_the_same_answers_as_before(n: int, seed: int) -> None:
    """Issue 15: visibility pruning and the growing bound change no answer on 35-200 landmark
    maps (the reference is the planner as it was, kept in ``tangent_reference.py``)."""
    d, s, g = _landmark_field(n, seed)
    try:
        ref = reference_shortest_path(d, s, g)
    except UnreachableGoalError as exc:
        with pytest.raises(UnreachableGoalError) as got_exc:
            shortest_path_among_discs(d, s, g)
        assert got_exc.value.kind == exc.kind
        return
    _same_answer(shortest_path_among_discs(d, s, g), ref)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-15, 15), st.floats(-15, 15)), min_size=0, max_size=12),
    st.floats(-math.pi, math.pi),
    st.floats(2.0, 60.0),
)
def test_check_steering_follows_the_notes_rule(
    landmarks: list[tuple[float, float]], heading: float, turn_deg: float
) -> None:
    pts = np.array(landmarks, dtype=float).reshape(-1, 2)
    pose = (0.5, -0.25, heading)
    turn, gate, rmax = math.radians(turn_deg), math.radians(1.0), 10.0
    dec = check_steering(pose, pts, 0.1, rmax, turn, gate)
    d = np.hypot(pts[:, 0] - pose[0], pts[:, 1] - pose[1])
    b = np.array([math.remainder(math.atan2(y - pose[1], x - pose[0]) - heading, TWO_PI)
                  for x, y in pts])
    ahead = (d <= rmax) & (np.abs(b) < gate)
    if not ahead.any():
        assert dec.sub_target is None and dec.heading_cmd_rad == 0.1
        return
    assert dec.sub_target is not None
    assert ahead[dec.sub_target] and d[dec.sub_target] == pytest.approx(d[ahead].min())
    if b[dec.sub_target] < 0:
        assert dec.turn == "left" and dec.heading_cmd_rad == pytest.approx(0.1 + turn)
    else:
        assert dec.turn == "right" and dec.heading_cmd_rad == pytest.approx(0.1 - turn)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_evaluate_path_collisions_agree_with_clearance(seed: int) -> None:
    rng = np.random.default_rng(seed)
    driven = np.cumsum(rng.normal(size=(40, 2)), axis=0)
    pos = rng.uniform(driven.min(0) - 3, driven.max(0) + 3, (15, 2))
    widths = rng.uniform(0.2, 2.0, 15)
    ev = evaluate_path(driven, pos, widths, 0.3)
    t = np.linspace(0, 1, 200)[:, None]
    dense = np.concatenate([driven[i] + t * (driven[i + 1] - driven[i])
                            for i in range(len(driven) - 1)])
    gap = np.hypot(*(dense[:, None] - pos[None]).transpose(2, 0, 1)) - (widths / 2 + 0.3)
    assert ev.min_clearance_m <= gap.min() + 1e-12
    assert ev.min_clearance_m == pytest.approx(gap.min(), abs=0.05)
    assert (ev.collisions == 0) == (ev.min_clearance_m >= -1e-9)
    for i in ev.colliding_indices:
        assert gap[:, i].min() < 0.05
