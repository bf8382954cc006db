"""The leader's side of the mission, shared by every source (simulator, dataset, network).

Whenever a follower's map arrives (at an encounter, with the robots' poses and mutual
measurements, or periodically without them) the leader

1. gates the robot-robot measurement, if any, against the current estimates
   (:func:`mrslam.align.verify.gate_robot_measurement`): a rejected one is not used;
2. aligns the follower's map with the Fig. 3 selector (:func:`mrslam.align.align_maps`) and
   computes the other methods as alternatives; below the overlap threshold ``low_overlap``
   (``team.low_overlap``, beyond the paper) may test the inter-robot transform against a
   RANSAC hypothesis the landmarks verify and replace or fuse it
   (:meth:`Leader.low_overlap_choice`);
3. checks the chosen transform before merging it (:func:`mrslam.align.verify.verify_transform`):
   support residuals, agreement with the other method, consistency with the pair's earlier
   transform; a refused transform is recorded with its reason;
4. rebuilds the global map from its own latest map and every follower's latest map under its
   accepted transform (:class:`mrslam.merge.MapMerger`), so a later, better transform replaces
   an earlier one and nothing is counted twice. Every merge is re-earned
   (:meth:`Leader._contribution`): a map whose transform is refused goes in only if it
   verifiably supports the accepted transform; one that contradicts it takes the follower out
   of the global map (:attr:`Leader.out`) until a transform is accepted again; otherwise the
   follower's last map that earned its transform stays. Same-id landmarks that disagree beyond
   their covariances are outliers, recorded and not fused (:class:`mrslam.merge.Outlier`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mrslam.align import (
    AlignmentResult,
    RansacConfig,
    Rendezvous,
    SelectionConfig,
    align_maps,
    fuse_alignments,
    ransac_align,
    ransac_reliability,
    rendezvous_transform,
)
from mrslam.align.fusion import check_consistency
from mrslam.align.refine import common_mode_covariance
from mrslam.align.verify import (
    Verdict,
    VerifyConfig,
    evidence_check,
    gate_robot_measurement,
    shared_by_id,
    support_check,
    verify_transform,
)
from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import as_matrix, transform_error
from mrslam.limits import map_violation
from mrslam.maps import LandmarkMap
from mrslam.merge import GlobalMap, MapMerger, MergeConfig

log = logging.getLogger(__name__)



def matrix(T: FloatArray) -> list[list[float]]:
    """The transform as the homogeneous 3x3 matrix the paper prints (eq. 1)."""
    return [[float(v) for v in row] for row in as_matrix(T)]


def alternative(res: AlignmentResult | None, T_true: FloatArray | None) -> dict[str, object]:
    """One method's outcome for the record (its error when the truth is known)."""
    if res is None:
        return {"success": False, "reason": "not available"}
    out: dict[str, object] = {"success": bool(res.success), "reason": res.reason}
    if res.success:
        out["T"] = np.asarray(res.T).tolist()
        if T_true is not None:
            out["error_abs"] = transform_error(res.T, T_true).tolist()
    return out


@dataclass(frozen=True, eq=False)
class Arrival:
    """What the leader did with one follower map.

    Attributes:
        follower_id: the follower.
        decision, method, overlap, reason: the selector's choice and account.
        result: the chosen alignment (``result.success``: a transform was found).
        methods: every method's result by name (data association, inter-robot, fused, extras).
        verdict: the check of ``result`` (``verdict.accepted``: merged).
        robot_gate: the robot-robot measurement gate's account ("" without a measurement).
        global_map: the global map after this arrival.
        T, cov: the follower's transform now in use (the accepted one; NaN if none yet).
        merge_cov: the covariance ``result`` is (or would be) merged with
            (:meth:`Leader.merge_covariance`; ``result.cov`` unless ``transform_covariance`` is
            ``"leader_frame"``).
        contribution: what this map did to the global map (:meth:`Leader._contribution`).
        merged: this map is now the follower's contribution to the global map.
    """

    follower_id: int
    decision: str
    method: str
    overlap: int
    reason: str
    result: AlignmentResult
    methods: dict[str, AlignmentResult | None]
    verdict: Verdict
    robot_gate: str
    global_map: GlobalMap
    T: FloatArray
    cov: FloatArray
    merge_cov: FloatArray
    contribution: str = ""
    merged: bool = False

    @property
    def success(self) -> bool:
        return bool(self.result.success)

    @property
    def accepted(self) -> bool:
        return bool(self.verdict.accepted)


@dataclass(eq=False)
class Leader:
    """The leader's merging state.

    Args:
        selection: Fig. 3 selector settings.
        merge: merging settings (``match_ids`` with known association).
        verify: the transform checks.
        known_ids: landmark ids are true ids (shared landmarks are same-id pairs; else RANSAC's
            supports are checked).
        strategy: ``team.strategy``; ``"data_association"`` or ``"inter_robot"`` force one method.
        low_overlap: ``team.low_overlap``: what the paper's selector does when it picks the
            inter-robot observation (overlap below ``thr``) and RANSAC found a hypothesis anyway
            (:meth:`low_overlap_choice`): ``"inter_robot"`` (the paper: use the observation),
            ``"check"``, ``"fuse"`` or ``"data_association"``.
        transform_covariance: ``team.transform_covariance``: the covariance an accepted
            landmark-fitted transform is merged (and remembered) with: ``"relative"`` the fit's
            own, ``"leader_frame"`` plus the leader map's common error at the shared landmarks
            (:meth:`merge_covariance`).
        extra_ransac: further RANSAC settings recorded as alternatives, by name.
    """

    selection: SelectionConfig
    merge: MergeConfig
    verify: VerifyConfig = field(default_factory=VerifyConfig)
    known_ids: bool = False
    strategy: str = "paper"
    low_overlap: str = "inter_robot"
    transform_covariance: str = "relative"
    extra_ransac: dict[str, RansacConfig] = field(default_factory=dict)
    merger: MapMerger | None = None
    accepted: dict[int, tuple[FloatArray, FloatArray]] = field(default_factory=dict)
    #: followers taken out of the global map because their newer maps contradict their
    #: accepted transform, with the reason (until a transform is accepted again)
    out: dict[int, str] = field(default_factory=dict)

    def previous(self, follower_id: int) -> tuple[FloatArray, FloatArray] | None:
        """The follower's accepted ``(T, cov)``: from this leader, or from a merger it was given
        (restored state) that holds the follower."""
        if follower_id in self.accepted:
            return self.accepted[follower_id]
        if self.merger is not None and follower_id in self.merger.followers:
            e = self.merger.followers[follower_id]
            cov = np.full((3, 3), np.nan) if e.cov_T is None else e.cov_T
            return np.asarray(e.T_leader_follower, dtype=float), np.asarray(cov, dtype=float)
        return None

    def _pairs(self, leader_map: LandmarkMap, follower_map: LandmarkMap,
               res: AlignmentResult) -> NDArray[np.int64]:
        if self.known_ids:
            return shared_by_id(leader_map, follower_map)
        return np.asarray(res.supports, dtype=np.int64).reshape(-1, 2)

    def merge_covariance(self, leader_map: LandmarkMap, follower_map: LandmarkMap,
                         res: AlignmentResult, heading_var: float = 0.0) -> FloatArray:
        """The covariance ``res`` is merged with (``transform_covariance``).

        A transform fitted to shared landmarks (data association, fused) has the covariance of
        the fit, which shrinks with the number of landmarks; in the leader's true frame the
        follower's landmarks also inherit the leader map's own error at those landmarks, common
        to all of them. ``"leader_frame"`` adds it
        (:func:`mrslam.align.refine.common_mode_covariance`: the mean covariance of the leader's
        shared landmarks, and ``heading_var``, the leader's own heading variance at the
        encounter when there is one, whether or not its robot-robot measurement was usable),
        so the merged landmarks' covariances stay honest in the leader's frame instead of
        claiming the fit's precision. The inter-robot transform's covariance already includes
        the leader's pose covariance and is kept.
        """
        cov = np.asarray(res.cov, dtype=float)
        if self.transform_covariance == "relative" or res.method == "inter_robot":
            return cov
        pairs = self._pairs(leader_map, follower_map, res)
        if pairs.shape[0] == 0 or not np.all(np.isfinite(cov)):
            return cov
        i = pairs[:, 0]
        return common_mode_covariance(res.T, cov, leader_map.means[i], leader_map.covs[i],
                                      heading_var)

    def low_overlap_choice(self, leader_map: LandmarkMap, follower_map: LandmarkMap,
                           inter: AlignmentResult, ransac: AlignmentResult,
                           fused: AlignmentResult | None, overlap: int
                           ) -> tuple[AlignmentResult, str]:
        """The transform to use when Fig. 3 picked the inter-robot observation ``inter`` and
        RANSAC found ``ransac`` below the overlap threshold, and why (``low_overlap``).

        One robot-robot measurement fixes the follower's heading to about the bearing noise
        (1 deg twice), so its translation error grows with the follower's distance from its own
        origin (metres at 200 m), while a handful of shared landmarks can fix it better. RANSAC's
        hypothesis counts as *verified* when it passes the reliability rule
        (:func:`mrslam.align.ransac_reliability`: supports, share of the overlap, RMS residual,
        ambiguity; with known ids the ambiguity test is left to the same-id landmarks) and the
        shared landmarks support it (:func:`mrslam.align.verify.support_check`).
        Then, by ``low_overlap``:

        - ``"check"``: the inter-robot transform is refused when it disagrees with the verified
          hypothesis (chi-square(3) test of :func:`mrslam.align.check_consistency`), and RANSAC's
          used instead; kept when they agree;
        - ``"fuse"``: as ``"check"``, and when they agree the fused estimate of both
          (:func:`mrslam.align.fuse_alignments`) is used;
        - ``"data_association"``: the verified hypothesis is used whether or not they agree (the
          reason gives the test).

        An unverified hypothesis leaves the inter-robot transform in place (the reason says why).
        """
        rule = self.selection.consistency
        if self.known_ids:
            # the ids resolve the association: ambiguity (a repetitive map) is the question the
            # same-id support check below answers directly
            rule = rule.model_copy(update={"max_ambiguity": 1.0})  # ambiguity <= 1: never ambiguous
        reliable, why = ransac_reliability(ransac, overlap, rule)
        if not reliable:
            return inter, f"kept the inter-robot transform: {why}"
        sc = support_check(leader_map, follower_map, ransac.T,
                           self._pairs(leader_map, follower_map, ransac), self.verify)
        if not (sc.verified and sc.passed):
            return inter, f"kept the inter-robot transform: RANSAC unverified ({sc.reason})"
        cons = check_consistency(ransac, inter, overlap, self.selection.consistency)
        rel = "<=" if cons.consistent else ">"
        test = f"D^2 {cons.mahalanobis2:.1f} {rel} {cons.threshold:.1f}"
        verified = f"RANSAC verified ({ransac.score} supports; {sc.reason})"
        if not cons.consistent:
            return ransac, (f"inter-robot transform refused: it disagrees with {verified} "
                            f"({test}); map alignment using data association")
        if self.low_overlap == "check":
            return inter, f"inter-robot transform agrees with {verified} ({test}); kept"
        if self.low_overlap == "fuse" and fused is not None and fused.success:
            return fused, f"inter-robot transform agrees with {verified} ({test}); fused both"
        return ransac, (f"{verified}, used instead of the inter-robot transform ({test}; "
                        "team.low_overlap)")

    def receive(self, leader_map: LandmarkMap, follower_map: LandmarkMap,
                rv: Rendezvous | None = None, merge: bool = True) -> Arrival:
        """Process one follower map (with the encounter's measurements ``rv``, if any).

        ``merge=False`` aligns and records but leaves the follower's contribution as it was
        (a message older than the one already merged).
        """
        f = follower_map.robot_id
        for name, m in (("leader", leader_map), (f"robot {f}'s", follower_map)):
            why = map_violation(m)
            if why is not None:
                raise InputError(f"{name} map: {why}")
        prev = self.previous(f)
        gate = ""
        # the leader's own heading variance at the encounter (kept if the measurement is not)
        heading_var = 0.0 if rv is None else float(rv.pose_self_cov[2, 2])
        if rv is not None:
            ok, gate = gate_robot_measurement(
                rv, None if prev is None else prev[0], None if prev is None else prev[1],
                self.verify.robot_gate_probability)
            if not ok:
                log.warning("robot %d -> %d: %s", f, leader_map.robot_id, gate)
                rv = None
        inter = None if rv is None else rendezvous_transform(rv)
        methods: dict[str, AlignmentResult | None] = {"inter_robot": inter}
        if len(leader_map) == 0 or len(follower_map) == 0:
            res = inter if inter is not None else AlignmentResult.failure(
                "inter_robot", "an empty map and no usable robot-robot measurement")
            decision, method, overlap = "inter_robot", "inter_robot", 0
            reason = "an empty map: map alignment using inter-robot observations"
        else:
            sel = align_maps(leader_map, follower_map, rv, self.selection)
            res, decision, method, overlap, reason = (sel.result, sel.decision, str(sel.method),
                                                      sel.overlap, sel.reason)
            # (the selection's own RANSAC run when it made one: seeded, the same result)
            ransac = (sel.ransac if sel.ransac is not None
                      else ransac_align(leader_map, follower_map, self.selection.ransac))
            methods["data_association"] = ransac
            methods["fused"] = (None if inter is None else fuse_alignments(
                leader_map, follower_map, inter, ransac if ransac.success else None,
                self.selection.fusion))
            for name, rc in self.extra_ransac.items():
                methods[name] = ransac_align(leader_map, follower_map, rc)
            if (self.strategy == "paper" and self.low_overlap != "inter_robot"
                    and method == "inter_robot" and decision == "inter_robot"
                    and inter is not None and ransac.success):
                res, why = self.low_overlap_choice(leader_map, follower_map, inter, ransac,
                                                   methods["fused"], overlap)
                method = str(res.method)
                reason = f"{reason}; {why}"
            if self.strategy in ("data_association", "inter_robot"):
                first, second = ((ransac, inter) if self.strategy == "data_association"
                                 else (inter, ransac))
                if first is not None and first.success:
                    res = first
                elif second is not None:
                    res = second
                method = str(res.method)
                reason = (f"overlap {overlap}: {self.strategy.replace('_', ' ')} only "
                          "(team.strategy)" + ("" if first is not None and first.success else
                                               f"; it failed, used {res.method}"))
        if gate and rv is None:
            reason = f"{gate}; {reason}"
        others = {k: v for k, v in methods.items() if k in ("data_association", "inter_robot")}
        verdict = verify_transform(leader_map, follower_map, res,
                                   self._pairs(leader_map, follower_map, res), others, prev,
                                   self.verify, overlap=overlap)
        if self.merger is None:
            self.merger = MapMerger(leader_map, self.merge)
        gm = self.merger.update_leader(leader_map)
        merge_cov = (self.merge_covariance(leader_map, follower_map, res, heading_var)
                     if res.success else np.asarray(res.cov, dtype=float))
        status, merged = "older map: not merged", False
        if merge:
            gm, status, merged = self._contribution(leader_map, follower_map, res, verdict,
                                                    merge_cov, methods.get("data_association"),
                                                    overlap)
        T, cov = self.previous(f) or (np.full(3, np.nan), np.full((3, 3), np.nan))
        (log.info if verdict.accepted and "outliers" not in status else log.warning)(
            "robot %d -> %d: overlap %d, %s; %s; %s", f, leader_map.robot_id, overlap, reason,
            verdict.reason, status)
        return Arrival(follower_id=f, decision=decision, method=method, overlap=int(overlap),
                       reason=reason, result=res, methods=methods, verdict=verdict,
                       robot_gate=gate, global_map=gm, T=T, cov=cov, merge_cov=merge_cov,
                       contribution=status, merged=merged)

    def _contribution(self, leader_map: LandmarkMap, follower_map: LandmarkMap,
                      res: AlignmentResult, verdict: Verdict, merge_cov: FloatArray,
                      ransac: AlignmentResult | None, overlap: int | None = None
                      ) -> tuple[GlobalMap, str, bool]:
        """What the follower's newest map does to the global map (issue "Every merge
        re-earned"): the global map, the account of it, and whether the map went in.

        - its transform accepted: the map goes in under it;
        - refused, and the map verifiably supports the follower's accepted transform (at least
          ``min_shared`` shared landmarks, enough of them agreeing under it: same-id landmarks
          with known ids, else RANSAC's supports): the map goes in under that transform (not
          for a follower taken out: only an accepted transform brings it back);
        - refused, and the map verifiably contradicts the accepted transform: the follower
          leaves the global map (recorded in :attr:`out`) until a transform is accepted again
          (only on RANSAC's own hypothesis when it has the evidence to count,
          :func:`~mrslam.align.verify.evidence_check`: a chance alignment of maps with no
          landmark in common contradicts nothing);
        - refused otherwise (too little shared to tell): the map is not merged; the follower's
          last map that earned its transform stays.

        A refused map is never merged under a transform it does not support.
        """
        assert self.merger is not None
        f = follower_map.robot_id
        if verdict.accepted:
            cov = merge_cov if np.all(np.isfinite(merge_cov)) else None
            gm = self.merger.update_follower(follower_map, res.T, cov)  # raises before changes
            self.accepted[f] = (np.asarray(res.T, dtype=float), merge_cov)
            self.out.pop(f, None)
            return gm, "merged" + _outliers(gm, f), True
        now = self.previous(f)
        if now is None:
            return (self.merger.global_map, "not in the global map (no accepted transform yet)",
                    False)
        T0, cov0 = now
        weak = ""
        if self.known_ids:
            pairs = shared_by_id(leader_map, follower_map)
            own = True
        else:
            pairs = (np.zeros((0, 2), np.int64) if ransac is None or not ransac.success
                     else np.asarray(ransac.supports, dtype=np.int64).reshape(-1, 2))
            weak = "" if ransac is None else evidence_check(ransac, overlap, self.verify)
            own = ransac is not None and ransac.success and not weak and support_check(
                leader_map, follower_map, np.asarray(ransac.T), pairs, self.verify).passed
        sc = support_check(leader_map, follower_map, T0, pairs, self.verify)
        if sc.verified and sc.passed and f not in self.out:
            cov = cov0 if np.all(np.isfinite(cov0)) else None
            gm = self.merger.update_follower(follower_map, T0, cov)
            return (gm, f"the map supports the accepted transform ({sc.reason}): merged under "
                        "it" + _outliers(gm, f), True)
        if sc.verified and not sc.passed and own:
            why = f"the map contradicts the accepted transform ({sc.reason})"
            self.out[f] = why
            self.accepted.setdefault(f, (T0, cov0))  # still the pair's earlier transform
            gm = (self.merger.remove_follower(f) if f in self.merger.followers
                  else self.merger.global_map)
            return gm, f"robot {f} taken out of the global map: {why}", False
        if f in self.out:
            return (self.merger.global_map,
                    f"not merged; robot {f} stays out of the global map ({self.out[f]})", False)
        why = (f"RANSAC's hypothesis has {weak}, so its supports cannot check it against the "
               f"accepted transform: {sc.reason}" if weak else
               f"too little shared to check it against the accepted transform: {sc.reason}")
        return (self.merger.global_map,
                f"not merged ({why}); the last map that earned it stays", False)

    def finish(self, leader_map: LandmarkMap) -> GlobalMap:
        """The final global map: the leader's final map with every accepted contribution."""
        if self.merger is None:
            self.merger = MapMerger(leader_map, self.merge)
        return self.merger.update_leader(leader_map)


def _outliers(gm: GlobalMap, robot_id: int) -> str:
    """The account of ``robot_id``'s landmarks the same-id gate kept out of ``gm``."""
    mine = [o for o in gm.outliers if o.robot_id == robot_id]
    if not mine:
        return ""
    worst = max(mine, key=lambda o: o.distance_m)
    return (f"; {len(mine)} of its landmarks disagree with the global map beyond their "
            f"covariances (outliers, not fused; worst: landmark {worst.local_id}, "
            f"{worst.distance_m:.2f} m)")


__all__ = ["Arrival", "Leader", "alternative", "matrix"]
