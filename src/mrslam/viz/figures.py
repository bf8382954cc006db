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
        ax.set_aspect("equal", adjustable="datalim")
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
