"""Generated documentation: the README's markers, the configuration reference, the schema."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mrslam.cli import app
from mrslam.config_reference import config_reference, unit_of

REPO = Path(__file__).resolve().parents[2]


def _make_docs():
    spec = importlib.util.spec_from_file_location("make_docs", REPO / "docs" / "make_docs.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["make_docs"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_readme_generated_blocks_are_well_formed():
    md = _make_docs()
    names = md.check_markers((REPO / "README.md").read_text())
    # every block the generator fills is in the README, and nothing else is marked
    assert {"stamp", "two_robots_run", "two_robots_plan", "four_robots_run", "webmap",
            "mrclam", "mrclam_noise", "victoria_park_run"} == set(names)


@pytest.mark.parametrize("text, problem", [
    ("<!-- docs:begin a -->\nx\n", "never closed"),
    ("x\n<!-- docs:end a -->\n", "without its docs:begin"),
    ("<!-- docs:begin a -->\n<!-- docs:begin b -->\n<!-- docs:end b -->\n<!-- docs:end a -->\n",
     "inside the open block"),
    ("<!-- docs:begin a -->\n<!-- docs:end a -->\n<!-- docs:begin a -->\n<!-- docs:end a -->\n",
     "twice"),
])
def test_malformed_markers_are_rejected(text, problem):
    md = _make_docs()
    with pytest.raises(md.DocsError, match=problem):
        md.check_markers(text)


def test_replace_blocks_changes_only_the_named_block():
    md = _make_docs()
    text = ("head\n<!-- docs:begin a -->\nold a\n<!-- docs:end a -->\nmiddle\n"
            "<!-- docs:begin b -->\nold b\n<!-- docs:end b -->\ntail\n")
    new = md.replace_blocks(text, {"a": "new a"})
    assert new == text.replace("old a", "new a")
    assert md.replace_blocks(new, {"a": "new a"}) == new  # idempotent
    with pytest.raises(md.DocsError, match="no markers"):
        md.replace_blocks(text, {"c": "x"})


def test_config_reference_is_up_to_date():
    committed = (REPO / "docs" / "config.md").read_text()
    assert committed == config_reference(), "docs/config.md is stale: run make docs"


def test_config_reference_lists_every_field():
    from mrslam.config import ScenarioConfig, TeamConfig, VehicleConfig

    ref = config_reference()
    for cls in (ScenarioConfig, TeamConfig, VehicleConfig):
        for name in cls.model_fields:
            assert f"| `{name}` |" in ref, name
    assert "| `max_steer_deg` | float | deg | `30.0` | > 0.0, ≤ 90.0 |" in ref


def test_units_follow_the_suffixes():
    assert [unit_of(n) for n in ("speed_mps", "max_steer_rate_deg_s", "fov_deg", "dt_control_s",
                                 "radius_m", "particles")] == ["m/s", "deg/s", "deg", "s", "m", ""]


def test_config_schema_command_prints_a_schema_that_validates_a_scenario(configs_dir):
    import tomllib

    res = CliRunner().invoke(app, ["config", "schema"])
    assert res.exit_code == 0, res.output
    schema = json.loads(res.output)
    assert schema["title"] == "ScenarioConfig"
    assert set(schema["required"]) == {"world", "robots"}
    assert schema["$defs"]["FilterConfig"]["properties"]["particles"]["maximum"] == 100_000
    jsonschema = pytest.importorskip("jsonschema")
    scn = tomllib.loads((configs_dir / "two_robots.toml").read_text())
    jsonschema.validate(scn, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**scn, "filter": {"particles": 0}}, schema)
