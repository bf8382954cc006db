"""FastSLAM 2.0's ahead-of-time kernels (:mod:`mrslam.slam.aot`) against the JIT ones.

The extension module the set-up step builds is compiled from the same Python functions as the
Numba JIT kernels, with the same error model and no fast-math: a filter run on it must give the
JIT run's particles, weights and maps to the bit, with known and with unknown association and
through resampling. A build of other kernel source than today's is never loaded, and
``MRSLAM_KERNELS=jit`` takes the JIT kernels whatever is built.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from mrslam.slam import FastSlam2, FilterNoise, aot
from mrslam.slam.models import h

NOISE = FilterNoise(np.diag([0.3**2, math.radians(3) ** 2]),
                    np.diag([0.1**2, math.radians(1) ** 2]), 4.0)
LANDMARKS = np.array([[10.0, 0.0], [0.0, 8.0], [-6.0, -6.0], [7.0, 7.0], [-9.0, 2.0],
                      [3.0, -9.0], [12.0, -4.0], [-3.0, 11.0], [15.0, 6.0], [-12.0, -8.0]])
WIDTHS = np.linspace(0.2, 1.1, len(LANDMARKS))


@pytest.fixture(scope="module")
def aot_kernels() -> SimpleNamespace:
    mod = aot.load()
    if mod is None:
        why = ("no ahead-of-time build of today's kernel source beside mrslam/slam/_kernels.py "
               "(make run's set-up, python -m mrslam.compile_kernels, builds it)")
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{why}; under CI make run has built it")
        pytest.skip(why)
    return mod


@pytest.fixture
def restore_loaded() -> Iterator[None]:
    saved = list(aot._LOADED)
    yield
    aot._LOADED[:] = saved


def _jit() -> Any:
    from mrslam.slam import _kernels

    _kernels.warm_up()
    return _kernels


def _run(kern: Any, known: bool, M: int = 60, steps: int = 60, seed: int = 5) -> FastSlam2:
    """A filter driven round the landmarks on ``kern`` (the same noise draws for every call)."""
    aot._LOADED[:] = [kern]
    f = FastSlam2(M, NOISE, np.random.default_rng(seed), compiled=True,
                  association="known" if known else "unknown", resample_threshold=0.9)
    rng = np.random.default_rng(seed + 1)
    pose = np.zeros(3)
    for k in range(steps):
        f.predict_unicycle(1.0, 0.12, 0.25)
        pose = pose + [0.25 * math.cos(pose[2]), 0.25 * math.sin(pose[2]), 0.03]
        n = 4 + k % 7
        z = h(pose, LANDMARKS[:n]) + rng.normal(0, [0.1, math.radians(1)], (n, 2))
        if known:
            f.update(z, ids=np.arange(n))
        else:
            sig = np.column_stack([WIDTHS[:n] + rng.normal(0, 0.02, n), np.zeros(n)])
            f.update(z, signatures=sig)
        f.pose_estimate()
    return f


@pytest.mark.parametrize("known", [True, False], ids=["known ids", "unknown association"])
def test_ahead_of_time_kernels_give_the_jit_run_to_the_bit(
        aot_kernels: SimpleNamespace, restore_loaded: None, known: bool) -> None:
    a = _run(aot_kernels, known)
    b = _run(_jit(), known)
    assert a.n_resamples > 3  # resampling (a kernel of its own) is exercised
    pa, pb = a.particles, b.particles
    assert int(pa.n_lm.max()) >= 6
    for name in ("pose", "pose_cov", "log_w", "n_lm", "lm_mean", "lm_cov", "lm_sig",
                 "lm_count", "lm_id"):
        np.testing.assert_array_equal(getattr(pa, name), getattr(pb, name), err_msg=name)
    assert (a.n_gated, a.n_resamples) == (b.n_gated, b.n_resamples)
    mean_a, cov_a = a.pose_estimate()
    mean_b, cov_b = b.pose_estimate()
    np.testing.assert_array_equal(mean_a, mean_b)
    np.testing.assert_array_equal(cov_a, cov_b)


def test_a_build_of_other_source_is_never_loaded(
        aot_kernels: SimpleNamespace, monkeypatch: pytest.MonkeyPatch) -> None:
    assert aot.built()
    monkeypatch.setattr(aot, "source_digest", lambda: "0" * 64)  # the kernels edited since
    assert not aot.built()
    assert aot.load() is None


def test_no_record_of_a_build_means_no_build(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(aot, "stamp_path", lambda: tmp_path / "absent.sha256")
    assert not aot.built()
    assert aot.load() is None


def test_mrslam_kernels_jit_takes_the_jit_kernels(
        aot_kernels: SimpleNamespace, monkeypatch: pytest.MonkeyPatch,
        restore_loaded: None) -> None:
    monkeypatch.setenv("MRSLAM_KERNELS", "jit")
    assert aot.load() is None
    aot._LOADED.clear()
    kern = aot.kernels()
    assert not getattr(kern, "ahead_of_time", False)
    assert kern.__name__ == "mrslam.slam._kernels"


def test_a_process_on_the_built_kernels_never_imports_numba(
        aot_kernels: SimpleNamespace) -> None:
    code = ("import sys; from mrslam.slam.aot import kernels; k = kernels(); "
            "print(k.ahead_of_time, 'numba' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k != "MRSLAM_KERNELS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=env).stdout.split()
    assert out == ["True", "False"]
