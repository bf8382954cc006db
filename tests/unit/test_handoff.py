"""The map FastSLAM hands over carries the particles' spread (moment matching)."""

from __future__ import annotations

import numpy as np
import pytest

from mrslam.maps import combined_map, handoff_map
from mrslam.slam import ParticleSet


def _two_particles(w0: float) -> ParticleSet:
    ps = ParticleSet.create(2, capacity=1)
    # lm_* are copies of the block storage: assign them whole
    ps.lm_mean = np.array([[[0.0, 0.0]], [[2.0, 0.0]]])
    ps.lm_cov = np.tile(np.eye(2) * 0.1, (2, 1, 1, 1))
    ps.lm_id = np.zeros((2, 1), np.int64)
    ps.n_lm[:] = 1
    ps.lm_count = np.ones((2, 1), np.int64)
    ps.log_w = np.log([w0, 1.0 - w0])
    return ps


@pytest.mark.parametrize("method", ["max_weight", "weighted", "moment_matched"])
def test_handoff_covariance_is_the_mixture_about_the_reported_mean(method: str) -> None:
    ps = _two_particles(0.75)
    m = handoff_map(ps, method)  # type: ignore[arg-type]
    mu = m.means[0]
    expected = sum(w * (0.1 * np.eye(2) + np.outer(p - mu, p - mu))
                   for w, p in zip([0.75, 0.25], ps.lm_mean[:, 0], strict=True))
    np.testing.assert_allclose(m.covs[0], expected, atol=1e-12)
    # the method's means are kept
    np.testing.assert_allclose(mu, combined_map(ps, method).means[0])  # type: ignore[arg-type]


def test_eq15_is_kept_on_request_and_shrinks_with_the_weights() -> None:
    ps = _two_particles(0.5)
    eq15 = handoff_map(ps, "weighted", covariance="combination")
    np.testing.assert_allclose(eq15.covs[0], 0.1 * np.eye(2) * 0.5)  # sum w^2 = 1/2
    mm = handoff_map(ps, "weighted")
    assert np.all(np.linalg.eigvalsh(mm.covs[0] - eq15.covs[0]) > 0)
