"""Figures: legends beside the data, visible uncertainty, oriented start markers."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from mrslam.maps import LandmarkMap
from mrslam.merge import GlobalMap
from mrslam.viz.figures import global_map_figure, nees_figure, robot_map_figure
from mrslam.viz.style import (
    ELLIPSE_SCALES,
    close,
    heading_marker,
    span_of,
    visible_ellipse_scale,
)


def _map(rng, n, robot_id, sigma_m):
    means = rng.uniform(0.0, 200.0, (n, 2))
    covs = np.broadcast_to(np.eye(2) * sigma_m**2, (n, 2, 2)).copy()
    return LandmarkMap(ids=np.arange(n), means=means, covs=covs,
                       signatures=np.ones((n, 2)), counts=np.ones(n, np.int64),
                       robot_id=robot_id)


def _path(rng, n=200):
    xy = np.cumsum(rng.normal(1.0, 0.3, (n, 2)), axis=0)
    return np.column_stack([xy, np.full(n, 0.7)])


def _legend_clear_of_axes(fig):
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        leg = ax.get_legend()
        boxes = [leg.get_window_extent(renderer)] if leg else []
        boxes += [lg.get_window_extent(renderer) for lg in fig.legends]
        assert boxes, "figure without a legend"
        a = ax.get_window_extent(renderer)
        for b in boxes:
            assert not a.overlaps(b), "the legend covers the axes"


def test_robot_map_figure_legend_is_outside_and_names_everything(rng):
    m = _map(rng, 30, 1, 0.05)
    p = _path(rng)
    fig = robot_map_figure(1, m.means, m, p, p + 0.5)
    _legend_clear_of_axes(fig)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "start (heading)" in labels
    assert any(lab.startswith("2σ ellipses (drawn ×") for lab in labels)  # tiny: magnified
    close(fig)


def test_nees_figure_legend_is_outside(rng):
    t = np.arange(100.0)
    fig = nees_figure(t, {"known": rng.uniform(1, 50, 100), "unknown": rng.uniform(1, 50, 100)},
                      (2.0, 4.0), 20, "nees")
    _legend_clear_of_axes(fig)
    close(fig)


def test_global_map_figure_names_true_paths_and_every_robot_path(rng):
    lead, fol = _map(rng, 20, 1, 0.5), _map(rng, 10, 2, 0.5)
    means = np.concatenate([lead.means, fol.means])
    gm = GlobalMap(map=LandmarkMap(ids=np.arange(30), means=means,
                                   covs=np.concatenate([lead.covs, fol.covs]),
                                   signatures=np.ones((30, 2)), counts=np.ones(30, np.int64),
                                   robot_id=1),
                   sources=tuple([{1: i} for i in range(20)] + [{2: i} for i in range(10)]),
                   leader_id=1)
    paths = {1: _path(rng), 2: _path(rng) + [0.0, -30.0, 0.0]}
    fig = global_map_figure(gm, means, paths, {r: p + 0.2 for r, p in paths.items()},
                            robots=[1, 2])
    _legend_clear_of_axes(fig)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    for want in ("true paths (thin, faint)", "robot 1 path (estimate)",
                 "robot 2 path (estimate)", "start (heading)", "robot 2 only"):
        assert want in labels, labels
    close(fig)


@given(st.floats(-np.pi, np.pi))
def test_heading_marker_points_along_the_heading(theta):
    m = heading_marker(theta)
    verts = m.get_transform().transform(m.get_path().vertices)
    heading = np.array([np.cos(theta), np.sin(theta)])
    tip = verts[np.argmax(verts @ heading)]
    # the triangle's apex (0.5, 0) turned by theta, and the base behind it, across the heading
    np.testing.assert_allclose(tip, 0.5 * heading, atol=1e-9)
    base = verts[np.abs(verts @ heading + 0.5) < 1e-9]
    assert len(base) >= 2 and np.ptp(base @ np.array([-heading[1], heading[0]])) > 0.9


@given(st.floats(1e-4, 1e2), st.floats(10.0, 1e3))
def test_ellipse_scale_makes_small_ellipses_visible_within_bounds(sigma_m, span_m):
    covs = np.broadcast_to(np.eye(2) * sigma_m**2, (5, 2, 2))
    k = visible_ellipse_scale(covs, span_m)
    assert k in ELLIPSE_SCALES
    major = 4 * sigma_m
    if major * k < 0.006 * span_m:  # still small: only because a larger scale was refused
        assert k == ELLIPSE_SCALES[-1] or major * ELLIPSE_SCALES[
            ELLIPSE_SCALES.index(k) + 1] > 0.05 * span_m
    if k > 1:
        assert major * k <= 0.05 * span_m  # never blown up to cover the map
        assert major * ELLIPSE_SCALES[ELLIPSE_SCALES.index(k) - 1] < 0.006 * span_m  # minimal


def test_span_of_uses_positions_only():
    assert span_of(np.array([[0.0, 0.0, 9.0], [3.0, 1.0, -9.0]]), np.zeros((0, 2))) == 3.0
