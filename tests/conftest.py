"""Shared fixtures: the data folder (MRSLAM_DATA), tiny worlds, scenario files."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def pytest_sessionstart(session: pytest.Session) -> None:
    """Load FastSLAM's compiled kernels (the ahead-of-time module ``make run`` builds, else
    Numba's JIT, compiling on a machine's first run) before any test: no test's time, or
    Hypothesis deadline, then includes that one-time cost."""
    from mrslam.slam.aot import kernels

    kernels()


def _data_dir() -> Path:
    env = os.environ.get("MRSLAM_DATA")
    return Path(env) if env else (REPO.parent / "shared" / "data")


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The shared data folder; tests needing it skip when it is absent, except under CI."""
    d = _data_dir()
    if not (d / "bailey").is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"data folder {d} is missing under CI (set MRSLAM_DATA)")
        pytest.skip(f"data folder {d} not found; set MRSLAM_DATA to ../shared/data")
    return d


@pytest.fixture(scope="session")
def vp_dir(data_dir: Path) -> Path:
    """The Victoria Park folder; tests needing it skip when it is absent, except under CI."""
    d = data_dir / "victoria_park"
    if not (d / "inputs.dat").is_file():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{d} is missing under CI (set MRSLAM_DATA)")
        pytest.skip(f"{d} not found: the Victoria Park folder is not in MRSLAM_DATA")
    return d


@pytest.fixture(autouse=True)
def _mrslam_data_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MRSLAM_DATA", str(_data_dir()))


@pytest.fixture(autouse=True)
def _close_figures() -> Iterator[None]:
    """Close the matplotlib figures a test left open (figure builders return them open for the
    caller to save; a worker process running hundreds of tests would otherwise keep them all)."""
    yield
    import sys

    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def configs_dir() -> Path:
    return REPO / "configs"


_SMALL_ROBOT_2 = """
[[robots]]
id = 2
start_xy_m = [-4.0, 2.0]
start_heading_deg = 0.0
route_csv = "bailey/example_smallmap_wp.csv"
"""


def small_scenario_toml(particles: int = 20, two_robots: bool = False) -> str:
    """Bailey's small map driven once (seed 3): a scenario that runs in about a second."""
    return f"""
name = "small"
seed = 3
[world]
landmarks_csv = "bailey/example_smallmap_lm.csv"
[[robots]]
id = 1
route_csv = "bailey/example_smallmap_wp.csv"
{_SMALL_ROBOT_2 if two_robots else ""}
[sim]
loops = 1
[filter]
particles = {particles}
"""


@pytest.fixture
def small_scenario(tmp_path: Path):  # type: ignore[no-untyped-def]
    """``small_scenario(particles=20, two_robots=False)`` writes the small scenario file into
    the test's folder and returns its path."""

    def write(particles: int = 20, two_robots: bool = False) -> Path:
        path = tmp_path / "small.toml"
        path.write_text(small_scenario_toml(particles, two_robots))
        return path

    return write
