"""The figure of a mission scored against GPS (Victoria Park, a log with ``gps.csv``): the map
and the estimated paths over the GPS track, and each robot's error over time."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import compose, transform_points
from mrslam.scoring.gps import GpsFit
from mrslam.scoring.score import robot_gps_fits
from mrslam.viz.style import COLORS, legend_below, robot_color, style, subplots

if TYPE_CHECKING:
    from mrslam.team.result import MissionRun


#: GPS outages longer than this are not bridged by the error curve [s]
GAP_S = 2.0


def _marker_areas(diameters_m: FloatArray) -> FloatArray:
    """Marker areas [pt^2] proportional to the squared diameter (the median tree: 12 pt^2)."""
    d = np.where(np.isfinite(diameters_m) & (diameters_m > 0), diameters_m, np.nan)
    med = float(np.nanmedian(d)) if np.any(np.isfinite(d)) else 1.0
    return np.clip(12.0 * np.nan_to_num(d / med, nan=0.3) ** 2, 2.0, 120.0)


def _broken_at_gaps(t_s: FloatArray, y: FloatArray, gap_s: float = GAP_S
                    ) -> tuple[FloatArray, FloatArray]:
    """``(t_s, y)`` with a NaN between two samples more than ``gap_s`` apart (no line drawn
    across a GPS outage)."""
    cut = np.flatnonzero(np.diff(t_s) > gap_s) + 1
    return np.insert(t_s, cut, np.nan), np.insert(y, cut, np.nan)


def gps_figure(run: MissionRun, title: str | None = None,
               fits: dict[int, GpsFit] | None = None) -> Any:
    """Left, the GPS frame: the fixes (jumps, never scored, marked), the global map's landmarks
    (marker area proportional to the squared diameter, the signature) and every robot's
    estimated path, put there by the leader's SE(2) fit to its GPS; a merged follower through
    its accepted transform (so the picture shows the merge), one not merged by its own fit
    (dashed). Right: each robot's position error against the GPS over time after its own fit
    (:func:`~mrslam.scoring.score.robot_gps_fits`, what ``gps_rmse_m`` scores; ``fits``: those
    fits when the caller has them).

    Raises:
        InputError: the run has no GPS, or no robot's estimate matches it.
    """
    fits = robot_gps_fits(run) if fits is None else fits
    if not fits:
        raise InputError("gps figure: the run has no GPS fixes matching an estimate")
    assert run.truth is not None
    lead = run.leader_id
    robots = sorted(run.robots)
    with style():
        fig, (ax, ax_err) = subplots(1, 2, figsize=(11.0, 4.8),
                                     gridspec_kw={"width_ratios": [1.35, 1.0]})
        fixes = [g for r, g in sorted(run.truth.gps.items()) if r in fits]
        ok = np.vstack([g.xy[g.valid] for g in fixes])
        bad = np.vstack([g.xy[g.jump] for g in fixes])
        ax.scatter(ok[:, 0], ok[:, 1], s=3.0, color=COLORS["truth"], alpha=0.8, lw=0,
                   label="GPS fixes", zorder=1)
        if len(bad):
            ax.scatter(bad[:, 0], bad[:, 1], s=18, marker="x", color="#CC0000", lw=0.8,
                       label=f"GPS jumps ({len(bad)}, left out)", zorder=4)
        T_lead = fits[lead].T_gps_est if lead in fits else None
        gm = run.global_map
        if T_lead is not None and gm is not None and len(gm.map):
            xy = transform_points(T_lead, gm.map.means)
            ax.scatter(xy[:, 0], xy[:, 1], s=_marker_areas(gm.map.signatures[:, 0]),
                       facecolors="none", edgecolors="0.2", lw=0.5,
                       label=f"global map: {len(gm.map)} landmarks (area ~ diameter$^2$)",
                       zorder=2)
        for r in robots:
            tr = run.robots[r]
            color = robot_color(robots.index(r))
            T_r = np.zeros(3) if r == lead else run.transforms.get(r)
            if T_lead is not None and T_r is not None:
                p = compose(T_lead, compose(np.asarray(T_r, dtype=float), tr.est_pose))[:, :2]
                how, ls = ("leader" if r == lead else "merged"), "-"
            elif r in fits:
                p = transform_points(fits[r].T_gps_est, tr.est_pose[:, :2])
                how, ls = "not merged: its own fit", "--"
            else:
                continue
            ax.plot(p[:, 0], p[:, 1], color=color, lw=0.9, ls=ls, label=f"robot {r} ({how})",
                    zorder=3)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m] (GPS frame)")
        ax.set_ylabel("y [m]")
        ax.set_title(title or f"{run.name}: the map and paths over the GPS")
        for r, f in sorted(fits.items()):
            t, e = _broken_at_gaps(f.t_s - run.t0_s, f.errors_m)
            ax_err.plot(t, e, color=robot_color(robots.index(r)), lw=0.7,
                        label=f"robot {r}: RMS {f.rmse_m:.2f} m")
        ax_err.set_xlabel("time [s]")
        ax_err.set_ylabel("position error after the SE(2) fit [m]")
        ax_err.set_title("error against the GPS (each robot's own fit)")
        ax_err.set_ylim(bottom=0.0)
        ax_err.legend(loc="upper left")
        legend_below(fig, ax, ncol=3)
        fig.tight_layout()
    return fig


__all__ = ["GAP_S", "gps_figure"]
