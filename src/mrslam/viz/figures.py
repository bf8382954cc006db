"""Figures of single-robot runs and experiments."""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from mrslam.maps import LandmarkMap
from mrslam.viz.style import COLORS, covariance_ellipses, robot_color, style


def robot_map_figure(robot_id: int, true_xy: NDArray[np.float64], est_map: LandmarkMap,
                     true_path: NDArray[np.float64], est_path: NDArray[np.float64],
                     title: str | None = None) -> Any:
    """True and estimated landmarks (2-sigma ellipses) and paths, in the robot's frame."""
    with style():
        fig, ax = plt.subplots(figsize=(6.0, 5.0))
        ax.plot(true_path[:, 0], true_path[:, 1], color=COLORS["truth"], lw=0.8,
                label="true path")
        ax.plot(est_path[:, 0], est_path[:, 1], color=COLORS["estimate"], lw=0.8, ls="--",
                label="estimated path")
        ax.scatter(true_xy[:, 0], true_xy[:, 1], marker="+", s=30, color=COLORS["truth"],
                   lw=0.8, label="true landmarks")
        if len(est_map):
            ax.scatter(est_map.means[:, 0], est_map.means[:, 1], marker="o", s=10,
                       facecolors="none", edgecolors=COLORS["estimate"], lw=0.8,
                       label="estimated landmarks")
            covariance_ellipses(ax, est_map.means, est_map.covs, 2.0,
                                edgecolor=COLORS["estimate"], lw=0.6)
        ax.plot(*true_path[0, :2], marker="^", color="k", ms=6, ls="none", label="start")
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m] (robot frame)")
        ax.set_ylabel("y [m]")
        ax.set_title(title or f"Robot {robot_id}: FastSLAM 2.0 map (2σ ellipses)")
        ax.legend(loc="best")
        fig.tight_layout()
    return fig


def nees_figure(times_s: NDArray[np.float64], curves: dict[str, NDArray[np.float64]],
                band: tuple[float, float], runs: int, title: str) -> Any:
    """Mean pose NEES over time against the two-sided 95% chi-square band (log y)."""
    with style():
        fig, ax = plt.subplots(figsize=(6.5, 3.8))
        ax.axhspan(band[0], band[1], color=COLORS["band"], alpha=0.5,
                   label=f"95% band ({runs} runs, 3 dof)")
        ax.axhline(3.0, color="k", lw=0.6, ls=":")
        for i, (name, y) in enumerate(curves.items()):
            ax.plot(times_s, y, lw=0.9, color=robot_color(i), label=name)
        ax.set_yscale("log")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("mean pose NEES")
        ax.set_title(title)
        ax.legend(loc="upper left")
        fig.tight_layout()
    return fig


FOLLOWER_MARKERS = ["o", "^", "D", "v", "P", "X"]


def global_map_figure(gm: Any, true_xy: NDArray[np.float64],
                      paths: dict[int, NDArray[np.float64]],
                      true_paths: dict[int, NDArray[np.float64]] | None = None,
                      title: str = "Global map", robots: list[int] | None = None) -> Any:
    """A merged map like the paper's Fig. 5, 6, 8 and 9.

    Squares: landmarks mapped only by the leader; circles (triangles, diamonds, ... for further
    followers): only by one follower; hexagrams: fused estimates of landmarks several robots
    mapped. True landmarks faint, 2-sigma ellipses, the robots' estimated paths in the leader's
    frame (true paths thin and faint).
    """
    from mrslam.viz.style import robot_color

    leader = gm.leader_id
    robot_ids = robots or sorted({r for s in gm.sources for r in s} | set(paths))
    followers = [r for r in robot_ids if r != leader]
    with style():
        fig, ax = plt.subplots(figsize=(7.0, 5.2))
        ax.scatter(true_xy[:, 0], true_xy[:, 1], s=14, marker="+", color="0.75", lw=0.7,
                   label="true landmarks", zorder=1)
        if true_paths:
            for rid, p in true_paths.items():
                ax.plot(p[:, 0], p[:, 1], color=robot_color(robot_ids.index(rid)), lw=0.5,
                        alpha=0.35, zorder=1)
        for rid, p in paths.items():
            ax.plot(p[:, 0], p[:, 1], color=robot_color(robot_ids.index(rid)), lw=0.9,
                    label=f"robot {rid} path (estimate)", zorder=2)
            ax.plot(*p[0, :2], marker=">", ms=5, color=robot_color(robot_ids.index(rid)))
        kinds = gm.kinds()
        means, covs = gm.map.means, gm.map.covs
        groups: list[tuple[str, NDArray[np.bool_], str, str]] = []
        lead = np.array([k == "leader_only" for k in kinds], bool)
        groups.append((f"robot {leader} only (leader)", lead, "s",
                       robot_color(robot_ids.index(leader))))
        for j, rid in enumerate(followers):
            sel = np.array([k == "follower_only" and rid in s for k, s in
                            zip(kinds, gm.sources, strict=True)], bool)
            groups.append((f"robot {rid} only", sel, FOLLOWER_MARKERS[j % len(FOLLOWER_MARKERS)],
                           robot_color(robot_ids.index(rid))))
        groups.append(("fused", np.array([k == "fused" for k in kinds], bool), "h",
                       COLORS["fused"]))
        for label, sel, marker, color in groups:
            if not sel.any():
                continue
            ax.scatter(means[sel, 0], means[sel, 1], marker=marker, s=28 if marker != "h" else 45,
                       facecolors="none", edgecolors=color, lw=0.9, label=label, zorder=3)
            covariance_ellipses(ax, means[sel], covs[sel], 2.0, edgecolor=color, lw=0.5,
                                alpha=0.8, zorder=3)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"x [m] (robot {leader}'s frame)")
        ax.set_ylabel("y [m]")
        ax.set_title(title)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        fig.tight_layout()
    return fig


def plan_figure(report: Any, title: str | None = None) -> Any:
    """The merged map with its inflated discs, every planner's driven path, start and goal."""
    from matplotlib.patches import Circle

    from mrslam.planning import landmark_discs
    from mrslam.viz.style import robot_color

    gm = report.folder.global_map
    discs = landmark_discs(gm.map, report.robot_radius_m, report.k_sigma)
    with style():
        fig, ax = plt.subplots(figsize=(7.0, 5.2))
        tx = report.folder.true_xy
        for c, w in zip(tx, report.folder.true_widths, strict=True):
            ax.add_patch(Circle(tuple(c), w / 2, color="0.8", lw=0))
        for c, r in zip(discs.centres, discs.radii, strict=True):
            ax.add_patch(Circle(tuple(c), r, fill=False, ec="#56B4E9", lw=0.6))
        ax.scatter(gm.map.means[:, 0], gm.map.means[:, 1], s=6, color="#0072B2",
                   label="merged map")
        ax.plot([], [], color="#56B4E9", lw=0.6,
                label=f"inflated discs (width/2 + robot + {report.k_sigma:g}σ)")
        ax.plot([], [], marker="o", ls="none", color="0.8", label="true landmarks (body)")
        for i, (name, o) in enumerate(report.outcomes.items()):
            if o.path is None:
                err = str(o.error)
                ax.plot([], [], color=robot_color(i + 1),
                        label=f"{name}: no path ({err[:55]}{'...' if len(err) > 55 else ''})")
                continue
            d = o.path.driven
            ax.plot(d[:, 0], d[:, 1], color=robot_color(i + 1), lw=1.2,
                    label=(f"{name}: {o.path.length_m:.1f} m, clearance "
                           f"{o.true_clearance_m:.2f} m, {o.true_collisions} "
                           f"collision{'' if o.true_collisions == 1 else 's'}"))
        ax.plot(*report.start[:2], marker="^", ms=8, color="k", ls="none", label="start")
        ax.plot(*report.goal, marker="*", ms=11, color="k", ls="none", label="goal")
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"x [m] (robot {gm.leader_id}'s frame)")
        ax.set_ylabel("y [m]")
        ax.set_title(title or f"Paths for robot {report.robot_id} on the merged map")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        fig.tight_layout()
    return fig


def planning_experiment_figure(rows: list[dict[str, Any]], planners: tuple[str, ...]) -> Any:
    """Length relative to the true shortest path and true clearance, per planner."""
    with style():
        fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.4))
        rel, clear = [], []
        for name in planners:
            ok = [r for r in rows if r.get(name, {}).get("reached")]
            rel.append([r[name]["length_m"] / r["true_shortest_m"] for r in ok
                        if np.isfinite(r["true_shortest_m"]) and r["true_shortest_m"] > 0])
            clear.append([r[name]["true_min_clearance_m"] for r in ok])
        axes[0].boxplot(rel, tick_labels=list(planners))
        axes[0].set_ylabel("driven length / true shortest")
        axes[1].boxplot(clear, tick_labels=list(planners))
        axes[1].axhline(0.0, color="#D55E00", lw=0.8, ls="--")
        axes[1].set_ylabel("min clearance to true landmarks [m]")
        fig.tight_layout()
    return fig
