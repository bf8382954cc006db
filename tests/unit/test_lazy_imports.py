"""Heavy modules are imported only when needed: ``import mrslam``, the CLI and the simulate
path (filter, results folder, figures) do not import scipy, gtsam, zenoh or rerun."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("scipy", "gtsam", "zenoh", "rerun", "matplotlib")


def _imported(modules: list[str]) -> set[str]:
    code = ("import json, sys\n" + "".join(f"import {m}\n" for m in modules)
            + "print(json.dumps(sorted({k.split('.')[0] for k in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    return set(json.loads(out))


@pytest.mark.parametrize("modules", [["mrslam"], ["mrslam.cli"]])
def test_package_and_cli_import_no_heavy_module(modules):
    assert not _imported(modules) & set(HEAVY)


def test_simulate_path_imports_no_scipy():
    """``mrslam simulate`` needs matplotlib for its figure, nothing of scipy."""
    got = _imported(["mrslam.cli", "mrslam.experiments.simulate", "mrslam.io.folders",
                     "mrslam.io.scenario", "mrslam.sim.scenario"])
    assert not got & {"scipy", "gtsam", "zenoh", "rerun"}


def test_python_m_mrslam_help_imports_no_heavy_module():
    """``python -X importtime -m mrslam --help`` works and lists none of the heavy modules."""
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "mrslam", "--help"],
                       capture_output=True, text=True, check=True)
    assert "Usage" in r.stdout
    imported = {line.rsplit("|", 1)[-1].strip().split(".")[0]
                for line in r.stderr.splitlines() if line.startswith("import time:")}
    assert "mrslam" in imported
    assert not imported & set(HEAVY)
