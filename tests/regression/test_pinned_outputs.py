"""The restructuring changes the house, not the results: six runs (two simulated missions with
both estimators, four robots, a bicycle CSV log, MRCLAM 6 with the smoother and as a unicycle CSV
log with FastSLAM 2.0) give bit-identical global maps and metrics to those pinned at 6b7d143
(``pinned.py``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pinned

EXPECTED = json.loads(pinned.PINNED.read_text())


@pytest.mark.parametrize("name", sorted(pinned.CASES))
def test_outputs_are_the_pinned_ones(name: str, request: pytest.FixtureRequest) -> None:
    if name in pinned.MRCLAM_CASES:
        request.getfixturevalue("data_dir")  # skips without the data, fails under CI
    got = pinned.compute(name)
    want = EXPECTED[name]
    # the readable figures first, so that a change shows what moved
    assert {k: got[k] for k in ("landmarks", "robots")} == {
        k: want[k] for k in ("landmarks", "robots")}
    assert got["mean_xy_sum_m"] == want["mean_xy_sum_m"]
    assert got["global_map_sha256"] == want["global_map_sha256"]
    assert got["metrics_sha256"] == want["metrics_sha256"]
