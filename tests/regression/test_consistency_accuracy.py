"""Seeded statistical checks: consistency early in the run, complete maps, accuracy."""

from __future__ import annotations

import numpy as np
import pytest

from mrslam.experiments.consistency import run_consistency
from mrslam.experiments.simulate import run_simulation
from mrslam.io.scenario import load_scenario


class _Serial:
    """A trivial in-process Executor (keeps the test single-process and deterministic)."""

    def submit(self, fn, *args):
        from concurrent.futures import Future

        fut: Future = Future()
        fut.set_result(fn(*args))
        return fut


@pytest.mark.slow
def test_pose_nees_inside_band_early_in_the_run(data_dir, configs_dir, tmp_path):
    # The first 30 s of the webmap run, 8 seeds, 1,000 particles: FastSLAM 2.0 is consistent
    # early on. (With 100 particles it turns over-confident within ~10 s on this sparse map,
    # the particle degeneracy Bailey, Nieto and Nebot describe; BENCHMARKS.md records it.)
    src = (configs_dir / "webmap.toml").read_text()
    src = (src.replace("loops = 2", "loops = 2\nmax_steps = 1200\nend_at_max_steps = true")
           .replace("particles = 100", "particles = 1000"))
    p = tmp_path / "webmap_30s.toml"
    p.write_text(src)
    res = run_consistency(p, ["known"], seeds=8, executor=_Serial())  # type: ignore[arg-type]
    y = res.curves["known"]
    t = res.times_s
    early = t > 1.0
    inside = (y[early] >= res.band[0]) & (y[early] <= res.band[1])
    assert inside.mean() > 0.8, f"only {inside.mean():.0%} of early scans inside the band"
    # ...and neither over- nor grossly under-confident: near the 3 dof it should be
    assert 1.0 < np.median(y[early]) < 4.5


@pytest.mark.parametrize("association", ["known", "unknown"])
def test_map_holds_every_seen_landmark_once(data_dir, configs_dir, association):
    # configs/webmap.toml, both loops: every landmark seen is mapped, none twice (unknown
    # association closes the loop through the landmarks' signatures)
    scn = load_scenario(configs_dir / "webmap.toml", {"filter": {"association": association}})
    res = run_simulation(scn).robots[1]
    s = res.map_score
    assert s.n_seen >= 25
    assert s.n_missing == 0
    assert s.n_duplicates == 0
    assert s.n_estimated == s.n_seen


def test_signature_loop_closure_is_what_prevents_duplicates(data_dir, configs_dir):
    # without it, the second loop maps the first loop's landmarks again
    scn = load_scenario(configs_dir / "webmap.toml",
                        {"filter": {"association": "unknown", "loop_closure_radius_m": 0.0}})
    s = run_simulation(scn).robots[1].map_score
    assert s.n_duplicates > 20


def test_accuracy_on_a_dense_world_with_360_sensor(tmp_path):
    p = tmp_path / "dense.toml"
    p.write_text("""
name = "dense"
seed = 4
[world]
generator = { kind = "uniform", count = 200, bounds_m = [-60, 60, -60, 60] }
[[robots]]
id = 1
waypoints_m = [[40, 0], [40, 40], [-40, 40], [-40, -40], [40, -40], [40, 0]]
[sim]
loops = 1
[sensor]
fov_deg = 360.0
max_range_m = 20.0
[filter]
particles = 50
""")
    res = run_simulation(load_scenario(p)).robots[1]
    assert res.pose_rmse_m < 1.0
    assert res.map_score.rmse_m < 1.0
    assert res.map_score.n_duplicates == 0 and res.map_score.n_missing == 0
