"""Figures of single-robot runs and experiments."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam.maps import LandmarkMap
from mrslam.viz.style import (
    COLORS,
    covariance_ellipses,
    ellipse_label,
    heading_marker,
    legend_outside,
    robot_color,
    span_of,
    style,
    subplots,
    visible_ellipse_scale,
)


def robot_map_figure(robot_id: int, true_xy: NDArray[np.float64], est_map: LandmarkMap,
                     true_path: NDArray[np.float64], est_path: NDArray[np.float64],
                     title: str | None = None) -> Any:
    """True and estimated landmarks (2-sigma ellipses) and paths, in the robot's frame; the
    truth only where there is some (``true_path`` of fewer than 2 poses, ``true_xy`` empty:
    neither drawn nor in the legend)."""
    with style():
        fig, ax = subplots(figsize=(6.0, 5.0))
        if len(true_path) > 1:
            ax.plot(true_path[:, 0], true_path[:, 1], color=COLORS["truth"], lw=0.8,
                    label="true path")
        ax.plot(est_path[:, 0], est_path[:, 1], color=COLORS["estimate"], lw=0.8, ls="--",
                label="estimated path")
        if len(true_xy):
            ax.scatter(true_xy[:, 0], true_xy[:, 1], marker="+", s=30, color=COLORS["truth"],
                       lw=0.8, label="true landmarks")
        if len(est_map):
            ax.scatter(est_map.means[:, 0], est_map.means[:, 1], marker="o", s=10,
                       facecolors="none", edgecolors=COLORS["estimate"], lw=0.8,
                       label="estimated landmarks")
            k = visible_ellipse_scale(est_map.covs, span_of(true_xy, true_path, est_path))
            covariance_ellipses(ax, est_map.means, est_map.covs, 2.0, scale=k,
                                edgecolor=COLORS["estimate"], facecolor=COLORS["estimate"],
                                fill=True, alpha=0.35, lw=0.8)
            ax.plot([], [], color=COLORS["estimate"], lw=0.8, label=ellipse_label(2.0, k))
        start = true_path if len(true_path) else est_path
        if len(start):
            ax.plot(*start[0, :2], marker=heading_marker(start[0, 2]), color="k", ms=7,
                    ls="none", label="start (heading)")
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m] (robot frame)")
        ax.set_ylabel("y [m]")
        ax.set_title(title or f"Robot {robot_id}: FastSLAM 2.0 map")
        legend_outside(ax)
        fig.tight_layout()
    return fig


def nees_figure(times_s: NDArray[np.float64], curves: dict[str, NDArray[np.float64]],
                band: tuple[float, float], runs: int, title: str) -> Any:
    """Mean pose NEES over time against the two-sided 95% chi-square band (log y)."""
    with style():
        fig, ax = subplots(figsize=(6.5, 3.8))
        ax.axhspan(band[0], band[1], color=COLORS["band"], alpha=0.5,
                   label=f"95% band ({runs} runs, 3 dof)")
        ax.axhline(3.0, color="k", lw=0.6, ls=":")
        for i, (name, y) in enumerate(curves.items()):
            ax.plot(times_s, y, lw=0.9, color=robot_color(i), label=name)
        ax.set_yscale("log")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("mean pose NEES")
        ax.set_title(title)
        legend_outside(ax)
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
        fig, ax = subplots(figsize=(7.0, 5.2))
        ax.scatter(true_xy[:, 0], true_xy[:, 1], s=14, marker="+", color="0.75", lw=0.7,
                   label="true landmarks", zorder=1)
        if true_paths:
            for rid, p in true_paths.items():
                ax.plot(p[:, 0], p[:, 1], color=robot_color(robot_ids.index(rid)), lw=0.6,
                        alpha=0.45, zorder=1)
            ax.plot([], [], color="0.45", lw=0.6, alpha=0.6, label="true paths (thin, faint)")
        for rid, p in paths.items():
            if not len(p):
                continue
            ax.plot(p[:, 0], p[:, 1], color=robot_color(robot_ids.index(rid)), lw=1.0,
                    label=f"robot {rid} path (estimate)", zorder=2)
            ax.plot(*p[0, :2], marker=heading_marker(p[0, 2]), ms=7, ls="none",
                    color=robot_color(robot_ids.index(rid)), zorder=4)
        if paths:
            ax.plot([], [], marker=heading_marker(0.0), ms=7, ls="none", color="0.3",
                    label="start (heading)")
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
        k = visible_ellipse_scale(covs, span_of(true_xy, means, *paths.values()))
        for label, sel, marker, color in groups:
            if not sel.any():
                continue
            ax.scatter(means[sel, 0], means[sel, 1], marker=marker, s=28 if marker != "h" else 45,
                       facecolors="none", edgecolors=color, lw=0.9, label=label, zorder=3)
            covariance_ellipses(ax, means[sel], covs[sel], 2.0, scale=k, edgecolor=color,
                                facecolor=color, fill=True, alpha=0.3, lw=0.8, zorder=3)
        if len(means):
            ax.plot([], [], color="0.3", lw=0.8, label=ellipse_label(2.0, k))
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"x [m] (robot {leader}'s frame)")
        ax.set_ylabel("y [m]")
        ax.set_title(title)
        legend_outside(ax)
        fig.tight_layout()
    return fig


def plan_figure(report: Any, title: str | None = None, zoom_m: float = 30.0) -> Any:
    """The merged map with its inflated discs, every planner's driven path, start and goal.

    Below it, a ``zoom_m``-wide window at true scale around the point where a driven path comes
    closest to an inflated disc, where the discs (a metre or two across) can be seen in print.
    """
    from matplotlib.patches import Circle

    from mrslam.planning import landmark_discs
    from mrslam.viz.style import robot_color

    gm = report.folder.global_map
    discs = landmark_discs(gm.map, report.robot_radius_m, report.k_sigma)
    driven = {name: o.path.driven for name, o in report.outcomes.items() if o.path is not None}

    def draw(ax: Any, labels: bool) -> None:
        def lab(text: str) -> str | None:
            return text if labels else None

        tx = report.folder.true_xy
        for c, w in zip(tx, report.folder.true_widths, strict=True):
            ax.add_patch(Circle(tuple(c), w / 2, color="0.75", lw=0, zorder=2.5))
        for c, r in zip(discs.centres, discs.radii, strict=True):
            ax.add_patch(Circle(tuple(c), r, fc="#56B4E9", ec="#0072B2", alpha=0.45, lw=0.6,
                                zorder=2))
        ax.scatter(gm.map.means[:, 0], gm.map.means[:, 1], s=1.5, color="#003F66", zorder=3,
                   label=lab("merged map"))
        if labels:
            ax.plot([], [], marker="o", ms=7, ls="none", mfc="#56B4E9", mec="#0072B2",
                    alpha=0.6, label=f"inflated discs (width/2 + robot + {report.k_sigma:g}σ)")
            ax.plot([], [], marker="o", ls="none", color="0.75", label="true landmarks (body)")
        for i, (name, o) in enumerate(report.outcomes.items()):
            if o.path is None:
                err = str(o.error)
                if labels:
                    ax.plot([], [], color=robot_color(i + 1),
                            label=f"{name}: no path ({err[:55]}{'...' if len(err) > 55 else ''})")
                continue
            d = o.path.driven
            where = "true path" if o.estimated is not None else "driven"
            ax.plot(d[:, 0], d[:, 1], color=robot_color(i + 1), lw=1.2, zorder=4,
                    label=lab(f"{name} ({where}): {o.path.length_m:.1f} m, clearance "
                              f"{o.true_clearance_m:.2f} m, {o.true_collisions} "
                              f"collision{'' if o.true_collisions == 1 else 's'}"))
            if o.estimated is not None:
                e = o.estimated
                ax.plot(e[:, 0], e[:, 1], color=robot_color(i + 1), lw=0.7, ls="--", zorder=4,
                        label=lab(f"{name}: estimated path"))
        ax.plot(*report.start[:2], marker=heading_marker(report.start[2]), ms=9, color="k",
                ls="none", label=lab("start (heading)"), zorder=5)
        ax.plot(*report.goal, marker="*", ms=11, color="k", ls="none", label=lab("goal"),
                zorder=5)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"x [m] (robot {gm.leader_id}'s frame)")
        ax.set_ylabel("y [m]")

    centre = _closest_approach(driven, discs.centres, discs.radii)
    with style():
        if centre is None:
            fig, ax = subplots(figsize=(7.0, 5.2))
            zoom = None
        else:
            fig, (ax, zoom) = subplots(2, 1, figsize=(7.0, 4.4))
        draw(ax, labels=True)
        ax.set_title(title or f"Paths for robot {report.robot_id} on the merged map")
        legend_outside(ax)
        if zoom is not None and centre is not None:
            draw(zoom, labels=False)
            ax.autoscale_view()
            (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
            ratio = min(max((y1 - y0) / (x1 - x0), 0.2), 1.0)  # the main panel's shape
            zoom.set_xlim(centre[0] - zoom_m / 2, centre[0] + zoom_m / 2)
            zoom.set_ylim(centre[1] - ratio * zoom_m / 2, centre[1] + ratio * zoom_m / 2)
            zoom.set_title(f"closest approach to a disc, {zoom_m:g} m wide (true scale)")
            ax.indicate_inset_zoom(zoom, edgecolor="k", alpha=0.8)
        fig.tight_layout()
    return fig


def _closest_approach(paths: dict[str, NDArray[np.float64]], centres: NDArray[np.float64],
                      radii: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The driven point nearest to any disc's rim (None without paths or discs)."""
    best, where = np.inf, None
    for d in paths.values():
        if not len(d) or not len(centres):
            continue
        gap = np.linalg.norm(d[:, None, :2] - centres[None], axis=2) - radii[None]
        i, _ = np.unravel_index(np.argmin(gap), gap.shape)
        if gap.min() < best:
            best, where = float(gap.min()), d[i, :2]
    return None if where is None else np.asarray(where, dtype=float)


def representative_pairs(rows: list[dict[str, Any]], n: int = 3) -> list[dict[str, Any]]:
    """Up to ``n`` pairs spanning the true shortest path lengths (the shortest, the median and
    the longest of the pairs with a finite one): the path panel shows these, not every pair."""
    ok = sorted((r for r in rows if np.isfinite(r.get("true_shortest_m", np.nan))),
                key=lambda r: r["true_shortest_m"])
    if len(ok) <= n:
        return ok
    idx = sorted({round(q * (len(ok) - 1)) for q in np.linspace(0.0, 1.0, n)})
    return [ok[i] for i in idx]


def planning_experiment_figure(rows: list[dict[str, Any]], planners: tuple[str, ...],
                               true_xy: Any = None, true_widths: Any = None) -> Any:
    """Length relative to the true shortest path, true clearance, and (with the truth of the
    first map) the driven paths in the true world, black dashed where they hit a landmark."""
    from matplotlib.patches import Circle

    from mrslam.viz.style import robot_color
    with style():
        n_ax = 3 if true_xy is not None else 2
        widths = [1.0, 1.0, 1.9][:n_ax]
        fig, axes = subplots(1, n_ax, figsize=(4.0 * sum(widths), 3.9),
                                 gridspec_kw={"width_ratios": widths})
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
        if true_xy is not None:
            ax = axes[2]
            first = rows[0]["folder"] if rows else None
            mine = [r for r in rows if r["folder"] == first]
            shown = representative_pairs(mine)
            for c, w in zip(true_xy, true_widths, strict=True):
                ax.add_patch(Circle(tuple(c), w / 2, color="0.6", lw=0))
            for i, name in enumerate(planners):
                ax.plot([], [], color=robot_color(i + 1), lw=1.0, label=name)
            for r in shown:
                for i, name in enumerate(planners):
                    d = r.get("_driven", {}).get(name)
                    if not d:
                        continue
                    xy = np.asarray(d)
                    if r[name].get("true_collisions", 0) > 0:  # black on top: never a colour
                        ax.plot(xy[:, 0], xy[:, 1], lw=0.9, color="black", ls="--", zorder=3)
                    else:
                        ax.plot(xy[:, 0], xy[:, 1], lw=1.0, alpha=0.85,
                                color=robot_color(i + 1))
                s0 = np.asarray(r.get("true_start", r["start"]))[:2]  # the true world's
                g0 = np.asarray(r.get("true_goal", r["goal"]))[:2]
                ax.plot(*s0, marker="o", ms=4, color="black", zorder=4)
                ax.plot(*g0, marker="*", ms=7, color="black", zorder=4)
                ax.annotate(str(r["pair"]), g0, xytext=(3, 3), textcoords="offset points",
                            fontsize=7)
            ax.plot([], [], color="black", lw=0.8, ls="--", label="hit a landmark (any planner)")
            ax.plot([], [], ls="", marker="o", ms=4, color="black", label="start")
            ax.plot([], [], ls="", marker="*", ms=7, color="black", label="goal (pair number)")
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.set_title(f"driven paths of {len(shown)} of {len(mine)} pairs (shortest, median "
                         "and longest true path), first map", fontsize=9)
            ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=4,
                      frameon=False)
        fig.tight_layout()
    return fig
