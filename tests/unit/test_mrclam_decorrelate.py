"""Decorrelating MRCLAM landmark measurements: per landmark, one per interval."""

from __future__ import annotations

import numpy as np
import pytest

from mrslam.config import RealDataConfig
from mrslam.errors import InputError
from mrslam.team.engine import LandmarkThinning


def decorrelate(times_s: np.ndarray, ids: np.ndarray, interval_s: float) -> np.ndarray:
    """Which of the time-ordered measurements a robot with this interval uses, one at a time."""
    th = LandmarkThinning(interval_s)
    return np.array([bool(th.keep(t, np.array([i]))[0]) for t, i in zip(times_s, ids, strict=True)])


def test_one_measurement_per_landmark_per_interval() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.5, 0.9, 1.0, 1.15, 2.2])
    ids = np.array([6, 7, 6, 6, 7, 6, 7, 6])
    keep = decorrelate(t, ids, 1.0)
    # landmark 6 at 0.0, 1.0 and 2.2; landmark 7 at 0.1 and 1.15 (0.9 is 0.8 s after 0.1)
    np.testing.assert_array_equal(keep, [True, True, False, False, False, True, True, True])
    for lid in np.unique(ids):
        used = t[keep & (ids == lid)]
        assert np.all(np.diff(used) >= 1.0)
    assert decorrelate(t, ids, 0.0).all()


def test_interval_is_validated() -> None:
    with pytest.raises(InputError, match="landmark_interval_s"):
        RealDataConfig(landmark_interval_s=-1.0)
