"""The pruned tangent planner on the Kalman-fused merged map of configs/four_robots.toml (246
landmarks, some seen once, with discs up to 17 m): the same paths as the planner before pruning."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.errors import PlanningError
from mrslam.experiments.planning import planners_for, random_pairs, vehicle_of
from mrslam.io.folders import read_mission_folder
from mrslam.planning import shortest_path_among_discs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "property"))
from tangent_reference import reference_shortest_path


@pytest.mark.slow
def test_tangent_paths_on_the_four_robot_map_equal_the_unpruned_planner(
        configs_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "four"
    # the Kalman-fused global map (a networked leader's): its discs reach 17 m, the hard case
    res = CliRunner().invoke(app, ["run", str(configs_dir / "four_robots.toml"), "--out",
                                   str(out), "--global-map", "kalman"])
    assert res.exit_code == 0, res.output
    folder = read_mission_folder(out)
    discs = planners_for(vehicle_of(folder), ["tangent"])["tangent"].discs(
        folder.global_map.map)
    assert discs.max_radius_m > 4.0 * float(np.median(discs.radii))  # the hard case
    compared = 0
    for start, goal in random_pairs(folder, 40, np.random.default_rng(0)):
        try:
            ref = reference_shortest_path(discs, start[:2], goal)
        except PlanningError as exc:
            with pytest.raises(PlanningError) as got:
                shortest_path_among_discs(discs, start[:2], goal)
            assert type(got.value) is type(exc)
            continue
        got_path = shortest_path_among_discs(discs, start[:2], goal)
        assert got_path.length_m == pytest.approx(ref.length_m, rel=1e-9)
        assert got_path.waypoints.shape == ref.waypoints.shape
        assert np.allclose(got_path.waypoints, ref.waypoints, atol=1e-7)
        compared += 1
    assert compared >= 30
