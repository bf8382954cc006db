"""RANSAC's sampled search against the paper's exhaustive search."""

from __future__ import annotations

import numpy as np
import pytest

from mrslam.align import ransac_align
from mrslam.align.ransac import RansacConfig
from mrslam.align.synthetic import make_map_pair
from mrslam.errors import InputError


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("n", [35, 200])
def test_sampled_and_exhaustive_search_agree_on_paper_sized_maps(n, seed):
    pair = make_map_pair(np.random.default_rng(seed), n_shared=n // 2, n_only_self=n // 4,
                         n_only_other=n // 4, T_self_other=(12.0, -4.0, 2.5))
    ex = ransac_align(pair.map_self, pair.map_other, RansacConfig(search="exhaustive"))
    sa = ransac_align(pair.map_self, pair.map_other, RansacConfig(search="sampled", seed=seed))
    auto = ransac_align(pair.map_self, pair.map_other)
    assert ex.success and sa.success
    assert ex.reason.startswith("exhaustive") and sa.reason.startswith("sampled")
    assert auto.reason.startswith("exhaustive")  # the paper's maps keep the paper's search
    np.testing.assert_allclose(auto.T, ex.T)
    # the refinement keeps its hypothesis' supports and only adds free ones (issue 23), so two
    # hypotheses of the same truth can end one support apart in a dense map (200 landmarks:
    # up to 1.3 cm measured); the paper-sized map ends identical
    if n <= 35:
        np.testing.assert_allclose(sa.T, ex.T, atol=1e-6)
        np.testing.assert_array_equal(sa.supports, ex.supports)
    else:
        assert np.abs(sa.T - ex.T).max() < 0.03
        common = {tuple(r) for r in sa.supports.tolist()} & {tuple(r) for r in ex.supports.tolist()}
        assert len(common) >= 0.97 * max(len(sa.supports), len(ex.supports))
    err = ex.T - pair.T_self_other
    assert np.hypot(err[0], err[1]) < 0.2
    assert abs((err[2] + np.pi) % (2 * np.pi) - np.pi) < 0.01


def test_sampled_search_recovers_transform_on_a_large_map():
    pair = make_map_pair(np.random.default_rng(9), n_shared=1500, n_only_self=750,
                         n_only_other=750, T_self_other=(-30.0, 20.0, -1.0))
    res = ransac_align(pair.map_self, pair.map_other)  # 2,250 candidates: auto samples
    assert res.success and res.reason.startswith("sampled")
    err = res.T - pair.T_self_other
    assert np.hypot(err[0], err[1]) < 0.05
    assert abs(err[2]) < 1e-3
    assert res.supports.shape[0] >= 1400


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"search": "greedy"}, "search"), ({"confidence": 1.0}, "confidence"),
    ({"min_hypotheses": 0}, "min_hypotheses"), ({"max_samples": 0}, "max_samples"),
    ({"seed": -1}, "seed")])
def test_search_config_validation(kwargs, match):
    with pytest.raises(InputError, match=match):
        RansacConfig(**kwargs)
