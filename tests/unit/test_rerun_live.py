"""The live Rerun view's pieces: viewer addresses and the covariance ellipses it draws."""

from __future__ import annotations

import numpy as np
import pytest

from mrslam.errors import InputError
from mrslam.viz.rerun_log import ellipse_polylines, viewer_url


@pytest.mark.parametrize("address, url", [
    ("127.0.0.1:9876", "rerun+http://127.0.0.1:9876/proxy"),
    ("localhost:9000", "rerun+http://localhost:9000/proxy"),
    ("[::1]:9876", "rerun+http://[::1]:9876/proxy"),
    ("rerun+http://127.0.0.1:9876", "rerun+http://127.0.0.1:9876/proxy"),
    ("rerun+http://127.0.0.1:9876/proxy", "rerun+http://127.0.0.1:9876/proxy"),
])
def test_viewer_addresses(address: str, url: str) -> None:
    assert viewer_url(address) == url


@pytest.mark.parametrize("bad", ["127.0.0.1", "127.0.0.1:0", "127.0.0.1:70000", "host:port",
                                 "http://127.0.0.1:9876", ""])
def test_a_bad_viewer_address_names_the_option(bad: str) -> None:
    with pytest.raises(InputError, match="--rerun-connect"):
        viewer_url(bad)


def test_ellipse_points_lie_at_n_sigma() -> None:
    rng = np.random.default_rng(5)
    A = rng.normal(0, 1, (6, 2, 2))
    covs = A @ np.swapaxes(A, 1, 2) + 0.01 * np.eye(2)
    means = rng.normal(0, 10, (6, 2))
    lines = ellipse_polylines(means, covs, n_sigma=2.0, n_points=17)
    assert lines.shape == (6, 17, 2)
    d = lines - means[:, None, :]
    m2 = np.einsum("npi,nij,npj->np", d, np.linalg.inv(covs), d)
    np.testing.assert_allclose(m2, 4.0, rtol=1e-9)  # Mahalanobis distance 2 everywhere
    np.testing.assert_allclose(lines[:, 0], lines[:, -1], atol=1e-12)  # closed outlines
