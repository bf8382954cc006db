"""The report's figures: Fig. 2a-c (errors against range noise), the errors against overlap
and the missions' final global maps, drawn from the run records alone."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mrslam.arrays import FloatArray
from mrslam.experiments.report_paper import LABELS, NOISE_READINGS, PAPER_TABLE3, PAPER_THRESHOLD
from mrslam.experiments.report_runs import Runs, _matrix
from mrslam.experiments.report_stats import _quantiles


@dataclass(frozen=True)
class _MapArrays:
    means: FloatArray
    covs: FloatArray


@dataclass(frozen=True)
class StoredGlobalMap:
    """A global map read back from a run record (what the global-map figure needs)."""

    leader_id: int
    map: _MapArrays
    sources: tuple[dict[int, int], ...]
    stored_kinds: tuple[str, ...]

    def kinds(self) -> tuple[str, ...]:
        return self.stored_kinds

    def __len__(self) -> int:
        return len(self.stored_kinds)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> StoredGlobalMap:
        n = len(d["kinds"])
        return cls(leader_id=int(d["leader_id"]),
                   map=_MapArrays(np.asarray(d["means_m"], float).reshape(n, 2),
                                  np.asarray(d["covs_m2"], float).reshape(n, 2, 2)),
                   sources=tuple({int(k): int(v) for k, v in s.items()} for s in d["sources"]),
                   stored_kinds=tuple(d["kinds"]))


def _method_color(method: str) -> str:
    from mrslam.viz.style import COLORS, robot_color

    return {"data_association": robot_color(0), "inter_robot": robot_color(1),
            "selector": robot_color(2), "fused": str(COLORS["fused"])}[method]


def _band_plot(ax: Any, x: FloatArray, m: FloatArray, method: str, lw: float = 1.2) -> None:
    """Median line and IQR band of a ``(runs, len(x))`` matrix (the selector dashed)."""
    lo = np.array([_quantiles(list(m[:, j]))[0] for j in range(m.shape[1])])
    med = np.array([_quantiles(list(m[:, j]))[1] for j in range(m.shape[1])])
    hi = np.array([_quantiles(list(m[:, j]))[2] for j in range(m.shape[1])])
    c = _method_color(method)
    # the selector equals one of the methods wherever it picks it: data association is drawn
    # thick and the selector thin, dashed and on top, so both stay visible where they coincide
    look = _LOOK.get(method, {})
    ax.plot(x, med, color=c, lw=look.get("lw", lw), marker=look.get("marker", "o"),
            ms=look.get("ms", 2.5), ls=look.get("ls", "-"), zorder=look.get("zorder", 3),
            label=f"{LABELS[method]} (median)")
    ax.fill_between(x, lo, hi, color=c, alpha=0.08 if method == "selector" else 0.18, lw=0,
                    zorder=1)


#: line styles per method (see :func:`_band_plot`)
_LOOK: dict[str, dict[str, Any]] = {
    "data_association": {"lw": 2.4, "marker": "o", "ms": 4.0, "zorder": 3},
    "inter_robot": {"lw": 1.4, "marker": "D", "ms": 3.0, "zorder": 3},
    "fused": {"lw": 1.2, "marker": "^", "ms": 3.0, "zorder": 4},
    "selector": {"lw": 1.0, "marker": "", "ls": (0, (4, 2)), "zorder": 5},
}



def noise_figure(runs: Runs, sensor: str = "both") -> Any:
    """Fig. 2a/b/c: translation and rotation error against the range noise of ``sensor``
    (log axes, IQR bands)."""
    import matplotlib.pyplot as plt

    from mrslam.viz.style import legend_below, style

    heading, what_noise = NOISE_READINGS[sensor]
    noises = runs.values("noise", "noise_m", noise_sensor=sensor)
    x = np.asarray(noises, dtype=float)
    with style():
        fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.4))
        for ax, what, ylabel in ((axes[0], "translation", "translation error [m]"),
                                 (axes[1], "dtheta", "rotation error |dθ| [rad]")):
            for method in ("data_association", "inter_robot", "selector", "fused"):
                _band_plot(ax, x, _matrix(runs, "noise", "noise_m", noises, method, what,
                                          noise_sensor=sensor), method)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel(f"range noise σ [m], {what_noise}")
            ax.set_ylabel(ylabel)
        legend_below(fig, axes[0], ncol=4)  # below the panels: never over the data
        n = len(runs.select("noise", noise_m=noises[0], noise_sensor=sensor)) if noises else 0
        fig.suptitle(f"{heading}: transform error against {what_noise} ({n} runs per value, "
                     "median and IQR)", fontsize=10)
        fig.tight_layout()
    return fig


def overlap_figure(runs: Runs, cliff: Mapping[str, Any] | None,
                   table3_overlaps: Sequence[int]) -> Any:
    """Table III's errors against the number of shared landmarks (median, IQR), with the paper's
    values and the onset of data association (:func:`robust_onset`'s K)."""
    import matplotlib.pyplot as plt

    from mrslam.viz.style import legend_below, style

    ks = runs.values("overlap", "overlap")
    x = np.asarray(ks, dtype=float)
    panels = (("dx", "|dx| [m]"), ("dy", "|dy| [m]"), ("landmark_x", "landmark x RMS [m]"),
              ("landmark_y", "landmark y RMS [m]"))
    with style():
        fig, axes = plt.subplots(2, 2, figsize=(8.0, 6.0), sharex=True)
        for ax, (what, ylabel) in zip(axes.ravel(), panels, strict=True):
            for method in ("data_association", "inter_robot", "selector"):
                _band_plot(ax, x, _matrix(runs, "overlap", "overlap", ks, method, what), method)
            for method, marker in (("data_association", "s"), ("inter_robot", "D")):
                pv = PAPER_TABLE3[(method, what)]
                ax.scatter(list(table3_overlaps), pv, marker=marker, s=30, facecolors="none",
                           edgecolors=_method_color(method), lw=1.0, zorder=4,
                           label=f"paper, {LABELS[method]}")
            ax.axvline(PAPER_THRESHOLD, color="0.5", lw=0.7, ls="--")
            if cliff and cliff.get("better_from") is not None:
                ax.axvline(cliff["better_from"], color="0.2", lw=0.9, ls=":")
            ax.set_yscale("log")
            ax.set_ylabel(ylabel)
        for ax in axes[1]:
            ax.set_xlabel("shared landmarks K")
        legend_below(fig, axes[0, 0], ncol=3)  # below the panels: never over the data
        fig.suptitle(f"Errors against overlap (grey dashed: the paper's thr = {PAPER_THRESHOLD}; "
                     "dotted: the onset of data association, the report's rule)", fontsize=10)
        fig.tight_layout()
    return fig


def mission_figure(rec: Mapping[str, Any], title: str) -> Any:
    """The final global map of a mission run (:func:`mrslam.viz.figures.global_map_figure`)."""
    from mrslam.viz.figures import global_map_figure

    g = rec["result"]["global_map"]
    gm = StoredGlobalMap.from_dict(g)
    paths = {int(k): np.asarray(v, float) for k, v in g["paths_m"].items()}
    true_paths = {int(k): np.asarray(v, float) for k, v in g["true_paths_m"].items()}
    return global_map_figure(gm, np.asarray(g["true_landmarks_m"], float), paths, true_paths,
                             title=title, robots=list(g["robots"]))

