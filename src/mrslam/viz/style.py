"""One figure style for every mrslam plot (paper-ready: serif, thin lines, no clutter)."""

from __future__ import annotations

from typing import Any, cast

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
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
    return plt.rc_context(cast(Any, RC))


def figure(width_in: float = 6.0, height_in: float = 4.5, **kw: Any) -> tuple[Any, Any]:
    with style():
        fig, ax = plt.subplots(figsize=(width_in, height_in), **kw)
    return fig, ax


def robot_color(index: int) -> str:
    colors: list[str] = COLORS["robot"]
    return colors[index % len(colors)]


def covariance_ellipses(ax: Any, means: NDArray[np.float64], covs: NDArray[np.float64],
                        n_sigma: float = 2.0, **kw: Any) -> None:
    """Draw ``n_sigma`` ellipses of 2x2 covariances."""
    for mu, P in zip(means, covs, strict=True):
        vals, vecs = np.linalg.eigh(0.5 * (P + P.T))
        vals = np.clip(vals, 0.0, None)
        angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
        e = Ellipse(tuple(mu), 2 * n_sigma * np.sqrt(vals[1]), 2 * n_sigma * np.sqrt(vals[0]),
                    angle=angle, fill=False, **kw)
        ax.add_patch(e)


def close(fig: Any) -> None:
    plt.close(fig)
