"""One map per robot from its M particle maps (paper section V.A).

- ``max_weight``: the map of the particle with the largest weight (ref. [8]).
- ``weighted``: the paper's combination, eq. 14-15: ``mu_i = sum_p w_p mu_i^[p]``,
  ``Sigma_i = sum_p w_p^2 Sigma_i^[p]``. It treats the particles' estimates as independent, which
  they are not (they share the pose history), so its covariances are optimistic.
- ``moment_matched``: the same mean with the mixture covariance
  ``sum_p w_p (Sigma_i^[p] + (mu_i^[p] - mu_i)(mu_i^[p] - mu_i)^T)``, the consistent one.

Landmarks are matched across particles by id: under known association the true id, otherwise the
creation tag of the observation that initialised the landmark (two particles holding the same tag
hold descendants of the same initialisation). A landmark held only by some particles is combined
over those, with their weights renormalised, and kept if they carry at least
``min_support`` of the total weight.

The map a robot hands to alignment, merging and planning is :func:`handoff_map`: the chosen
method's means with the covariance of the particle mixture about them (moment matching), so the
particles' spread is part of the uncertainty. Eq. 15's ``sum w^2 Sigma`` shrinks like ``1/M``
with the particle count whatever the spread; it is kept for the paper's Table I only
(``map.handoff_covariance = "combination"``).
"""

from __future__ import annotations

from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap

CombineMethod = Literal["max_weight", "weighted", "moment_matched"]
HandoffCovariance = Literal["moment_matched", "combination"]


class ParticleMaps(Protocol):
    """The particle arrays a map is built from (``mrslam.slam.ParticleSet`` is one)."""

    lm_mean: NDArray[np.float64]
    lm_cov: NDArray[np.float64]
    lm_sig: NDArray[np.float64]
    lm_count: NDArray[np.int64]
    lm_id: NDArray[np.int64]
    n_lm: NDArray[np.int64]

    @property
    def weights(self) -> NDArray[np.float64]: ...


def max_weight_map(ps: ParticleMaps, robot_id: int = 0) -> LandmarkMap:
    """The map of the maximum-weight particle."""
    m = int(np.argmax(ps.weights))
    n = int(ps.n_lm[m])
    order = np.argsort(ps.lm_id[m, :n], kind="stable")
    return LandmarkMap(
        ids=ps.lm_id[m, :n][order],
        means=ps.lm_mean[m, :n][order],
        covs=ps.lm_cov[m, :n][order],
        signatures=ps.lm_sig[m, :n][order],
        counts=ps.lm_count[m, :n][order],
        robot_id=robot_id,
        meta={"combine": "max_weight", "particle": m},
    )


def combined_map(ps: ParticleMaps, method: CombineMethod = "moment_matched", robot_id: int = 0,
                 min_support: float = 0.5) -> LandmarkMap:
    """The combination of all particles' maps (eq. 14-15, or moment matched)."""
    if method == "max_weight":
        return max_weight_map(ps, robot_id)
    if method not in ("weighted", "moment_matched"):
        raise InputError(f"unknown map combination method {method!r}")
    w = ps.weights
    C = ps.lm_id.shape[1]
    used = np.arange(C)[None, :] < ps.n_lm[:, None]
    rows, slots = np.nonzero(used)
    if rows.size == 0:
        return LandmarkMap.empty(robot_id)
    ids_flat = ps.lm_id[rows, slots]
    uniq, inv = np.unique(ids_flat, return_inverse=True)
    wf = w[rows]
    support = np.bincount(inv, weights=wf, minlength=uniq.size)
    wn = wf / support[inv]  # weights renormalised over the particles holding each landmark
    mu_f = ps.lm_mean[rows, slots]
    cov_f = ps.lm_cov[rows, slots]
    mean = np.zeros((uniq.size, 2))
    np.add.at(mean, inv, wn[:, None] * mu_f)
    if method == "weighted":
        cov = np.zeros((uniq.size, 2, 2))
        np.add.at(cov, inv, (wn * wn)[:, None, None] * cov_f)
    else:
        d = mu_f - mean[inv]
        outer = d[:, :, None] * d[:, None, :]
        cov = np.zeros((uniq.size, 2, 2))
        np.add.at(cov, inv, wn[:, None, None] * (cov_f + outer))
    sig = np.zeros((uniq.size, 2))
    np.add.at(sig, inv, wn[:, None] * ps.lm_sig[rows, slots])
    cnt = np.zeros(uniq.size)
    np.add.at(cnt, inv, wn * ps.lm_count[rows, slots])
    keep = support >= min_support - 1e-12
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    return LandmarkMap(
        ids=uniq[keep],
        means=mean[keep],
        covs=cov[keep],
        signatures=sig[keep],
        counts=np.rint(cnt[keep]).astype(np.int64),
        robot_id=robot_id,
        meta={"combine": method},
    )


def handoff_map(ps: ParticleMaps, method: CombineMethod = "moment_matched", robot_id: int = 0,
                covariance: HandoffCovariance = "moment_matched") -> LandmarkMap:
    """The map a robot hands over: ``method``'s means and landmarks, and with
    ``covariance="moment_matched"`` the mixture covariance about those means,
    ``sum_p w_p (Sigma^[p] + (mu^[p] - mu)(mu^[p] - mu)^T)`` over the particles holding each
    landmark (weights renormalised), i.e. the moment-matched covariance plus the offset of the
    reported mean from the mixture mean. ``covariance="combination"`` returns
    :func:`combined_map` unchanged (eq. 15 for ``weighted``; Table I)."""
    m = combined_map(ps, method, robot_id)
    if covariance == "combination" or method == "moment_matched" or len(m) == 0:
        return m
    if covariance != "moment_matched":
        raise InputError(f"unknown handoff covariance {covariance!r}")
    mm = combined_map(ps, "moment_matched", robot_id, min_support=0.0)
    idx = np.searchsorted(mm.ids, m.ids)
    d = m.means - mm.means[idx]
    cov = mm.covs[idx] + d[:, :, None] * d[:, None, :]
    return LandmarkMap(ids=m.ids, means=m.means, covs=0.5 * (cov + np.swapaxes(cov, 1, 2)),
                       signatures=m.signatures, counts=m.counts, robot_id=robot_id,
                       meta={**m.meta, "covariance": "moment_matched"})
