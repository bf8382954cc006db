"""Inputs that used to give tracebacks, silent coercions or unbounded memory now give one line
naming the field (issue 14, item 8)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mrslam.errors import MrSlamError
from mrslam.io.scenario import load_scenario

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.mark.parametrize("old, new, field, problem", [
    ("seed = 1", "seed = true", "seed", "got a boolean"),  # was accepted as 1
    ("count = 160", "count = 1000000", "world.generator.count", "less than or equal to 20000"),
    ("[sensor]", "[sensor]\nsigma_range_m = 1e300", "sensor.sigma_range_m", "less than or equal"),
    ("[sensor]", "[sensor]\nsigma_range_m = 0", "sensor.sigma_range_m", "greater than 0"),
    ("[inter_robot]", "[inter_robot]\nsigma_bearing_deg = 0.0", "inter_robot.sigma_bearing_deg",
     "greater than 0"),
    ("[filter]", "[filter]\nnoise_inflation = inf", "filter.noise_inflation", "finite"),
    ("[filter]", "[filter]\nnoise_inflation = nan", "filter.noise_inflation", "finite"),
    ("\nparticles = 100\n", "\nparticles = false\n", "filter.particles",
     "got a boolean"),
])
def test_bad_scenario_values_name_the_field_in_one_line(tmp_path, old, new, field, problem):
    text = (CONFIGS / "two_robots.toml").read_text()
    assert old in text
    path = tmp_path / "s.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(MrSlamError) as ei:
        load_scenario(path)
    msg = str(ei.value)
    assert f"field '{field}'" in msg and problem in msg and "\n" not in msg
