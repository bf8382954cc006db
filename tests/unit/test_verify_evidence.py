"""The leader's evidence check of a data association transform (``VerifyConfig.min_supports``,
``min_support_fraction``; :func:`mrslam.align.verify.evidence_check`): two maps with no
landmark in common still give RANSAC a transform a handful of landmarks "support" by chance,
which the support test passes (RANSAC's supports agree with its transform by construction);
the evidence check refuses it with the reason, leaves the leader's state as it was, and keeps a
true alignment."""

from __future__ import annotations

import numpy as np
import pytest

from mrslam.align import OverlapConfig, RansacConfig, SelectionConfig
from mrslam.align.synthetic import MapPair, make_map_pair
from mrslam.align.verify import VerifyConfig, evidence_check
from mrslam.geometry import transform_error
from mrslam.merge import GlobalMap, MergeConfig
from mrslam.team.leader import Leader

T_TRUE = np.array([40.0, -25.0, 1.1])
#: the Victoria Park settings (configs/victoria_park.toml)
EVIDENCE = VerifyConfig(min_supports=20, min_support_fraction=0.25)


def _leader(verify: VerifyConfig) -> Leader:
    # unknown association: signatures are widths (th0 = 3 x 0.05 m, as for the trees)
    sel = SelectionConfig(overlap=OverlapConfig(signature_threshold_m=0.15),
                          ransac=RansacConfig(signature_threshold_m=0.15))
    return Leader(sel, MergeConfig(), verify=verify, known_ids=False)


def _pair(n_shared: int, seed: int) -> MapPair:
    # 100 trees a map, 0.02 per m^2 (a 70 m square), diameters 0.2-0.8 m measured to 5 cm,
    # positions to 0.2 m: with no tree in common RANSAC's best transform has 7-12 supports
    # (Victoria Park's wrong ones: 4-11), a true one about as many as the trees shared
    return make_map_pair(np.random.default_rng(seed), n_shared, 100 - n_shared,
                         100 - n_shared, T_TRUE, density_per_m2=0.02, position_sigma_m=0.2,
                         signature_sigma_m=0.05, width_range_m=(0.2, 0.8), z_range_m=(0.0, 0.0))


def _true_pairs(p: MapPair, supports: np.ndarray) -> int:
    """How many of RANSAC's supports pair a tree with itself (map ids are the true ones)."""
    s = np.asarray(supports, dtype=np.int64).reshape(-1, 2)
    return int(np.sum(p.map_self.ids[s[:, 0]] == p.map_other.ids[s[:, 1]]))


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_maps_with_no_common_tree_are_refused_with_the_reason(seed: int) -> None:
    p = _pair(0, seed)
    old = _leader(VerifyConfig()).receive(p.map_self, p.map_other)
    # the chance alignment RANSAC finds passes the support test: without the check it is merged
    assert old.result.success and old.accepted and old.global_map.robots == (1, 2)
    n = old.result.supports.shape[0]
    assert _true_pairs(p, old.result.supports) == 0 and 0 < n < 20
    leader = _leader(EVIDENCE)
    arr = leader.receive(p.map_self, p.map_other)
    # the same hypothesis (RANSAC is seeded), refused, and nothing of it kept
    assert arr.result.success and np.array_equal(arr.result.T, old.result.T)
    assert not arr.accepted and not arr.merged and arr.global_map.robots == (1,)
    assert arr.verdict.reason.startswith("refused: too little evidence for a data association "
                                         f"transform ({n} supports < min_supports 20")
    assert "not in the global map" in arr.contribution
    assert leader.accepted == {} and leader.out == {} and leader.previous(2) is None
    assert np.all(np.isnan(arr.T)) and arr.global_map == GlobalMap.from_leader(p.map_self)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_a_refusal_after_a_merge_leaves_the_global_map_as_it_was(seed: int) -> None:
    good, other = _pair(80, seed), _pair(0, seed + 100)
    leader = _leader(EVIDENCE)
    first = leader.receive(good.map_self, good.map_other)
    assert first.accepted and first.global_map.robots == (1, 2)
    T0 = first.T.copy()
    # the same follower sends a map of another part of the park (no tree in common)
    arr = leader.receive(good.map_self, other.map_other)
    assert arr.result.success and _true_pairs(other, arr.result.supports) == 0
    assert not arr.accepted and "too little evidence" in arr.verdict.reason
    # the chance hypothesis contradicts nothing: the follower is not taken out, its transform
    # and its last merged map stay
    assert leader.out == {} and np.array_equal(leader.accepted[2][0], T0)
    assert np.array_equal(arr.T, T0) and arr.global_map.robots == (1, 2)
    assert arr.global_map == first.global_map and leader.merger is not None
    assert leader.merger.followers[2].map is good.map_other
    assert arr.contribution.startswith("not merged (RANSAC's hypothesis has too little "
                                       "evidence") and "the last map that earned it stays" in (
        arr.contribution)
    # without the check the chance hypothesis (accepted or not) changes the global map
    plain = _leader(VerifyConfig())
    plain.receive(good.map_self, good.map_other)
    changed = plain.receive(good.map_self, other.map_other)
    assert changed.global_map != first.global_map


@pytest.mark.parametrize("seed", [3, 5, 6])
def test_a_true_alignment_has_the_evidence_and_is_merged(seed: int) -> None:
    p = _pair(60, seed)
    arr = _leader(EVIDENCE).receive(p.map_self, p.map_other)
    assert arr.accepted and arr.global_map.robots == (1, 2), arr.verdict.reason
    n = arr.result.supports.shape[0]
    assert n >= 40 and n >= 0.25 * arr.overlap and _true_pairs(p, arr.result.supports) >= 0.9 * n
    err = transform_error(arr.result.T, T_TRUE)
    assert abs(err[0]) < 0.3 and abs(err[1]) < 0.3 and abs(err[2]) < 0.01


def test_the_check_is_off_by_default_and_for_other_methods() -> None:
    p = _pair(0, 3)
    res = _leader(VerifyConfig()).receive(p.map_self, p.map_other).result
    n = res.supports.shape[0]
    assert evidence_check(res, 200, VerifyConfig()) == ""
    assert evidence_check(res, 200, VerifyConfig(min_supports=n)) == ""
    assert evidence_check(res, 200, VerifyConfig(min_supports=n + 1)) == (
        f"too little evidence for a data association transform ({n} supports < min_supports "
        f"{n + 1}; RANSAC: {res.reason})")
    assert evidence_check(res, 4 * n + 4, VerifyConfig(min_support_fraction=0.25)) == (
        f"too little evidence for a data association transform ({n} supports < 0.25 x overlap "
        f"{4 * n + 4}; RANSAC: {res.reason})")
    assert evidence_check(res, 4 * n, VerifyConfig(min_support_fraction=0.25)) == ""
    assert evidence_check(res, None, VerifyConfig(min_support_fraction=0.25)) == ""
    both = evidence_check(res, 4 * n + 4, EVIDENCE)
    assert f"{n} supports < min_supports 20; {n} supports < 0.25 x overlap" in both
    other = type(res).failure("inter_robot", "no measurement")
    assert evidence_check(other, 100, EVIDENCE) == ""
