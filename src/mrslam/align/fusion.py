"""Fusing both sources of alignment evidence, and checking that they agree (beyond the paper).

Fused estimate
    Maximum likelihood over landmark correspondences and the rendezvous transform taken as a
    Gaussian prior ``N(T_rv, cov_rv)``: Gauss-Newton on
    ``sum_k r_k^T W_k r_k + (T - T_rv)^T cov_rv^-1 (T - T_rv)`` (see :mod:`mrslam.align.refine`).
    Correspondences start from RANSAC's supports when RANSAC succeeded; otherwise (and in later
    rounds) they are found by a Mahalanobis gate whose covariances include the current transform
    uncertainty (``R S' R^T + J_T cov_T J_T^T``) plus signature compatibility, one-to-one.

Consistency and trust rule
    ``D^2 = e^T (cov_ransac + cov_rv)^-1 e`` with ``e = T_ransac - T_rv`` (angle wrapped) is
    compared with the chi-square(3) quantile at ``probability`` (11.34 at 0.99). If consistent,
    trust the fused estimate. If not, RANSAC is trusted ("data_association") only when it looks
    reliable, i.e. all of

    - it has at least ``min_supports`` supports,
    - its supports are at least ``min_support_fraction`` of the overlap counted by signature (when
      the overlap is given),
    - the RMS residual of its supports is at most ``max_rms_residual_m``,
    - it is unambiguous: the best clearly distinct hypothesis has at most ``max_ambiguity`` times
      the winner's supports (a repetitive map, e.g. a regular grid of identical landmarks, has
      several near-equal hypotheses);

    otherwise the rendezvous ("inter_robot") is trusted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mrslam.align._checks import check_map
from mrslam.align.associate import AssociationConfig, associate_landmarks
from mrslam.align.refine import gauss_newton_align, transformed_covariances
from mrslam.align.result import AlignmentMethod, AlignmentResult
from mrslam.config import InputModel, NonNeg, Pos, PosInt, Probability
from mrslam.errors import InputError
from mrslam.geometry import transform_points, wrap_angle
from mrslam.maps.landmark_map import LandmarkMap


class FusionConfig(InputModel):
    """Settings of :func:`fuse_alignments`.

    Attributes:
        association: how correspondences are found when re-associating (Mahalanobis gate by
            default).
        rounds: association + Gauss-Newton rounds.
        iterations: Gauss-Newton steps per round.
        huber_k: Huber threshold on Mahalanobis residuals (None: plain least squares).
    """

    association: AssociationConfig = AssociationConfig(gate="mahalanobis", gate_probability=0.99)
    rounds: PosInt = 3
    iterations: PosInt = 10
    huber_k: Pos | None = 3.0


class ConsistencyConfig(InputModel):
    """Thresholds of :func:`check_consistency` (see the module docstring)."""

    probability: Probability = 0.99
    min_supports: PosInt = 5
    min_support_fraction: NonNeg = 0.5
    max_rms_residual_m: Pos = 0.5
    max_ambiguity: NonNeg = 0.7

    @property
    def threshold(self) -> float:
        """chi-square(3) quantile at ``probability``."""
        from scipy.stats import chi2  # lazily: scipy.stats costs ~1 s to import

        return float(chi2.ppf(self.probability, df=3))


@dataclass(frozen=True)
class Consistency:
    """Outcome of :func:`check_consistency`.

    Attributes:
        mahalanobis2: squared Mahalanobis distance between the two transforms (NaN if either
            failed).
        threshold: the chi-square(3) quantile used.
        consistent: ``mahalanobis2 <= threshold``.
        ransac_reliable: whether RANSAC passes the reliability rule.
        trusted: the method to use: ``"fused"`` when consistent, else the one trusted.
        reason: the rule's explanation.
    """

    mahalanobis2: float
    threshold: float
    consistent: bool
    ransac_reliable: bool
    trusted: AlignmentMethod
    reason: str


def transform_difference(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """``T_a - T_b`` with the angle wrapped, ``(3,)``."""
    e = np.asarray(T_a, dtype=float) - np.asarray(T_b, dtype=float)
    e[2] = float(wrap_angle(e[2]))
    return e


def ransac_reliability(
    ransac: AlignmentResult, overlap: int | None, config: ConsistencyConfig
) -> tuple[bool, str]:
    """Apply the reliability rule to a RANSAC result: ``(reliable, explanation)``."""
    problems = []
    if not ransac.success:
        return False, f"RANSAC failed ({ransac.reason})"
    if ransac.score < config.min_supports:
        problems.append(f"{ransac.score} supports < {config.min_supports}")
    if overlap is not None and ransac.score < config.min_support_fraction * overlap:
        problems.append(
            f"{ransac.score} supports < {config.min_support_fraction:g} x overlap {overlap}"
        )
    if not ransac.rms_residual_m <= config.max_rms_residual_m:
        problems.append(
            f"RMS residual {ransac.rms_residual_m:.3f} m > {config.max_rms_residual_m} m"
        )
    if ransac.ambiguity > config.max_ambiguity:
        problems.append(
            f"ambiguous map: a distinct hypothesis has {ransac.runner_up_score} of "
            f"{ransac.score} supports (ratio {ransac.ambiguity:.2f} > {config.max_ambiguity})"
        )
    if problems:
        return False, "RANSAC unreliable: " + "; ".join(problems)
    return True, (
        f"RANSAC reliable: {ransac.score} supports, RMS {ransac.rms_residual_m:.3f} m, "
        f"ambiguity {ransac.ambiguity:.2f}"
    )


def check_consistency(
    ransac: AlignmentResult,
    rendezvous: AlignmentResult,
    overlap: int | None = None,
    config: ConsistencyConfig = ConsistencyConfig(),
) -> Consistency:
    """Mahalanobis test between the RANSAC and rendezvous transforms, and the trust rule.

    Args:
        ransac: a data-association result.
        rendezvous: an inter-robot result.
        overlap: landmarks shared by signature (for the support-fraction rule), or None.
        config: thresholds.
    """
    for name, res in (("ransac", ransac), ("rendezvous", rendezvous)):
        if not isinstance(res, AlignmentResult):
            raise InputError(f"{name}: expected AlignmentResult, got {type(res).__name__}")
    thr = config.threshold
    reliable, why = ransac_reliability(ransac, overlap, config)
    if not rendezvous.success:
        trusted: AlignmentMethod = "data_association"
        return Consistency(float("nan"), thr, False, reliable, trusted,
                           f"rendezvous failed ({rendezvous.reason}); {why}")
    if not ransac.success:
        return Consistency(float("nan"), thr, False, False, "inter_robot", why)
    e = transform_difference(ransac.T, rendezvous.T)
    S = ransac.cov + rendezvous.cov
    try:
        d2 = float(e @ np.linalg.solve(S, e))
    except np.linalg.LinAlgError:
        d2 = float(e @ np.linalg.pinv(S) @ e)
    if d2 <= thr:
        return Consistency(d2, thr, True, reliable, "fused",
                           f"consistent: D^2={d2:.2f} <= {thr:.2f}; fuse both")
    trusted = "data_association" if reliable else "inter_robot"
    return Consistency(
        d2, thr, False, reliable, trusted,
        f"inconsistent: D^2={d2:.2f} > {thr:.2f}; {why}; trust {trusted}",
    )


def fuse_alignments(
    map_m: LandmarkMap,
    map_o: LandmarkMap,
    rendezvous: AlignmentResult,
    ransac: AlignmentResult | None = None,
    config: FusionConfig = FusionConfig(),
) -> AlignmentResult:
    """Maximum-likelihood ``T_m_m'`` from correspondences and the rendezvous prior.

    Args:
        map_m: the self map ``m``.
        map_o: the other map ``m'``.
        rendezvous: a successful inter-robot result (its ``T`` and ``cov`` form the prior).
        ransac: optional data-association result; its supports seed the correspondences.
        config: association and iteration settings.

    Returns:
        ``AlignmentResult`` with ``method="fused"``; ``score`` is the number of correspondences.
        Without any correspondence the result is the prior itself (still ``success=True``).
    """
    check_map(map_m, "map_m")
    check_map(map_o, "map_o")
    if not isinstance(rendezvous, AlignmentResult):
        raise InputError(f"rendezvous: expected AlignmentResult, got {type(rendezvous).__name__}")
    if not rendezvous.success:
        return AlignmentResult.failure("fused", f"rendezvous failed ({rendezvous.reason})")
    if not np.all(np.isfinite(rendezvous.cov)):
        raise InputError("rendezvous.cov: contains NaN or infinite values")
    T_prior, P = rendezvous.T, rendezvous.cov
    use_ransac = ransac is not None and ransac.success and ransac.supports.shape[0] >= 1
    T = (ransac.T if use_ransac and ransac is not None else T_prior).copy()
    cov_T = P.copy()
    pairs = ransac.supports if use_ransac and ransac is not None else None
    sol = None
    for _ in range(config.rounds):
        if pairs is None:
            pts = transform_points(T, map_o.means)
            covs = transformed_covariances(T, map_o.means, map_o.covs, cov_T)
            pairs, _ = associate_landmarks(map_m.means, map_m.covs, map_m.signatures,
                                           pts, covs, map_o.signatures, config.association)
        if pairs.shape[0] == 0:
            break
        sol = gauss_newton_align(
            map_m.means[pairs[:, 0]], map_m.covs[pairs[:, 0]],
            map_o.means[pairs[:, 1]], map_o.covs[pairs[:, 1]],
            T, iterations=config.iterations, huber_k=config.huber_k,
            prior_T=T_prior, prior_cov=P,
        )
        T, cov_T = sol.T, sol.cov
        used = pairs
        pairs = None
        pts = transform_points(T, map_o.means)
        covs = transformed_covariances(T, map_o.means, map_o.covs, cov_T)
        new_pairs, _ = associate_landmarks(map_m.means, map_m.covs, map_m.signatures,
                                           pts, covs, map_o.signatures, config.association)
        if np.array_equal(new_pairs, used):
            pairs = used
            break
        pairs = new_pairs
    if sol is None or pairs is None or pairs.shape[0] == 0:
        return AlignmentResult(
            T=T_prior, cov=P, method="fused", success=True,
            reason="no landmark correspondence under the rendezvous transform; prior only",
        )
    return AlignmentResult(
        T=sol.T,
        cov=sol.cov,
        method="fused",
        success=True,
        reason=f"ML fusion of {used.shape[0]} correspondences with the rendezvous prior",
        supports=used,
        score=int(used.shape[0]),
        n_hypotheses=ransac.n_hypotheses if ransac is not None else 0,
        runner_up_score=ransac.runner_up_score if ransac is not None else 0,
        rms_residual_m=sol.rms_residual_m,
        chi2=sol.chi2,
    )
