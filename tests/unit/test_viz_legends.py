"""Figure legends and lines that must stay visible: the GIF's legend inside the frame, the
report figures' data-association line not hidden under the selector's."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest

from mrslam.viz.animation import animation_legend
from mrslam.viz.style import style


@pytest.mark.parametrize("robots", [[1, 2], [1, 2, 3, 4, 5]])
def test_the_gif_legend_fits_in_the_frame(robots: list[int]) -> None:
    with style():
        fig, ax = plt.subplots(figsize=(8.5, 4.2))  # as GifRecorder.close draws its frames
        fig.subplots_adjust(left=0.08, right=0.70, bottom=0.12, top=0.9)
        ax.set_aspect("equal")
        ax.plot([0, 300], [0, 100])
        leg = animation_legend(fig, ax, robots, 1)
        animation_legend(fig, ax, robots, 1)  # redrawn per frame: still one legend
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        box, frame = leg.get_window_extent(r), fig.bbox
        assert len(fig.legends) == 1
        assert box.x0 >= frame.x0 and box.x1 <= frame.x1, (box, frame)
        assert box.y0 >= frame.y0 and box.y1 <= frame.y1, (box, frame)
        assert box.x0 >= ax.get_window_extent(r).x1  # beside the axes, not over the data
    plt.close(fig)


def test_the_data_association_line_stays_visible_under_the_selector() -> None:
    from mrslam.experiments.report_figures import _band_plot

    x = np.arange(5.0)
    m = np.tile(np.linspace(1.0, 2.0, 5), (4, 1))
    with style():
        fig, ax = plt.subplots()
        _band_plot(ax, x, m, "data_association")
        _band_plot(ax, x, m, "selector")  # the selector picked data association everywhere
        da, sel = ax.lines
        # data association thicker and drawn below a thin dashed selector line, with markers
        assert da.get_linewidth() > 2 * sel.get_linewidth()
        assert sel.get_zorder() > da.get_zorder()
        assert sel.get_linestyle() != "-" and da.get_marker() not in ("", "None", None)
    plt.close(fig)


def test_the_path_panel_shows_the_shortest_median_and_longest_pairs() -> None:
    from mrslam.viz.figures import representative_pairs

    rows = [{"pair": i, "true_shortest_m": v}
            for i, v in enumerate([50.0, float("nan"), 10.0, 30.0, 20.0, 40.0])]
    assert [r["pair"] for r in representative_pairs(rows)] == [2, 3, 0]
    assert [r["pair"] for r in representative_pairs(rows[:2])] == [0]
