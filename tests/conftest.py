"""Shared fixtures: the data folder (MRSLAM_DATA), tiny worlds, scenario files."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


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


@pytest.fixture(autouse=True)
def _mrslam_data_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MRSLAM_DATA", str(_data_dir()))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def configs_dir() -> Path:
    return REPO / "configs"
