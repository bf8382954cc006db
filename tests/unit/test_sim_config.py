"""Scenario files, CSV data, world generators, the vehicle and the sensors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mrslam.config import GeneratorConfig
from mrslam.errors import ConfigError
from mrslam.io.scenario import load_scenario
from mrslam.io.tables import read_landmarks_csv, read_route_csv
from mrslam.sim.scenario import simulate, simulate_robot
from mrslam.sim.sensors import observe_robot, visible
from mrslam.sim.world import generate_landmarks

BAILEY = {"example_webmap": (35, 17), "example_smallmap": (15, 15),
          "example_densemap": (135, 17), "example_linemap": (27, 4)}


@pytest.mark.parametrize("name", sorted(BAILEY))
def test_all_bailey_maps_load(data_dir, name):
    lm = read_landmarks_csv(data_dir / "bailey" / f"{name}_lm.csv")
    wp = read_route_csv(data_dir / "bailey" / f"{name}_wp.csv")
    assert lm.shape == (BAILEY[name][0], 2)
    assert wp.shape == (BAILEY[name][1], 2)


def test_webmap_run_matches_bailey_setup(data_dir, configs_dir):
    scn = load_scenario(configs_dir / "webmap.toml")
    assert len(scn.world) == 35
    log = simulate_robot(scn, 1)
    # two loops of the route at 3 m/s with 25 ms control steps: about 17,000 steps
    assert 16_000 < log.n_steps < 18_500
    assert np.all(log.obs_steps % 8 == 0)
    # the route is followed: every waypoint is passed within 1 m (steering limits allowing)
    d = np.linalg.norm(log.true_pose_world[:, None, :2] - scn.routes[1][None], axis=2)
    assert np.all(d.min(axis=0) < 1.5)
    # control noise has the configured spread
    err = log.controls - log.controls_true
    assert abs(err[:, 0].std() - 0.3) < 0.01
    assert abs(err[:, 1].std() - math.radians(3)) < 0.002


def _write(tmp: Path, text: str) -> Path:
    p = tmp / "s.toml"
    p.write_text(text)
    return p


GOOD = """
name = "t"
[world]
generator = { kind = "uniform", count = 20, bounds_m = [0, 50, -20, 20] }
[[robots]]
id = 1
waypoints_m = [[40, 0], [0, 0]]
"""


@pytest.mark.parametrize("text, field, problem", [
    (GOOD.replace('name = "t"', 'name = "t"\ncolour = 3'), "colour", "unknown field"),
    (GOOD.replace("[[robots]]\nid = 1\n", "[[robots]]\n"), "robots[0].id", "missing"),
    (GOOD + "[sensor]\nsigma_range_m = -0.1\n", "sensor.sigma_range_m", "greater than 0"),
    (GOOD + "[filter]\nparticles = 'many'\n", "filter.particles", "integer"),
    (GOOD + "[filter]\nassociation = 'psychic'\n", "filter.association", "known"),
    (GOOD.replace("waypoints_m = [[40, 0], [0, 0]]", "waypoints_m = []"), "robots[0]",
     "route is empty"),
    (GOOD.replace('name = "t"', 'name = "t"\nsignature = "height"'), "signature", "width"),
    (GOOD + "[alignment]\nrefine = 'yes'\n", "alignment.refine", "boolean"),
    (GOOD + "[alignment]\nrefine = 1\n", "alignment.refine", "boolean"),
    (GOOD + "[alignment]\nrefined = true\n", "alignment.refined", "unknown field"),
    (GOOD.replace('generator = { kind = "uniform", count = 20, bounds_m = [0, 50, -20, 20] }',
                  'landmarks_csv = "nowhere.csv"'), "world.landmarks_csv", "not found"),
])
def test_bad_scenarios_name_file_field_and_problem(tmp_path, text, field, problem):
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert str(p) in msg and field in msg and problem in msg
    assert "\n" not in msg


def test_unparsable_csv_is_reported_with_line(tmp_path):
    (tmp_path / "lm.csv").write_text("x,y\n1,2\n3,oops\n")
    p = _write(tmp_path, GOOD.replace(
        'generator = { kind = "uniform", count = 20, bounds_m = [0, 50, -20, 20] }',
        'landmarks_csv = "lm.csv"'))
    with pytest.raises(ConfigError, match=r"line 3.*not a number"):
        load_scenario(p)


def test_generators(rng):
    u = generate_landmarks(GeneratorConfig(kind="uniform", count=500,
                                           bounds_m=(0, 10, 0, 5)), rng)
    assert u.shape == (500, 2) and u[:, 0].min() >= 0 and u[:, 1].max() <= 5
    c = generate_landmarks(GeneratorConfig(kind="clustered", count=400, clusters=2,
                                           cluster_std_m=0.5, bounds_m=(0, 100, 0, 100)), rng)
    from scipy.spatial.distance import pdist
    assert np.median(pdist(c)) < np.median(pdist(u * 10))  # clustered is tighter
    path = ((0.0, 0.0), (100.0, 0.0))
    gc = generate_landmarks(GeneratorConfig(kind="gradual_crowding", count=2000, path_m=path,
                                            corridor_m=10, power=1.0), rng)
    first, second = np.sum(gc[:, 0] < 50), np.sum(gc[:, 0] >= 50)
    assert second > 2 * first  # density rises along the route (3x for a linear ramp)
    assert np.all(np.abs(gc[:, 1]) <= 10 + 1e-9)


def test_sensor_field_of_view_is_the_semicircle_ahead():
    pts = np.array([[10.0, 0.0], [-10.0, 0.0], [0.0, 10.0], [40.0, 0.0]])
    vis = visible((0.0, 0.0, 0.0), pts, 30.0, math.radians(180))
    np.testing.assert_array_equal(vis, [True, False, True, False])
    assert visible((0.0, 0.0, math.pi), pts, 30.0, math.radians(180))[1]


def test_inter_robot_observations_are_mutual_and_keep_true_transforms(tmp_path):
    p = _write(tmp_path, GOOD.replace("waypoints_m = [[40, 0], [0, 0]]",
                                      "waypoints_m = [[40, 0]]") + """
[[robots]]
id = 2
start_xy_m = [40.0, 5.0]
start_heading_deg = 180.0
waypoints_m = [[0, 5]]
""")
    scn = load_scenario(p)
    log = simulate(scn)
    assert log.inter_robot, "robots that pass each other must see each other"
    ev = log.inter_robot[0]
    assert (ev.robot_i, ev.robot_j) == (1, 2)
    T = log.T_true(1, 2)
    np.testing.assert_allclose(T, [40.0, 5.0, -math.pi], atol=1e-9)
    from mrslam.config import InterRobotSensorConfig
    z = observe_robot(np.zeros(3), np.array([3.0, 4.0, 0.0]), InterRobotSensorConfig(),
                      np.random.default_rng(0), noise=False)
    np.testing.assert_allclose(z, [5.0, math.atan2(4, 3)])


def test_unreachable_waypoint_is_a_clear_error(tmp_path):
    # a waypoint 3 m to the side is inside the 8 m turning circle: Bailey's follower would
    # circle it forever
    p = _write(tmp_path, GOOD.replace("waypoints_m = [[40, 0], [0, 0]]",
                                      "waypoints_m = [[0.0, 3.0]]"))
    from mrslam.errors import InputError

    with pytest.raises(InputError, match=r"robot 1: cannot reach waypoint 0 .*circling"):
        simulate_robot(load_scenario(p), 1)


def test_signature_and_refine_reach_the_alignment(tmp_path):
    from mrslam.team import selection_config

    default = load_scenario(_write(tmp_path, GOOD)).config
    assert (default.signature, default.alignment.refine) == ("width_z", True)  # today's
    sel = selection_config(default)
    assert sel.overlap.components == "width_z" and sel.ransac.refine is True
    paper = load_scenario(_write(tmp_path, GOOD.replace('name = "t"', 'name = "t"\n'
                                                        'signature = "width"')
                                 + "[alignment]\nrefine = false\n")).config
    sel = selection_config(paper)
    assert sel.overlap.components == "width" and sel.ransac.refine is False
