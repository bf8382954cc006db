"""A curvature-aware safe planner ("safe"): hybrid A* over arcs the vehicle can drive.

Obstacles are the chance-constrained landmark discs of :mod:`mrslam.planning.margins` (the
collision probability with each landmark below ``collision_probability``, plus a tracking
margin). Bailey's bicycle model turns with path curvature ``sin(G) / WB``, so its tightest turn
has radius ``R_min = WB / sin(G_max)`` (8 m for WB 4 m and 30 deg; larger than
``WB / tan(G_max)``); plans use arcs of radius at least ``turning_radius_factor * R_min`` so that
the steering-rate limited vehicle can follow them; when that search fails, it is repeated with
arcs of radius ``R_min`` itself, and then letting the first ``R_min`` metres enter the safety
margins but not the landmark bodies grown by the tracking margin and the robot's own position
uncertainty (the escape from a start facing a nearby cluster).

Search (Dolgov et al., "Path planning for autonomous vehicles in unknown semi-structured
environments", IJRR 2010, without reverse gear):

- states ``(x, y, heading)`` are continuous; the closed set is a grid of ``cell_m`` cells and
  ``heading_bins`` headings;
- each expansion drives ``len(curvatures)`` arcs of length ``step_m`` and curvature in
  ``[-1/R, 1/R]`` (``R`` the planning radius), sampled every ``step_m / samples`` m; an arc is kept
  when every sample lies in a free cell of an occupancy grid (resolution ``grid_m``; a cell is
  blocked when its centre is within ``radius + grid_m / sqrt(2)`` of a disc centre, so a free cell
  lies wholly outside every disc);
- cost: length, plus ``curvature_weight`` per metre at full curvature, ``switch_weight`` per
  change of curvature, and ``clearance_weight`` per metre within ``soft_clearance_m`` of an
  obstacle (distance transform of the grid);
- heuristic: the 8-connected grid distance to the goal around obstacles on a ``cell_m`` grid
  (a coarse cell is blocked only when all its fine cells are), times ``heuristic_weight``;
- the goal is reached when a sample comes within ``goal_tolerance_m`` of it.

Every piece of the plan is an exact arc (or segment) with ``|curvature| <= 1/R``, heading
continuous between pieces, so the plan never turns tighter than ``R >= R_min``.

No-path answers: the start or goal inside a disc, or separated from each other by the discs
(a grid certificate, :func:`~mrslam.planning.tangent.separated_by_grid`), raise
:class:`~mrslam.planning.base.UnreachableGoalError` with kind ``start_inside``, ``goal_inside``
or ``enclosed``; a search that ends without a drivable path raises it with kind
``not_drivable``. A search still running after ``CERTIFY_AFTER`` expansions checks whether it
can end at all (:meth:`_HybridAStar.goal_cut_off`: the free cells it may use near the goal not
8-connected to those near the start on its own grid) and stops when it cannot, instead of
spending the rest of its budget: the same answer, sooner.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from mrslam.arrays import BoolArray, FloatArray
from mrslam.config import VehicleConfig
from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.planning.base import (
    Guidance,
    Obstacles,
    Path,
    UnreachableGoalError,
    UnreachableKind,
    as_goal,
    as_start,
    map_clearance,
    max_deviation,
    polyline_length,
)
from mrslam.planning.discs import TOL_M, Discs, landmark_discs, max_std_m
from mrslam.planning.drive import DriveConfig, drive_along
from mrslam.planning.margins import (
    RelativeEstimates,
    chance_discs,
    select_relative,
    z_for_probability,
)
from mrslam.planning.occupancy import Occupancy, cut_off, grid_heuristic
from mrslam.planning.tangent import separated_by_grid


def min_turning_radius(vehicle: VehicleConfig) -> float:
    """Tightest turning radius [m] of Bailey's bicycle model: ``WB / sin(G_max)``."""
    return vehicle.wheelbase_m / math.sin(vehicle.max_steer_rad)


class SafeConfig(BaseModel):
    """Configuration of the curvature-aware safe planner (see the module docstring).

    Attributes:
        collision_probability: bound on the collision probability per landmark, in (0, 0.5).
        tracking_margin_m: extra margin for the path tracker's error [m].
        robot_radius_m: robot radius [m]; ``None`` takes ``drive.vehicle.radius_m``.
        turning_radius_factor: planning radius in units of the vehicle's minimum radius.
        step_m: arc length of one expansion [m].
        samples: collision samples per arc.
        cell_m: closed-set and heuristic cell size [m].
        heading_bins: closed-set heading bins.
        curvatures: arcs per expansion (odd: straight ahead included), curvatures evenly spaced.
        grid_m: occupancy grid resolution [m].
        pad_m: the search area is the bounding box of discs, start and goal grown by this [m].
        goal_tolerance_m: the plan ends within this distance of the goal [m].
        heuristic_weight: weight of the heuristic (1 is A*; larger searches less).
        curvature_weight, switch_weight, clearance_weight, soft_clearance_m: cost terms.
        max_expansions: search budget.
        escape_clearance_m: a start inside the bodies grown by the tracking margin (but outside
            the bare ones) leaves keeping this clearance from every bare body, or, when it is
            nearer, no closer than it is [m]; no such way out: refused (``not_drivable``).
        continuous_curvature: pieces whose curvature ramps linearly from the curvature the
            previous piece ended at to their own (clothoids; a change of one curvature step per
            piece), so the steering-rate limited vehicle can follow the plan; off, exact arcs
            whose curvature jumps between pieces.
        drive: how the plan is driven open loop (``Planner.plan``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    collision_probability: Annotated[float, Field(gt=0.0, lt=0.5)] = 0.01
    tracking_margin_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.5
    robot_radius_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] | None = None
    turning_radius_factor: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] = 1.5
    step_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 2.0
    samples: Annotated[int, Field(ge=2)] = 8
    cell_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1.0
    heading_bins: Annotated[int, Field(ge=8)] = 72
    curvatures: Annotated[int, Field(ge=3)] = 5
    grid_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 0.25
    pad_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 30.0
    goal_tolerance_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 0.6
    heuristic_weight: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] = 1.5
    curvature_weight: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.05
    switch_weight: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.3
    clearance_weight: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 1.0
    soft_clearance_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 2.0
    max_expansions: Annotated[int, Field(ge=1)] = 300_000
    escape_clearance_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.1
    continuous_curvature: bool = False
    drive: DriveConfig = DriveConfig()

    @property
    def robot_radius(self) -> float:
        r = self.robot_radius_m
        return self.drive.vehicle.radius_m if r is None else r

    @property
    def planning_radius_m(self) -> float:
        return self.turning_radius_factor * min_turning_radius(self.drive.vehicle)


@dataclass(frozen=True, eq=False)
class ArcPath:
    """A plan of arcs.

    Attributes:
        waypoints: ``(K, 2)`` samples [m], start first, spaced ``step_m / samples``.
        headings_rad: ``(K,)`` path heading at each sample [rad].
        curvatures: ``(P,)`` signed curvature [1/m] of each piece.
        piece_lengths_m: ``(P,)`` arc length of each piece [m].
        length_m: total arc length [m].
        expansions: search nodes expanded.
    """

    waypoints: FloatArray
    headings_rad: FloatArray
    curvatures: FloatArray
    piece_lengths_m: FloatArray
    length_m: float
    expansions: int


def _primitives(config: SafeConfig) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Local samples ``(C, C, S)`` x, y, heading of the piece from a node reached at curvature
    ``kappa[i]`` that ends at ``kappa[j]``, and the curvatures ``(C,)``.

    ``continuous_curvature``: the curvature ramps linearly from ``kappa[i]`` to ``kappa[j]``
    over the piece (a clothoid; only ``|i - j| <= 1``, the others are NaN); otherwise every
    piece is the exact arc of ``kappa[j]`` whatever ``i``."""
    kmax = 1.0 / config.planning_radius_m
    kappa = np.linspace(-kmax, kmax, config.curvatures)
    n_c, n_s, L = config.curvatures, config.samples, config.step_m
    s = L * np.arange(1, n_s + 1) / n_s
    if not config.continuous_curvature:
        K = kappa[:, None]
        th = K * s[None, :]
        small = np.abs(K) < 1e-12
        safe_K = np.where(small, 1.0, K)
        lx = np.where(small, s[None, :], np.sin(th) / safe_K)
        ly = np.where(small, 0.0, (1.0 - np.cos(th)) / safe_K)
        lx3, ly3, th3 = (np.broadcast_to(a[None], (n_c, n_c, n_s)).copy() for a in (lx, ly, th))
        return lx3, ly3, th3, kappa
    # heading th(u) = k0 u + (k1 - k0) u^2 / (2 L); positions by Simpson's rule on a fine grid
    fine = 16
    u = np.linspace(0.0, L, n_s * fine + 1)
    k0, k1 = kappa[:, None, None], kappa[None, :, None]
    th_u = k0 * u + (k1 - k0) * u**2 / (2.0 * L)
    du = u[1] - u[0]
    c, sn = np.cos(th_u), np.sin(th_u)
    x_u = np.concatenate([np.zeros((n_c, n_c, 1)), np.cumsum(
        0.5 * (c[..., 1:] + c[..., :-1]) * du, axis=-1)], axis=-1)
    y_u = np.concatenate([np.zeros((n_c, n_c, 1)), np.cumsum(
        0.5 * (sn[..., 1:] + sn[..., :-1]) * du, axis=-1)], axis=-1)
    idx = np.arange(1, n_s + 1) * fine
    lx, ly, lth = x_u[..., idx], y_u[..., idx], th_u[..., idx]
    far = np.abs(np.arange(n_c)[:, None] - np.arange(n_c)[None, :]) > 1
    for a in (lx, ly, lth):
        a[far] = np.nan
    return lx, ly, lth, kappa


def _kept_clear(bare: Discs, start_xy: FloatArray, clearance_m: float) -> Discs:
    """The bare bodies, each grown by ``clearance_m``, or less, to the start's own distance
    from its centre (less :data:`TOL_M`): an escape among them keeps ``clearance_m`` from every
    bare body and never comes closer to one than the start already is. A start a few
    centimetres from a bare body is that close by its estimate only; an escape that approaches
    it to zero leaves no room for the estimate's error (two_robots seed 3 of the unbiased
    evaluation: 9 cm by the estimate, 3.5 cm in truth, grazed)."""
    d = np.hypot(*(bare.centres - start_xy).T) - TOL_M
    radii = np.maximum(bare.radii, np.minimum(d, bare.radii + clearance_m))
    return Discs(centres=bare.centres, radii=radii, ids=bare.ids)


def _margins_near(occ: Occupancy, start: tuple[float, float, float], escape_m: float) -> bool:
    """Whether letting the first ``escape_m`` of a path enter the safety margins can change a
    search from ``start``: some safety disc of ``occ`` paints a cell a sample that close to the
    start may lie in (a blocked cell's centre is within ``radius + grid_m / sqrt(2)`` of the
    disc's), or that zone leaves the grid. When not, the escape's search is the tight one again."""
    discs, h = occ.discs, occ.h
    p = np.asarray(start[:2], dtype=float)
    if not occ.contains(p - escape_m - h) or not occ.contains(p + escape_m + h):
        return True
    if not len(discs):
        return False
    gap = np.hypot(*(discs.centres - p).T) - discs.radii
    return bool(np.any(gap < escape_m + h * math.sqrt(2.0) + TOL_M))


def _fmt(p: FloatArray | tuple[float, float]) -> str:
    return f"({float(p[0]):.1f}, {float(p[1]):.1f})"


def check_endpoints(discs: Discs, start: FloatArray, goal: FloatArray,
                    body: Discs | None = None) -> None:
    """Raise :class:`UnreachableGoalError` for a start or goal inside a disc, or separated.

    ``body`` (the discs of :meth:`SafePlanner.body_discs`, row for row) tells a point inside a
    landmark's body from one only within its collision-probability margin; the message says
    which.
    """
    for what, p in (("start", start), ("goal", goal)):
        if not len(discs):
            continue
        gap = np.hypot(*(discs.centres - p).T) - discs.radii
        inside = np.flatnonzero(gap < -TOL_M)
        if inside.size:
            j = int(inside[np.argmin(gap[inside])])
            kind: UnreachableKind = "start_inside" if what == "start" else "goal_inside"
            where = "inside the safety disc"
            if body is not None and len(body) == len(discs):
                dist = float(np.hypot(*(body.centres[j] - p)))
                if dist >= body.radii[j]:
                    where = (f"{dist:.2f} m from landmark id {int(discs.ids[j])}, outside its "
                             f"body grown by the robot and the tracking margin "
                             f"({body.radii[j]:.2f} m) but within its collision-probability "
                             "margin: inside the safety disc")
            raise UnreachableGoalError(
                f"{what} {_fmt(p)} lies {where} of landmark id "
                f"{int(discs.ids[j])} (centre {_fmt(discs.centres[j])}, radius "
                f"{discs.radii[j]:.3g} m)",
                kind=kind, landmark_ids=tuple(int(discs.ids[i]) for i in inside))
    if len(discs):
        side = separated_by_grid(discs, start, goal)
        if side is not None:
            p = goal if side == "goal" else start
            raise UnreachableGoalError(
                f"{side} {_fmt(p)} is enclosed by landmark safety discs: no collision-free path "
                f"from start {_fmt(start)} to goal {_fmt(goal)}",
                kind="enclosed", landmark_ids=())


#: a search not done after this many expansions checks whether the goal is cut off
CERTIFY_AFTER = 10_000


def hybrid_astar(occ: Occupancy, start: tuple[float, float, float], goal: FloatArray,
                 config: SafeConfig, escape: tuple[Discs, float] | None = None) -> ArcPath:
    """The search of the module docstring on a prepared occupancy grid.

    ``escape = (body_discs, escape_m)``: within the first ``escape_m`` of path length, samples
    are checked exactly against ``body_discs`` instead of the grid (see :class:`SafePlanner`).

    Raises:
        UnreachableGoalError: kind ``not_drivable`` when the search ends without a path.
    """
    search = _HybridAStar(occ, start, goal, config, escape)
    found, expansions = search.run()
    if found is None:
        cfg = config
        if search.cut_off:
            why = (f"the free cells within {cfg.goal_tolerance_m:g} m of the goal are not "
                   f"connected to the start's on the {occ.h:g} m occupancy grid (which may close "
                   f"a gap between safety discs narrower than {2.5 * occ.h:g} m; found after "
                   f"{expansions} expansions)")
        elif expansions <= 1:
            why = (f"every arc it can drive from the start's heading meets an obstacle within "
                   f"{cfg.step_m:g} m (it cannot turn away from what lies just ahead without "
                   "reversing)")
        else:
            budget = "budget of" if expansions >= cfg.max_expansions else "search space after"
            why = f"exhausted the {budget} {expansions} expansions"
        raise UnreachableGoalError(
            f"no path the vehicle can drive (turning radius {cfg.planning_radius_m:.1f} m) from "
            f"{_fmt(start[:2])} to goal {_fmt(goal)} among the safety discs: {why}",
            kind="not_drivable", landmark_ids=())
    return search.arc_path(found, expansions)


#: where a search ends: (node, primitive, last sample index); primitive -1 at the start itself
_Found = tuple[int, int, int]


class _HybridAStar:
    """One search of :func:`hybrid_astar`: the arc primitives, the cost terms and the heuristic
    grid; the nodes (position, heading, cost, parent, primitive, path length) and the closed set
    (the best cost per cell and heading bin). Its steps: :meth:`arcs` (the samples of every arc
    from a node and which lie free), :meth:`goal_hit`, :meth:`push_children` (their costs), and
    :meth:`arc_path` (the plan, piece by piece)."""

    def __init__(self, occ: Occupancy, start: tuple[float, float, float], goal: FloatArray,
                 config: SafeConfig, escape: tuple[Discs, float] | None) -> None:
        cfg = self.cfg = config
        self.occ, self.start, self.goal = occ, start, goal
        lx, ly, lth, kappa = _primitives(cfg)
        self.lx, self.ly, self.lth, self.kappa = lx, ly, lth, kappa
        #: per primitive, which samples exist (clothoids: only a change of one curvature step)
        self.ok = np.isfinite(lx)
        self.all_ok = bool(self.ok.all())
        #: the heading change over each whole primitive (0 where it does not exist)
        self.dth_end = np.where(self.ok[..., -1], lth[..., -1], 0.0)
        self.n_c, self.n_s = n_c, n_s = lx.shape[1:]
        self.ds = cfg.step_m / cfg.samples
        kmax = float(np.abs(kappa).max())
        self.hgrid, kco = grid_heuristic(occ, goal, cfg.cell_m)
        self.hco = occ.h * kco
        self.blocked, self.clearance, self.kcl = occ.blocked, occ.clearance, occ.CLEARANCE_COARSEN
        self.soft = cfg.soft_clearance_m
        self.gx, self.gy = float(goal[0]), float(goal[1])
        self.tol2 = cfg.goal_tolerance_m**2
        self.nth = cfg.heading_bins
        self.base_cost = cfg.step_m * (1.0 + cfg.curvature_weight * np.abs(kappa)
                                       / max(kmax, 1e-12))
        self.ci = np.arange(n_c)
        self.X, self.Y, self.TH, self.G = [start[0]], [start[1]], [start[2]], [0.0]
        self.PAR, self.PRIM = [-1], [n_c // 2]
        self.LEN = [0.0]
        self.s_local = cfg.step_m * np.arange(1, n_s + 1) / n_s
        self.escape: tuple[FloatArray, FloatArray, float] | None = None
        if escape is not None:
            body, escape_m = escape
            near = np.hypot(*(body.centres - np.asarray(start[:2])).T) < (
                escape_m + cfg.step_m + body.max_radius_m)
            self.escape = (body.centres[near], body.radii[near], escape_m)
        #: the search stopped because the goal is cut off from the start (:meth:`goal_cut_off`)
        self.cut_off = False
        self.best: dict[tuple[int, int, int], float] = {self.key(*start): 0.0}
        self.heap: list[tuple[float, int]] = [
            (cfg.heuristic_weight * self.heur(start[0], start[1]), 0)]

    def heur(self, x: float, y: float) -> float:
        """The grid distance to the goal around the obstacles (far beyond any path where the
        grid has none)."""
        occ, hco, hgrid = self.occ, self.hco, self.hgrid
        i, j = int((x - occ.lo[0]) // hco), int((y - occ.lo[1]) // hco)
        if 0 <= i < hgrid.shape[0] and 0 <= j < hgrid.shape[1]:
            v = float(hgrid[i, j])
            if math.isfinite(v):
                return v
        return 1e6 + math.hypot(self.gx - x, self.gy - y)

    def key(self, x: float, y: float, th: float) -> tuple[int, int, int]:
        """The closed set's cell and heading bin of a state."""
        cfg, nth = self.cfg, self.nth
        return (math.floor(x / cfg.cell_m), math.floor(y / cfg.cell_m),
                math.floor((th % (2.0 * math.pi)) / (2.0 * math.pi) * nth) % nth)

    def run(self) -> tuple[_Found | None, int]:
        """Expand the cheapest open node until an arc reaches the goal, the open set is empty
        or the budget is spent; where it ended (None: no path) and the expansions."""
        cfg, X, Y, TH, G = self.cfg, self.X, self.Y, self.TH, self.G
        start = self.start
        expansions = 0
        found: _Found | None = None
        d0 = math.hypot(self.gx - start[0], self.gy - start[1])
        if d0 * d0 < self.tol2:
            found = (0, -1, -1)
        while self.heap and found is None and expansions < cfg.max_expansions:
            _, n = heapq.heappop(self.heap)
            x, y, th, g = X[n], Y[n], TH[n], G[n]
            if g > self.best.get(self.key(x, y, th), math.inf) + 1e-12:
                continue
            expansions += 1
            if expansions == CERTIFY_AFTER and self.goal_cut_off():
                self.cut_off = True
                break
            px, py, ix, iy, free = self.arcs(n)
            found = self.goal_hit(n, px, py, free)
            if found is None:
                self.push_children(n, px, py, ix, iy, free)
        return found, expansions

    def goal_cut_off(self) -> bool:
        """A certificate that no search on this grid reaches the goal (:func:`cut_off`): a
        sample within the first sample's reach of the start (within the escape zone, if any,
        and the first after it) has its cell's centre within that plus a cell's diagonal; one
        that reaches the goal, within ``goal_tolerance_m`` plus that. Sound when samples are at
        most a cell apart (``step_m / samples <= grid_m``); otherwise never claimed."""
        h = self.occ.h
        if self.ds > h:
            return False
        reach = self.ds + h + (0.0 if self.escape is None else self.escape[2])
        return cut_off(self.occ, np.asarray(self.start[:2]), reach, np.asarray(self.goal),
                       self.cfg.goal_tolerance_m + h)

    def arcs(self, n: int) -> tuple[FloatArray, FloatArray, NDArray[np.int64], NDArray[np.int64],
                                    BoolArray]:
        """The ``(C, S)`` samples of every arc from node ``n``, their grid cells and which are
        free (in a free cell; within the escape zone, outside the bodies instead)."""
        x, y, th = self.X[n], self.Y[n], self.TH[n]
        i = self.PRIM[n]
        lx, ly = self.lx[i], self.ly[i]
        c, s = math.cos(th), math.sin(th)
        ok = self.ok[i]
        px, py = x + c * lx - s * ly, y + s * lx + c * ly
        if not self.all_ok:
            px, py = np.where(ok, px, x), np.where(ok, py, y)
        ix, iy, inside = self.occ.cells(px, py)
        free = inside & ~self.blocked[ix, iy]
        if not self.all_ok:
            free &= ok
        if self.escape is not None and self.LEN[n] < self.escape[2]:
            esc_c, esc_r, escape_m = self.escape
            zone = (self.LEN[n] + self.s_local <= escape_m)[None, :]
            if esc_r.size:
                gap = np.hypot(px[..., None] - esc_c[:, 0], py[..., None] - esc_c[:, 1]) - esc_r
                body_free = gap.min(axis=-1) > TOL_M
            else:
                body_free = np.ones_like(free)
            free = np.where(zone, body_free, free) & ok
        return px, py, ix, iy, free

    def goal_hit(self, n: int, px: FloatArray, py: FloatArray, free: BoolArray
                 ) -> _Found | None:
        """The first arc from node ``n`` with a sample within the goal tolerance, free up to
        that sample."""
        dg2 = (px - self.gx) ** 2 + (py - self.gy) ** 2
        near = dg2 < self.tol2
        if near.any():
            for j in range(self.n_c):
                hits = np.flatnonzero(near[j])
                if hits.size and free[j, : hits[0] + 1].all():
                    return (n, j, int(hits[0]))
        return None

    def push_children(self, n: int, px: FloatArray, py: FloatArray, ix: NDArray[np.int64],
                      iy: NDArray[np.int64], free: BoolArray) -> None:
        """Open the end of every wholly free arc from node ``n`` whose cost (length, curvature,
        curvature switch, clearance penalty) improves its cell's best."""
        cfg, th, g = self.cfg, self.TH[n], self.G[n]
        X, Y, TH, G, LEN, PAR, PRIM = self.X, self.Y, self.TH, self.G, self.LEN, self.PAR, self.PRIM
        best, heap, heur = self.best, self.heap, self.heur
        n_c, soft, kcl = self.n_c, self.soft, self.kcl
        all_free = free.all(axis=1)
        clear = self.clearance[ix // kcl, iy // kcl]
        pen = cfg.clearance_weight * self.ds * np.maximum(0.0, soft - clear).sum(axis=1) / soft
        switch = cfg.switch_weight * np.abs(self.ci - PRIM[n]) / max(n_c // 2, 1)
        cost = (g + self.base_cost + pen + switch).tolist()
        # the arcs' ends and their closed-set keys (:meth:`key`), for all arcs at once
        ex_all, ey_all = px[:, -1], py[:, -1]
        eth_all = th + self.dth_end[PRIM[n]]
        two_pi = 2.0 * math.pi
        kx = np.floor(ex_all / cfg.cell_m).astype(np.int64).tolist()
        ky = np.floor(ey_all / cfg.cell_m).astype(np.int64).tolist()
        kth = (np.floor(np.mod(eth_all, two_pi) / two_pi * self.nth).astype(np.int64)
               % self.nth).tolist()
        exs, eys, eths = ex_all.tolist(), ey_all.tolist(), eth_all.tolist()
        for j in np.flatnonzero(all_free).tolist():
            ex, ey, eth = exs[j], eys[j], eths[j]
            k = (kx[j], ky[j], kth[j])
            gn = cost[j]
            if gn >= best.get(k, math.inf):
                continue
            best[k] = gn
            X.append(ex)
            Y.append(ey)
            TH.append(eth)
            G.append(gn)
            LEN.append(LEN[n] + cfg.step_m)
            PAR.append(n)
            PRIM.append(int(j))
            heapq.heappush(heap, (gn + cfg.heuristic_weight * heur(ex, ey), len(X) - 1))

    def arc_path(self, found: _Found, expansions: int) -> ArcPath:
        """The plan from the start to where the search ended: one exact arc per node of the
        chain, the last one cut at the sample that reached the goal."""
        start, PAR, PRIM = self.start, self.PAR, self.PRIM
        node, prim, last = found
        chain = []
        while node > 0:
            chain.append(node)
            node = PAR[node]
        chain.reverse()
        pts = [np.array([[start[0], start[1]]])]
        hds = [np.array([start[2]])]
        curv: list[float] = []
        lens: list[float] = []

        def piece(n0: int, j: int, upto: int) -> None:
            i = PRIM[n0]
            lx, ly, lth = self.lx[i], self.ly[i], self.lth[i]
            c, s = math.cos(self.TH[n0]), math.sin(self.TH[n0])
            qx = self.X[n0] + c * lx[j, :upto] - s * ly[j, :upto]
            qy = self.Y[n0] + s * lx[j, :upto] + c * ly[j, :upto]
            pts.append(np.stack([qx, qy], axis=1))
            hds.append(self.TH[n0] + lth[j, :upto])
            curv.append(float(self.kappa[j]))
            lens.append(upto * self.ds)

        for n in chain:
            piece(PAR[n], PRIM[n], self.n_s)
        if prim >= 0:
            piece(found[0], prim, last + 1)
        wp = np.concatenate(pts)
        return ArcPath(waypoints=wp, headings_rad=np.concatenate(hds),
                       curvatures=np.asarray(curv), piece_lengths_m=np.asarray(lens),
                       length_m=float(sum(lens)), expansions=expansions)


class SafePlanner:
    """Curvature-aware and chance-constrained: hybrid A* among the safety discs, then driven.

    ``plan`` raises :class:`~mrslam.planning.base.UnreachableGoalError` when no path exists (see
    the module docstring) and returns ``reached=False`` when the vehicle fails to follow the plan
    to the goal within its step budget.
    """

    name = "safe"
    #: closed loop: pure pursuit on the plan, margins from relative estimates where tighter
    guidance: Guidance = "pursuit"
    relative_margins = True

    def __init__(self, config: SafeConfig | None = None) -> None:
        self.config = config or SafeConfig()
        self._occ_cache: tuple[int, Occupancy] | None = None
        #: what the last :meth:`plan_among` relaxed, if anything (one line, or empty)
        self.note = ""

    def configured(self, drive: DriveConfig, *, k_sigma: float,
                   collision_probability: float) -> SafePlanner:
        """This planner driving with ``drive``, its chance constraint ``collision_probability``
        (``k_sigma`` is not used)."""
        return SafePlanner(SafeConfig(**{**dict(self.config), "drive": drive,
                                         "collision_probability": collision_probability}))

    def discs(self, map: LandmarkMap, robot_cov_xy: ArrayLike | None = None,
              relative: RelativeEstimates | None = None) -> Discs:
        """The safety discs of a map for a robot position covariance ``(2, 2)``; landmarks
        estimated relative to the robot (``relative``) may use that estimate instead
        (:func:`~mrslam.planning.margins.select_relative`)."""
        cfg = self.config
        return chance_discs(map, cfg.robot_radius, cfg.collision_probability, robot_cov_xy,
                            cfg.tracking_margin_m, relative)

    def obstacles(self, map: LandmarkMap, robot_cov_xy: ArrayLike | None = None,
                  relative: RelativeEstimates | None = None) -> Obstacles:
        """The safety discs (:meth:`discs`) and, for an escape from the start, the bodies
        (:meth:`body_discs`)."""
        return Obstacles(self.discs(map, robot_cov_xy, relative),
                         self.body_discs(map, robot_cov_xy, relative),
                         self.body_discs(map, robot_cov_xy, relative, bare=True))

    def safety_radii(self, widths: FloatArray, covs: FloatArray) -> FloatArray:
        """The safety discs' radii (:func:`~mrslam.planning.margins.chance_discs`) for landmarks
        of ``widths`` ``(N,)`` with relative position covariances ``covs`` ``(N, 2, 2)``."""
        cfg = self.config
        return (0.5 * np.maximum(widths, 0.0) + cfg.robot_radius + cfg.tracking_margin_m
                + z_for_probability(cfg.collision_probability) * max_std_m(covs))

    def occupancy(self, discs: Discs, start_xy: FloatArray, goal_xy: FloatArray) -> Occupancy:
        """The occupancy grid of ``discs`` covering start and goal (reused for the same discs)."""
        cached = self._occ_cache
        pts = np.stack([start_xy, goal_xy])
        if cached is not None and cached[0] == id(discs) and cached[1].contains(start_xy) and (
                cached[1].contains(goal_xy)):
            return cached[1]
        occ = Occupancy(discs, pts, self.config.grid_m, self.config.pad_m)
        self._occ_cache = (id(discs), occ)
        return occ

    def body_discs(self, map: LandmarkMap, robot_cov_xy: ArrayLike | None = None,
                   relative: RelativeEstimates | None = None, bare: bool = False) -> Discs:
        """What even an escape from the start must not enter: the landmark bodies grown by the
        robot, the tracking margin and the chance margin of the robot's own position covariance
        ``(2, 2)`` (the landmarks' covariances left out). A landmark whose safety disc comes
        from its estimate relative to the robot keeps that whole disc (its covariance is the
        relative one, nothing of it is the landmark's own). ``bare``: the bodies grown by the
        robot's radius only (and, for a relative estimate, its chance margin), for a start
        already inside the grown bodies."""
        cfg = self.config
        track = 0.0 if bare else cfg.tracking_margin_m
        grow = cfg.robot_radius + track
        z = z_for_probability(cfg.collision_probability)
        if robot_cov_xy is not None and not bare:
            rc = np.asarray(robot_cov_xy, dtype=float).reshape(2, 2)
            grow += z * float(max_std_m(rc[None])[0])
        body = landmark_discs(map, grow, 0.0)
        if relative is None or not relative.rows.size:
            return body
        centres, covs, used = select_relative(map, robot_cov_xy, relative)
        if not used.any():
            return body
        radii = body.radii.copy()
        radii[used] = (0.5 * np.maximum(map.signatures[used, 0], 0.0) + cfg.robot_radius
                       + track + z * max_std_m(covs[used]))
        c = body.centres.copy()
        c[used] = centres[used]
        return Discs(centres=c, radii=radii, ids=body.ids.copy())

    def plan_among(self, discs: Discs, start: ArrayLike, goal: ArrayLike,
                   body: Discs | None = None, bare: Discs | None = None) -> ArcPath:
        """The geometric plan among given discs (no driving).

        Tries pieces of the planning radius, then of the vehicle's minimum radius; then, with
        ``body`` given, lets the first ``R_min`` metres of the path enter the safety margins
        (never the bodies ``body``): a forward-only car started facing a nearby cluster has no
        other way out. A start inside a safety disc but outside the bodies goes straight to that
        last attempt, over a longer escape (:meth:`_start_escape`); one inside the bodies but
        outside ``bare`` escapes among ``bare`` kept ``escape_clearance_m`` clear (or no closer
        than the start is, :func:`_kept_clear`), and is refused when there is no such way.
        ``self.note`` says when the margin near the start was relaxed. With
        ``continuous_curvature`` the first attempt uses clothoid pieces, the others exact arcs
        (whose curvature may jump between pieces).
        """
        st, gl = as_start(start), np.asarray(as_goal(goal))
        self.note = ""
        escape_m, body = self._start_escape(discs, np.asarray(st[:2]), gl, body, bare)
        occ = self.occupancy(discs, np.asarray(st[:2]), gl)
        cfg = self.config
        tight = cfg.model_copy(update={"turning_radius_factor": 1.0})
        attempts: list[tuple[SafeConfig, tuple[Discs, float] | None]] = []
        if escape_m is None:
            attempts.append((cfg, None))
        if cfg.continuous_curvature:  # then the exact arcs whose curvature may jump
            tight = tight.model_copy(update={"continuous_curvature": False})
        if escape_m is None and (cfg.turning_radius_factor > 1.0 or cfg.continuous_curvature):
            attempts.append((tight, None))
        esc_m = max(escape_m or 0.0, min_turning_radius(cfg.drive.vehicle))
        if body is not None and bare is not None and body is bare:
            # within the tracking margin: out among the bare bodies, keeping a clearance
            attempts.append((tight, (_kept_clear(bare, np.asarray(st[:2]),
                                                 cfg.escape_clearance_m), esc_m)))
        elif body is not None and (escape_m is not None or _margins_near(occ, st, esc_m)):
            attempts.append((tight, (body, esc_m)))
        for i, (c, esc) in enumerate(attempts):
            try:
                arc = hybrid_astar(occ, st, gl, c, esc)
            except UnreachableGoalError as exc:
                if i < len(attempts) - 1:
                    continue
                if esc is not None and esc[0] is not body:
                    raise UnreachableGoalError(
                        f"{self.note.split(':')[0]}, so within its tracking margin: it cannot "
                        f"turn away without coming within {cfg.escape_clearance_m:g} m of a "
                        "landmark's bare body (or closer than it already is), no margin for "
                        "the estimate's error (reverse, or start further out)",
                        kind="not_drivable",
                        landmark_ids=exc.landmark_ids) from None
                raise
            if esc is not None and not self.note:
                self.note = (f"the first {esc[1]:.1f} m of the plan enter the safety margins "
                             "(never the bodies): margin relaxed near the start")
            return arc
        raise AssertionError("unreachable")  # pragma: no cover

    def _start_escape(self, discs: Discs, start: FloatArray, goal: FloatArray,
                      body: Discs | None, bare: Discs | None = None
                      ) -> tuple[float | None, Discs | None]:
        """Check start and goal (:func:`check_endpoints`); a start inside a safety disc but
        outside every body (``body`` given; or inside a body but outside every ``bare`` one) is
        let out instead: the path length [m] within which only the bodies (or the bare ones)
        are kept out of (enough to leave the deepest such disc and turn) and which, and
        ``self.note`` says so. ``(None, body)``: the start is outside every safety disc."""
        try:
            check_endpoints(discs, start, goal, body)
            return None, body
        except UnreachableGoalError as exc:
            if exc.kind != "start_inside" or body is None or len(body) != len(discs):
                raise
            which = "body"
            if np.any(np.hypot(*(body.centres - start).T) < body.radii - TOL_M):
                if bare is None or len(bare) != len(discs) or np.any(
                        np.hypot(*(bare.centres - start).T) < bare.radii - TOL_M):
                    raise
                body, which = bare, "bare body (grown by the robot's radius only)"
        far = np.hypot(*(discs.centres - goal).T) - discs.radii
        if np.any(far < -TOL_M):  # the goal's own check, raised as such
            check_endpoints(discs, goal, goal, body)
        depth = discs.radii - np.hypot(*(discs.centres - start).T)
        j = int(np.argmax(depth))
        r_min = min_turning_radius(self.config.drive.vehicle)
        escape_m = min(r_min + 3.0 * float(depth[j]), 60.0)
        self.note = (f"start {_fmt(start)} lies {float(depth[j]):.2f} m inside the safety margin "
                     f"of landmark id {int(discs.ids[j])} but outside its {which}: the first "
                     f"{escape_m:.1f} m of the plan keep out of the {which.split(' (')[0]}s only "
                     "(margin relaxed near the start)")
        return escape_m, body

    def budgeted(self, max_expansions: int) -> SafePlanner:
        """This planner with its search budget capped at ``max_expansions`` (a quick try
        before a looser margin)."""
        cfg = self.config
        return SafePlanner(cfg.model_copy(update={
            "max_expansions": min(cfg.max_expansions, max_expansions)}))

    def relaxations(self) -> list[tuple[SafePlanner, str]]:
        """Looser versions of this planner, tried in turn when it finds no path (the closed
        loop's replanning, :func:`~mrslam.planning.closed_loop.drive_closed_loop`), each with
        a line saying what was relaxed."""
        cfg = self.config
        out: list[tuple[SafePlanner, str]] = []
        for p, track in ((0.16, cfg.tracking_margin_m), (0.45, 0.5 * cfg.tracking_margin_m)):
            if p > cfg.collision_probability:
                c = cfg.model_copy(update={"collision_probability": p,
                                           "tracking_margin_m": track})
                out.append((SafePlanner(c), f"margin relaxed to collision probability {p:g} "
                                            f"per landmark, tracking margin {track:g} m"))
        return out

    def plan_route(self, obstacles: Obstacles, start: tuple[float, float, float],
                   goal: ArrayLike) -> tuple[FloatArray, float]:
        """:meth:`plan_among` the obstacles: ``(waypoints, length [m])``."""
        arc = self.plan_among(obstacles.discs, start, goal, obstacles.body, obstacles.bare)
        return arc.waypoints, arc.length_m

    def plan(self, map: LandmarkMap, start: tuple[float, float, float],
             goal: tuple[float, float]) -> Path:
        """Plan among the safety discs (no robot covariance) and drive the plan open loop."""
        st, gl = as_start(start), as_goal(goal)
        t0 = time.perf_counter()
        geo = self.plan_among(self.discs(map), st, gl, self.body_discs(map),
                              self.body_discs(map, bare=True))
        t_plan = time.perf_counter() - t0
        drive = drive_along(geo.waypoints, st, self.config.drive, geo.length_m)
        return Path(
            waypoints=geo.waypoints, driven=drive.driven,
            length_m=polyline_length(drive.driven), planned_length_m=geo.length_m,
            clearance_m=map_clearance(drive.driven, map, self.config.robot_radius),
            reached=drive.reached, planning_time_s=t_plan,
            max_deviation_m=max_deviation(drive.driven, geo.waypoints), planner=self.name,
            reason=f"{drive.reason}; plan {geo.length_m:.2f} m of arcs, {geo.expansions} "
                   f"expansions")


def menger_curvature(points: ArrayLike) -> FloatArray:
    """Curvature [1/m] of the circle through each three consecutive points ``(K, 2) -> (K-2,)``."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if p.shape[0] < 3:
        return np.zeros(0)
    a, b, c = p[:-2], p[1:-1], p[2:]
    ab, bc, ca = (np.hypot(*(b - a).T), np.hypot(*(c - b).T), np.hypot(*(a - c).T))
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    den = ab * bc * ca
    if np.any(den <= 0.0):
        raise InputError("menger_curvature: repeated points")
    return 2.0 * np.abs(cross) / den
