"""Planning benchmark: every planner on random maps of 35, 200 and 1,000 landmarks, one
closed-loop drive (EKF localisation on the map, pure pursuit, true world with noise) per map, and
the tangent planner's geometric search alone on 3,000 landmarks.

Maps keep a constant landmark density (one per ``SPACING_M**2``) inside a square; widths are
uniform in 0.2-2 m, position covariances random with standard deviations 0.05-0.5 m. The true
world is the map perturbed by its own covariances, so each row also reports collisions with the
true landmarks. Start and goal sit near opposite corners, outside every inflated disc.

Targets, on process CPU time (``cpu_time_s``; wall time is reported too):

- issue 11: the safe planner plans on 1,000 landmarks in < 5 s; one closed-loop drive on a
  200-landmark map (planning included) takes < 1 s;
- issue 15: the tangent planner on 3,000 landmarks takes < 3 s (its answers equal the planner
  before pruning on 35-200 landmarks: ``tests/property/test_planning_props.py``).

Run: ``python benchmarks/bench_planning.py`` (prints a Markdown table and one line per target).
"""

from __future__ import annotations

import math
import time

import numpy as np

from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning import (
    ClosedLoopConfig,
    PaperPlanner,
    SafePlanner,
    TangentPlanner,
    UnreachableGoalError,
    drive_closed_loop,
    evaluate_path,
    landmark_discs,
)
from mrslam.sim.world import World

SIZES = (35, 200, 1000)
#: sizes planned by the tangent planner's geometric search only
TANGENT_ONLY_SIZES = (3000,)
SEEDS = (0, 1, 2)
SPACING_M = 8.0
ROBOT_RADIUS_M = 0.5
#: CPU-time targets [s] per (row kind, landmarks): issue 15 for the tangent planner on 3,000,
#: issue 11 for the safe planner on 1,000 and the closed-loop drive on 200
TARGETS_S = {("tangent", 3000): 3.0, ("safe", 1000): 5.0, ("safe, closed loop", 200): 1.0}
CLEAR_START_M = 10.0


def random_world(n: int, seed: int) -> tuple[LandmarkMap, np.ndarray, np.ndarray, tuple, tuple]:
    """A map of ``n`` landmarks, its true positions and widths, a start pose and a goal."""
    rng = np.random.default_rng(seed)
    side = SPACING_M * math.sqrt(n)
    means = rng.uniform(0.0, side, size=(n, 2))
    widths = rng.uniform(0.2, 2.0, size=n)
    std = rng.uniform(0.05, 0.5, size=(n, 2))
    ang = rng.uniform(0.0, math.pi, size=n)
    c, s = np.cos(ang), np.sin(ang)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    covs = R @ (std[:, :, None] ** 2 * np.eye(2)) @ np.swapaxes(R, -1, -2)
    noise = np.einsum("nij,nj->ni", np.linalg.cholesky(covs), rng.standard_normal((n, 2)))
    true_pos = means + noise
    lm = LandmarkMap(
        ids=np.arange(n, dtype=np.int64), means=means, covs=covs,
        signatures=np.stack([widths, rng.uniform(0.0, 3.0, n)], 1),
        counts=np.ones(n, np.int64),
    )
    start = (0.03 * side, 0.03 * side, math.pi / 4.0)  # facing the goal
    goal = (0.97 * side, 0.97 * side)
    # keep start and goal outside the inflated discs (drop the few landmarks on top of them)
    discs = landmark_discs(lm, ROBOT_RADIUS_M, 3.0)
    gap_s = np.hypot(*(discs.centres - start[:2]).T) - discs.radii
    gap_g = np.hypot(*(discs.centres - np.asarray(goal)).T) - discs.radii
    keep = (gap_s > 0.5) & (gap_g > 0.5)
    return lm.subset(keep), true_pos[keep], widths[keep], start, goal


def run() -> list[dict]:
    """One row per (planner, map size, seed)."""
    rows: list[dict] = []
    for n in SIZES:
        for seed in SEEDS:
            lm, true_pos, true_w, start, goal = random_world(n, seed)
            # rows are keyed by the nominal size (a few landmarks on start or goal are dropped)
            for planner in (TangentPlanner(), PaperPlanner(), SafePlanner()):
                t0, c0 = time.perf_counter(), time.process_time()
                try:
                    path = planner.plan(lm, start, goal)
                except UnreachableGoalError as exc:
                    rows.append({"planner": planner.name, "landmarks": n, "seed": seed,
                                 "planning_time_s": time.perf_counter() - t0,
                                 "reason": str(exc)})
                    continue
                ev = evaluate_path(path, true_pos, true_w, ROBOT_RADIUS_M)
                rows.append({
                    "planner": planner.name,
                    "landmarks": n,
                    "seed": seed,
                    "planning_time_s": path.planning_time_s,
                    "total_time_s": time.perf_counter() - t0,
                    "cpu_time_s": time.process_time() - c0,
                    "planned_length_m": path.planned_length_m,
                    "length_m": path.length_m,
                    "clearance_m": path.clearance_m,
                    "true_clearance_m": ev.min_clearance_m,
                    "true_collisions": ev.collisions,
                    "max_deviation_m": path.max_deviation_m,
                    "reached": path.reached,
                    "reason": path.reason,
                })
            rows.append(closed_loop_row(lm, true_pos, true_w, start, goal, seed, n))
    for n in TANGENT_ONLY_SIZES:
        for seed in SEEDS:
            rows.append(tangent_geometry_row(n, seed))
    for r in rows:
        target = TARGETS_S.get((str(r["planner"]), int(r["landmarks"])))
        if target is not None:
            r["target_cpu_s"] = target
            r["within_target"] = bool(r.get("cpu_time_s", math.inf) < target)
    return rows


def tangent_geometry_row(n: int, seed: int) -> dict:
    """The tangent planner's exact shortest path among the inflated discs (no driving)."""
    lm, _, _, start, goal = random_world(n, seed)
    planner = TangentPlanner()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        geo = planner.plan_geometry(lm, start[:2], goal)
    except UnreachableGoalError as exc:
        return {"planner": "tangent", "landmarks": n, "seed": seed,
                "planning_time_s": time.perf_counter() - t0,
                "cpu_time_s": time.process_time() - c0, "reason": str(exc)}
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"planner": "tangent", "landmarks": n, "seed": seed, "planning_time_s": wall,
            "total_time_s": wall, "cpu_time_s": cpu, "planned_length_m": geo.length_m,
            "reason": f"geometry only: {geo.segments_checked} segments checked, graph of "
                      f"{geo.nodes} nodes"}


def closed_loop_row(lm: LandmarkMap, true_pos: np.ndarray, true_w: np.ndarray, start: tuple,
                    goal: tuple, seed: int, n: int) -> dict:
    """One closed-loop drive of the safe planner, timed as a whole (planning included).

    A forward-only car cannot leave a start facing a cluster a few metres ahead (the random start
    sometimes is): landmarks within ``CLEAR_START_M`` of start and goal are removed for this row.
    """
    far = ((np.hypot(*(true_pos - np.asarray(start[:2])).T) > CLEAR_START_M)
           & (np.hypot(*(true_pos - np.asarray(goal)).T) > CLEAR_START_M))
    lm, true_pos, true_w = lm.subset(far), true_pos[far], true_w[far]
    n_true = true_pos.shape[0]
    world = World(ids=lm.ids.copy(), xy=true_pos, z=np.zeros(n_true), width=true_w)
    assoc = {int(i): k for k, i in enumerate(lm.ids)}
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        res = drive_closed_loop(SafePlanner(), lm, world, start, start, goal, ClosedLoopConfig(),
                                np.random.default_rng(seed), assoc)
    except UnreachableGoalError as exc:
        return {"planner": "safe, closed loop", "landmarks": n, "seed": seed,
                "total_time_s": time.perf_counter() - t0,
                "cpu_time_s": time.process_time() - c0, "reason": str(exc)}
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    ev = evaluate_path(res.true_poses, true_pos, true_w, ROBOT_RADIUS_M)
    return {
        "planner": "safe, closed loop", "landmarks": n, "seed": seed,
        "planning_time_s": res.planning_time_s, "total_time_s": total, "cpu_time_s": cpu,
        "planned_length_m": res.planned_length_m,
        "length_m": float(np.hypot(*np.diff(res.true_poses[:, :2], axis=0).T).sum()),
        "true_clearance_m": ev.min_clearance_m, "true_collisions": ev.collisions,
        "reached": res.reached, "reason": res.reason,
    }


def _table(rows: list[dict]) -> str:
    cols = ["planner", "landmarks", "seed", "planning_time_s", "total_time_s", "cpu_time_s",
            "planned_length_m", "length_m", "clearance_m", "true_clearance_m",
            "true_collisions", "max_deviation_m", "reached", "target_cpu_s", "within_target"]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c, "")
            cells.append(f"{v:.3f}" if isinstance(v, float) else str(v))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


if __name__ == "__main__":
    rows = run()
    print(_table(rows))
    for r in rows:
        if "target_cpu_s" in r:
            print(f"{r['planner']} n={r['landmarks']} seed={r['seed']}: "
                  f"{r.get('cpu_time_s', math.nan):.3f} s CPU "
                  f"({'within' if r['within_target'] else 'OVER'} the {r['target_cpu_s']:g} s "
                  f"target); {r.get('reason', '')}")
