"""One figure style for every mrslam plot (paper-ready: serif, thin lines, no clutter)."""

from __future__ import annotations

from typing import Any, cast

import matplotlib

matplotlib.use("Agg")  # (for the few plots still drawn through pyplot)

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse
from numpy.typing import NDArray

RC: dict[str, Any] = {
    "font.family": "serif",
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "legend.frameon": False,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.0,
    "figure.dpi": 100,
    "savefig.dpi": 150,
}

#: colours per role (colour-blind safe, Okabe-Ito)
COLORS: dict[str, Any] = {
    "truth": "#7f7f7f",
    "estimate": "#0072B2",
    "robot": ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9"],
    "fused": "#000000",
    "band": "#bbbbbb",
}


def style() -> Any:
    """Context manager applying the mrslam figure style."""
    return matplotlib.rc_context(cast(Any, RC))


def subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float],
             **kw: Any) -> tuple[Any, Any]:
    """``plt.subplots`` without pyplot (a plain :class:`~matplotlib.figure.Figure`, drawn by
    Agg when saved): no global figure registry, no GUI backend, and pyplot's import time
    spared on every command that writes a figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **kw)


def figure(width_in: float = 6.0, height_in: float = 4.5, **kw: Any) -> tuple[Any, Any]:
    with style():
        fig, ax = subplots(figsize=(width_in, height_in), **kw)
    return fig, ax


def robot_color(index: int) -> str:
    colors: list[str] = COLORS["robot"]
    return colors[index % len(colors)]


def covariance_ellipses(ax: Any, means: NDArray[np.float64], covs: NDArray[np.float64],
                        n_sigma: float = 2.0, scale: float = 1.0, **kw: Any) -> None:
    """Draw ``n_sigma`` ellipses of 2x2 covariances, their axes multiplied by ``scale``."""
    kw.setdefault("fill", False)
    for mu, P in zip(means, covs, strict=True):
        vals, vecs = np.linalg.eigh(0.5 * (P + P.T))
        vals = np.clip(vals, 0.0, None)
        angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
        e = Ellipse(tuple(mu), 2 * n_sigma * scale * np.sqrt(vals[1]),
                    2 * n_sigma * scale * np.sqrt(vals[0]), angle=angle, **kw)
        ax.add_patch(e)


#: magnifications offered for covariance ellipses too small to see
ELLIPSE_SCALES = (1, 2, 5, 10, 20, 50, 100)


def visible_ellipse_scale(covs: NDArray[np.float64], span_m: float, n_sigma: float = 2.0,
                          min_fraction: float = 0.006, max_fraction: float = 0.05) -> int:
    """A magnification from :data:`ELLIPSE_SCALES` for ellipses too small to see in print.

    The smallest that makes the median ellipse's major axis at least ``min_fraction`` of the
    plotted span (about 1 mm on a 7-inch-wide figure), unless that would blow the 90th
    percentile up beyond ``max_fraction`` of the span (then the largest scale that does not).
    """
    if len(covs) == 0 or not np.isfinite(span_m) or span_m <= 0:
        return 1
    major = 2 * n_sigma * np.sqrt(np.clip(np.linalg.eigvalsh(covs)[:, -1], 0.0, None))
    typical, large = float(np.median(major)), float(np.percentile(major, 90))
    wanted = next((k for k in ELLIPSE_SCALES if typical * k >= min_fraction * span_m),
                  ELLIPSE_SCALES[-1])
    allowed = [k for k in ELLIPSE_SCALES if large * k <= max_fraction * span_m] or [1]
    return min(wanted, allowed[-1])


def ellipse_label(n_sigma: float, scale: int) -> str:
    return f"{n_sigma:g}σ ellipses" + (f" (drawn ×{scale})" if scale > 1 else "")


def span_of(*xy: NDArray[np.float64]) -> float:
    """The larger side of the bounding box of all given ``(N, 2+)`` point sets [m]."""
    sets = [np.atleast_2d(np.asarray(p, dtype=float))[:, :2] for p in xy if len(p)]
    pts = np.concatenate(sets or [np.zeros((1, 2))])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    return float(np.max(np.ptp(pts, axis=0))) if len(pts) else 0.0


def heading_marker(theta_rad: float) -> Any:
    """A triangle marker pointing along the heading ``theta_rad`` (0: +x)."""
    from matplotlib.markers import MarkerStyle
    from matplotlib.transforms import Affine2D

    return MarkerStyle(">", transform=Affine2D().rotate(float(theta_rad)))


def legend_outside(ax: Any, **kw: Any) -> Any:
    """The legend to the right of the axes, where it cannot cover data."""
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)


def legend_below(fig: Any, ax: Any, ncol: int = 3, **kw: Any) -> Any:
    """One figure legend (of ``ax``'s entries) below all axes, where it cannot cover data."""
    handles, labels = ax.get_legend_handles_labels()
    return fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=ncol,
                      **kw)


def close(fig: Any) -> None:
    """Release a figure's artists (figures here are not registered with pyplot)."""
    fig.clear()
