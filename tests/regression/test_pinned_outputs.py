"""The restructuring changes the house, not the results: six runs (two simulated missions with
both estimators, four robots, a bicycle CSV log, MRCLAM 6 with the smoother and as a unicycle CSV
log with FastSLAM 2.0) give bit-identical global maps and metrics to those pinned at 6b7d143
(``pinned.py``) on the machine they were pinned on, and the same to rounding on any other (the
last bits depend on the CPU and the numerical libraries: see ``pinned.py``)."""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pinned

RECORD = json.loads(pinned.PINNED.read_text())
EXPECTED = RECORD["cases"]
#: where the machine is not the pinning one: landmark means [m] absolutely, covariances [m^2] and
#: every metric relatively (ten times what the CPU's rounding moved the sum of 157 landmarks'
#: coordinates by on the runs measured: 9.7e-5 m, two_robots, the smoother)
#: (atol, rtol) per kind
TOLERANCE: dict[str, tuple[float, float]] = {"means_m": (1e-3, 0.0), "covs_m2": (1e-9, 1e-4),
                                             "metrics": (1e-9, 1e-4)}


def _close(got: Any, want: Any, kind: str, key: str = "") -> None:
    atol, rtol = TOLERANCE[kind]
    np.testing.assert_allclose(got, want, atol=atol, rtol=rtol, err_msg=key or kind)


def _same_to_rounding(got: dict[str, Any], want: dict[str, Any]) -> None:
    assert got["ids"] == want["ids"]
    assert got["counts"] == want["counts"]
    assert json.loads(json.dumps(got["sources"])) == want["sources"]
    _close(got["means_m"], want["means_m"], "means_m")
    _close(got["covs_m2"], want["covs_m2"], "covs_m2")
    g_metrics, w_metrics = got["metrics"], want["metrics"]
    assert isinstance(g_metrics, dict) and isinstance(w_metrics, dict)
    assert sorted(g_metrics) == sorted(w_metrics)
    for key, w in w_metrics.items():
        g = g_metrics[key]
        if isinstance(w, float) and isinstance(g, float | int):
            _close(g, w, "metrics", key)
        else:
            assert g == w, key


@pytest.mark.parametrize("name", sorted(pinned.CASES))
def test_outputs_are_the_pinned_ones(name: str, request: pytest.FixtureRequest) -> None:
    if name in pinned.MRCLAM_CASES:
        request.getfixturevalue("data_dir")  # skips without the data, fails under CI
    got = pinned.compute(name)
    want = EXPECTED[name]
    # the readable figures first, so that a change shows what moved
    assert {k: got[k] for k in ("landmarks", "robots")} == {
        k: want[k] for k in ("landmarks", "robots")}
    if pinned.machine() != RECORD["machine"]:
        _same_to_rounding(got, want)
        return
    assert got["mean_xy_sum_m"] == want["mean_xy_sum_m"]
    assert got["global_map_sha256"] == want["global_map_sha256"]
    assert got["metrics_sha256"] == want["metrics_sha256"]


def test_another_machine_is_held_to_rounding_not_to_the_bit() -> None:
    """The comparison a machine other than the pinning one gets: a record equal to the pinned
    one passes; a landmark 2 mm off, a metric 0.1% off, a landmark more or a changed source
    fail."""
    want = EXPECTED["two_robots"]
    _same_to_rounding(copy.deepcopy(want), want)
    for change in ("mean", "metric", "ids", "sources"):
        got = copy.deepcopy(want)
        if change == "mean":
            got["means_m"][3][0] += 2e-3
        elif change == "metric":
            got["metrics"]["/global_map/landmark_rmse_m"] *= 1.001
        elif change == "ids":
            got["ids"] = got["ids"][:-1]
        else:
            got["sources"][0] = got["sources"][1]
        with pytest.raises(AssertionError):
            _same_to_rounding(got, want)
