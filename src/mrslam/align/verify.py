"""Checks a transform must pass before it is merged (beyond the paper).

A wrong transform merged once corrupts the global map, so the leader tests every candidate
``T_self_other`` against the evidence it has, in the spirit of pairwise consistency
maximisation (Mangelson et al., ICRA 2018): a transform is kept only if it is consistent with
the measurements it explains and with the other transforms of the same pair.

1. **Support**: the landmarks both maps hold (same ids under known association, else RANSAC's
   supports) must agree under ``T``: residual ``r_i = p_i - (R p'_j + d)`` with covariance
   ``S_i = Sigma_i + R Sigma'_j R^T`` (eq. 11), the two maps' shape covariances where they have
   them (:attr:`LandmarkMap.fit_covs`: each map's error relative to itself; the drift common to
   a map's frame is a rigid motion, which ``T`` absorbs, and would let any transform pass); a
   shared landmark supports ``T`` when
   ``r_i^T S_i^-1 r_i < chi2_2(landmark_gate_probability)`` or ``|r_i| < support_distance_m``
   (RANSAC's support distance: particle-filter maps are often overconfident, and a map's own
   drift is no evidence against the transform). At least ``min_inlier_fraction`` of them must
   support it. The transform's own covariance is left out on purpose: a transform is not made
   acceptable by being uncertain. With fewer than ``min_shared`` shared landmarks the test
   cannot decide and the transform is *unverified*: a landmark-fitted one (data association,
   fused) is then accepted only when a second method's transform agrees (step 2); an
   inter-robot transform rests on its own measurement, gated by step 3.
2. **Agreement** of two transforms (the other method's where both exist, and the transform
   accepted earlier for the same pair, which must be the same because each robot's frame is
   fixed): ``e^T (cov_a + cov_b)^-1 e < chi2_3(transform_gate_probability)`` with ``e`` the
   wrapped difference. When two methods disagree, neither vetoes the other unchecked: with
   enough shared landmarks they decide; without, the rival vetoes only if it holds up on its
   own evidence (:func:`rival_evidence`: its own supports, RANSAC's runner-up margin, the
   earlier transform), and the refusal records both sides.
3. **A landmark-fitted transform's own evidence** (beyond the paper, off by default): a data
   association transform needs at least ``min_supports`` supports and ``min_support_fraction``
   of the signature overlap. RANSAC's supports agree with its transform by construction (step 1
   cannot refuse them), so in a repetitive world (trees in rows) a transform explaining a handful
   of landmarks by chance passes step 1; a true alignment of maps that share the area explains a
   fair part of what their signatures let match (:func:`evidence_check`).
4. **Robot-robot measurements** against the current estimates (:func:`gate_robot_measurement`):
   the two ranges of a mutual observation must agree, and with an accepted transform the
   measurements must match the ones it predicts from both robots' poses.

:func:`verify_transform` combines them into a :class:`Verdict` with its reason. No maths here
leaves the caller's frame conventions: ``T`` maps points of ``map_other`` into ``map_self``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mrslam.align.fusion import ConsistencyConfig, ransac_reliability, transform_difference
from mrslam.align.refine import transformed_covariances
from mrslam.align.rendezvous import Rendezvous
from mrslam.align.result import AlignmentResult
from mrslam.arrays import FloatArray, IntArray
from mrslam.config import InputModel, NonNeg, NonNegInt, Pos, PosInt, Probability
from mrslam.errors import InputError
from mrslam.geometry import compose, transform_points, wrap_angle
from mrslam.maps.landmark_map import LandmarkMap


class VerifyConfig(InputModel):
    """Thresholds of the checks (see the module docstring).

    Attributes:
        landmark_gate_probability: chi-square(2) probability of a shared landmark's residual.
        min_inlier_fraction: fraction of the shared landmarks that must be inside that gate.
        min_shared: shared landmarks needed for the support test to decide.
        support_distance_m: a shared landmark closer than this under ``T`` supports it [m].
        transform_gate_probability: chi-square(3) probability of the agreement test.
        robot_gate_probability: chi-square probability of the robot-robot measurement gate.
        reliability: the rule a RANSAC rival must pass before it vetoes a candidate the shared
            landmarks cannot decide (:func:`rival_evidence`; ``max_ambiguity`` is the runner-up
            margin).
        min_supports: a data association transform with fewer supports is refused (0: off).
        min_support_fraction: ... or with fewer supports than this fraction of the signature
            overlap (0: off).
    """

    landmark_gate_probability: Probability = 0.999
    min_inlier_fraction: Probability = 0.6
    min_shared: PosInt = 3
    support_distance_m: Pos = 1.0
    transform_gate_probability: Probability = 0.999
    robot_gate_probability: Probability = 0.999
    reliability: ConsistencyConfig = ConsistencyConfig()
    min_supports: NonNegInt = 0
    min_support_fraction: NonNeg = 0.0


@dataclass(frozen=True)
class SupportCheck:
    """Outcome of :func:`support_check`.

    Attributes:
        n_shared: landmarks both maps hold.
        n_inliers: those inside the residual gate.
        mean_nis: mean squared Mahalanobis residual over the shared landmarks (NaN if none).
        verified: ``n_shared >= min_shared`` (the test can decide).
        passed: not verified, or enough inliers.
        reason: one line.
    """

    n_shared: int
    n_inliers: int
    mean_nis: float
    verified: bool
    passed: bool
    reason: str


@dataclass(frozen=True)
class Verdict:
    """Whether a candidate transform may be merged.

    Attributes:
        accepted: merge it (it replaces any earlier transform of the pair).
        reason: why, in one line.
        support: the support test of the candidate.
    """

    accepted: bool
    reason: str
    support: SupportCheck



def _chi2_ppf(probability: float, df: int) -> float:
    """Chi-square quantile (scipy.stats imported lazily: it costs about 1 s to import)."""
    from scipy.stats import chi2

    return float(chi2.ppf(probability, df))

def shared_by_id(map_self: LandmarkMap, map_other: LandmarkMap) -> IntArray:
    """``(K, 2)`` index pairs ``(i, j)`` of landmarks with the same id (known association)."""
    pos = {int(v): i for i, v in enumerate(map_self.ids.tolist())}
    pairs = [(pos[int(v)], j) for j, v in enumerate(map_other.ids.tolist()) if int(v) in pos]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def support_check(map_self: LandmarkMap, map_other: LandmarkMap, T: FloatArray,
                  pairs: IntArray, config: VerifyConfig = VerifyConfig()) -> SupportCheck:
    """Residuals of the shared landmarks ``pairs`` ``(K, 2)`` under ``T`` against their
    covariances (module docstring, step 1)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    k = int(pairs.shape[0])
    if k == 0:
        return SupportCheck(0, 0, float("nan"), False, True, "no shared landmarks to check")
    i, j = pairs[:, 0], pairs[:, 1]
    pts = map_other.means[j]
    S = map_self.fit_covs[i] + transformed_covariances(T, pts, map_other.fit_covs[j])
    r = map_self.means[i] - transform_points(T, pts)
    nis = np.einsum("ni,ni->n", r, np.linalg.solve(S, r[..., None])[..., 0])
    gate = float(_chi2_ppf(config.landmark_gate_probability, 2))
    near = np.einsum("ni,ni->n", r, r) < config.support_distance_m ** 2
    n_in = int(np.sum((nis < gate) | near))
    verified = k >= config.min_shared
    passed = (not verified) or n_in >= config.min_inlier_fraction * k
    text = (f"{n_in} of {k} shared landmarks agree (gate {config.landmark_gate_probability:g} "
            f"or {config.support_distance_m:g} m; median residual "
            f"{float(np.median(np.sqrt(np.einsum('ni,ni->n', r, r)))):.2f} m)")
    if not verified:
        text += f"; fewer than {config.min_shared}: unverified"
    return SupportCheck(k, n_in, float(np.mean(nis)), verified, passed, text)


def transforms_agree(T_a: FloatArray, cov_a: FloatArray, T_b: FloatArray, cov_b: FloatArray,
                     probability: float = 0.999) -> tuple[bool, float]:
    """``(agree, D^2)``: the chi-square(3) test of two estimates of one transform."""
    e = transform_difference(np.asarray(T_a), np.asarray(T_b))
    S = np.asarray(cov_a, dtype=float) + np.asarray(cov_b, dtype=float)
    if not np.all(np.isfinite(S)):
        return True, float("nan")
    d2 = float(e @ np.linalg.pinv(S) @ e)
    return d2 <= float(_chi2_ppf(probability, 3)), d2


def _predict(q: FloatArray) -> FloatArray:
    """``(rho_so, theta_so, rho_os, theta_os)`` from ``q = (pose_self, pose_other, T)``."""
    x1 = q[:3]
    x2 = compose(q[6:9], q[3:6])
    dx, dy = x2[0] - x1[0], x2[1] - x1[1]
    rho = math.hypot(dx, dy)
    return np.array([rho, wrap_angle(math.atan2(dy, dx) - x1[2]), rho,
                     wrap_angle(math.atan2(-dy, -dx) - x2[2])])


def gate_robot_measurement(rv: Rendezvous, T: FloatArray | None = None,
                           cov_T: FloatArray | None = None,
                           probability: float = 0.999) -> tuple[bool, str]:
    """Gate a mutual robot-robot observation against the current estimates.

    Always: the two measured ranges must agree, ``(rho_so - rho_os)^2 / (s_so^2 + s_os^2) <
    chi2_1(p)``. With a transform ``T`` (and its covariance) accepted earlier: the innovation
    of the four measurements against the ones predicted from ``pose_self``, ``T * pose_other``
    (first order in the poses and ``T``, numerical Jacobian) must satisfy ``chi2_4(p)``.

    Returns:
        ``(ok, reason)``.
    """
    o = rv.observation
    var = o.sigma_range_self_other_m ** 2 + o.sigma_range_other_self_m ** 2
    dr = o.range_self_other_m - o.range_other_self_m
    d2 = dr * dr / max(var, 1e-12)
    if d2 > float(_chi2_ppf(probability, 1)):
        return False, (f"robot-robot ranges disagree ({o.range_self_other_m:.2f} m vs "
                       f"{o.range_other_self_m:.2f} m)")
    if T is None:
        return True, "robot-robot ranges agree"
    Tv = np.asarray(T, dtype=float)
    if Tv.shape != (3,) or not np.all(np.isfinite(Tv)):
        raise InputError("gate_robot_measurement: T must be a finite (3,) transform")
    q = np.concatenate([rv.pose_self, rv.pose_other, Tv])
    C = np.zeros((9, 9))
    C[:3, :3] = rv.pose_self_cov
    C[3:6, 3:6] = rv.pose_other_cov
    if cov_T is not None and np.all(np.isfinite(cov_T)):
        C[6:, 6:] = cov_T
    z0 = _predict(q)
    J = np.zeros((4, 9))
    h = 1e-6
    for k in range(9):
        dq = q.copy()
        dq[k] += h
        dz = _predict(dq) - z0
        dz[1::2] = wrap_angle(dz[1::2])
        J[:, k] = dz / h
    z = np.array([o.range_self_other_m, o.bearing_self_other_rad, o.range_other_self_m,
                  o.bearing_other_self_rad])
    v = z - z0
    v[1::2] = wrap_angle(v[1::2])
    S = J @ C @ J.T + o.noise_cov
    nis = float(v @ np.linalg.pinv(S) @ v)
    if nis > float(_chi2_ppf(probability, 4)):
        return False, (f"robot-robot measurement inconsistent with the accepted transform "
                       f"(NIS {nis:.1f})")
    return True, f"robot-robot measurement consistent with the accepted transform (NIS {nis:.1f})"


def rival_evidence(name: str, res: AlignmentResult, map_self: LandmarkMap,
                   map_other: LandmarkMap, previous: tuple[FloatArray, FloatArray] | None,
                   config: VerifyConfig = VerifyConfig()) -> tuple[bool, str]:
    """Whether a rival transform ``res`` (the other method's) holds up on its own evidence,
    before it may veto a candidate the shared landmarks cannot decide: ``(credible, why)``.

    - Every method: it must agree with the transform accepted earlier for the pair, if any.
    - Data association (RANSAC; any result with supports and a score): its own supports must
      pass the support test under it (:func:`support_check`, verified), and it must pass the
      reliability rule (:func:`mrslam.align.fusion.ransac_reliability`: enough supports, small
      residuals, and a runner-up margin: with repeating geometry a distinct hypothesis explains
      nearly as many landmarks and the winner is a guess).
    - The inter-robot transform's own evidence is its measurement, which the leader gates
      before it reaches here (:func:`gate_robot_measurement`).
    """
    if previous is not None:
        agree, d2 = transforms_agree(np.asarray(res.T), np.asarray(res.cov), previous[0],
                                     previous[1], config.transform_gate_probability)
        if not agree:
            return False, f"inconsistent with the earlier transform (D^2 {d2:.1f})"
    if res.method == "inter_robot" or res.score <= 0:
        return True, "its robot-robot measurement passed its gate"
    own = support_check(map_self, map_other, np.asarray(res.T),
                        np.asarray(res.supports, dtype=np.int64).reshape(-1, 2), config)
    if not (own.verified and own.passed):
        return False, f"its own supports: {own.reason}"
    reliable, why = ransac_reliability(res, None, config.reliability)
    return reliable, why


def evidence_check(candidate: AlignmentResult, overlap: int | None,
                   config: VerifyConfig = VerifyConfig()) -> str:
    """Why a data association ``candidate`` has too little evidence of its own (module
    docstring, step 3): ``""`` when it has enough, for another method, or with the checks off."""
    if candidate.method != "data_association" or not candidate.success:
        return ""
    n = int(np.asarray(candidate.supports).reshape(-1, 2).shape[0])
    problems = []
    if n < config.min_supports:
        problems.append(f"{n} supports < min_supports {config.min_supports}")
    if overlap is not None and config.min_support_fraction > 0 and (
            n < config.min_support_fraction * overlap):
        problems.append(f"{n} supports < {config.min_support_fraction:g} x overlap {overlap}")
    if not problems:
        return ""
    return (f"too little evidence for a data association transform ({'; '.join(problems)}; "
            f"RANSAC: {candidate.reason})")


def verify_transform(map_self: LandmarkMap, map_other: LandmarkMap,
                     candidate: AlignmentResult, pairs: IntArray,
                     others: dict[str, AlignmentResult | None] | None = None,
                     previous: tuple[FloatArray, FloatArray] | None = None,
                     config: VerifyConfig = VerifyConfig(),
                     overlap: int | None = None) -> Verdict:
    """Decide whether ``candidate`` may be merged (module docstring).

    Args:
        map_self, map_other: the maps it aligns.
        candidate: the transform the selector chose.
        pairs: ``(K, 2)`` shared landmarks ``(i in map_self, j in map_other)``.
        others: the other methods' results of this alignment, by name (failed ones ignored).
        previous: ``(T, cov)`` accepted earlier for the same pair, or None.
        config: thresholds.
        overlap: the signature overlap (for ``min_support_fraction``), or None.
    """
    if not candidate.success:
        empty = SupportCheck(0, 0, float("nan"), False, False, "no transform")
        return Verdict(False, f"no transform ({candidate.reason})", empty)
    T, cov = np.asarray(candidate.T), np.asarray(candidate.cov)
    sc = support_check(map_self, map_other, T, pairs, config)
    if not sc.passed:
        return Verdict(False, f"refused: support {sc.reason}", sc)
    weak = evidence_check(candidate, overlap, config)
    if weak:
        return Verdict(False, f"refused: {weak}", sc)
    notes = [f"support {sc.reason}"]
    if not sc.verified and candidate.method != "inter_robot":
        # a landmark-fitted transform on fewer than min_shared shared landmarks: accepted only
        # when a second method agrees (an inter-robot transform rests on its gated measurement)
        seconds = [name for name, res in (others or {}).items()
                   if res is not None and res.success and res is not candidate
                   and transforms_agree(T, cov, res.T, res.cov,
                                        config.transform_gate_probability)[0]]
        if not seconds:
            return Verdict(False, f"refused: unverified (support {sc.reason}) and no second "
                                  "method agrees", sc)
        notes.append(f"unverified, the {seconds[0]} transform agrees")
    for name, res in (others or {}).items():
        if res is None or not res.success or res is candidate:
            continue
        agree, d2 = transforms_agree(T, cov, res.T, res.cov, config.transform_gate_probability)
        if agree:
            continue
        credible, why = rival_evidence(name, res, map_self, map_other, previous, config)
        if not sc.verified:
            if credible:
                return Verdict(False, f"refused: disagrees with the {name} transform (D^2 "
                                      f"{d2:.1f}) and too few shared landmarks to decide; this "
                                      f"one: support {sc.reason}; {name}: {why}", sc)
            notes.append(f"disagrees with the {name} transform (D^2 {d2:.1f}), which its own "
                         f"evidence does not hold up ({why})")
            continue
        rival = support_check(map_self, map_other, np.asarray(res.T), pairs, config)
        if rival.n_inliers > sc.n_inliers:
            return Verdict(False, f"refused: disagrees with the {name} transform (D^2 {d2:.1f}), "
                                  f"which has more support ({rival.reason}; this one: "
                                  f"{sc.reason}; {name}: {why})", sc)
        notes.append(f"disagrees with the {name} transform (D^2 {d2:.1f}); the landmarks "
                     f"support this one ({name}: {rival.reason})")
    if previous is not None:
        T0, cov0 = previous
        agree, d2 = transforms_agree(T, cov, T0, cov0, config.transform_gate_probability)
        if agree:
            notes.append("consistent with the earlier transform")
        else:
            old = support_check(map_self, map_other, np.asarray(T0), pairs, config)
            better = sc.verified and (not old.passed or (
                sc.n_inliers >= old.n_inliers and sc.mean_nis < old.mean_nis))
            if not better:
                return Verdict(False, f"refused: inconsistent with the earlier transform "
                                      f"(D^2 {d2:.1f}); earlier: {old.reason}", sc)
            notes.append(f"replaces the earlier transform (D^2 {d2:.1f}; earlier: {old.reason})")
    return Verdict(True, "accepted: " + "; ".join(notes), sc)
