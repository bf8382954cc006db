"""A follower's map at the leader, whatever the source: the two sides of a rendezvous, the one
record of what the leader did with it, and :class:`MissionLeader`, the leader's side of a
mission (its :class:`~mrslam.team.leader.Leader`, every arrival's record, the accepted
transforms and which of each follower's maps is in the global map).

Every road hands a follower's map over the same way: the leader's :class:`LeaderSnapshot` (its
map, its pose and its measurement of the follower when they met, taken then) and the follower's
:class:`FollowerMessage` (its map, its pose and its measurement of the leader), in process or
over the network; :meth:`MissionLeader.receive` aligns, checks, merges and records it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mrslam.align import overlap_true
from mrslam.arrays import FloatArray
from mrslam.geometry import transform_error
from mrslam.maps import LandmarkMap
from mrslam.merge import GlobalMap, equal_weight_intersection
from mrslam.scoring.truth import SourceTruth
from mrslam.team.engine import ArrivalRecord, Encounter, mutual_rendezvous, outcome_dict
from mrslam.team.leader import Arrival, Leader, alternative, matrix

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class FollowerMessage:
    """What a follower sends the leader with its map (section III.B).

    Attributes:
        robot_id: the follower.
        time_s: when it was sent [s].
        map: the follower's map in its own frame (means, covariances, signatures, ids).
        pose: ``(3,)`` the follower's pose estimate in its own frame (at its measurement of the
            leader, at an encounter).
        pose_cov: ``(3, 3)`` its covariance.
        z_other_self: ``(2,)`` the follower's (range [m], bearing [rad]) of the leader; None for
            a map sent on a timer (no encounter).
        rendezvous: the follower's own count of the maps it sent the leader (0, 1, ...).
    """

    robot_id: int
    time_s: float
    map: LandmarkMap
    pose: FloatArray
    pose_cov: FloatArray
    z_other_self: FloatArray | None
    rendezvous: int = 0


#: carries a follower's message to the leader: ``transport(message, step) -> message received``
Transport = Callable[[FollowerMessage, int], FollowerMessage]


@dataclass(frozen=True, eq=False)
class LeaderSnapshot:
    """The leader's side of a map arrival, taken when it happens: its map, pose and (at an
    encounter) its own measurement of the follower. A follower message is aligned against the
    snapshot of its rendezvous whenever it arrives, so a late message gives the transform a
    prompt one would.

    Attributes:
        step: the control step of a fixed-rate source (None for a variable-rate one).
        encounter: the encounter (None: a map sent on a timer).
        z_self_other: ``(2,)`` the leader's (range [m], bearing [rad]) of the follower (None
            without an encounter).
    """

    follower_id: int
    rendezvous: int
    step: int | None
    time_s: float
    leader_map: LandmarkMap
    pose: FloatArray
    pose_cov: FloatArray
    z_self_other: FloatArray | None
    encounter: Encounter | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class RendezvousRecord(ArrivalRecord):
    """One follower map as the leader processed it (the fields of
    :class:`~mrslam.team.engine.ArrivalRecord`, and these), with the transform's error where
    the source knows the truth.

    ``T`` and ``cov`` are the transform this arrival produced and the covariance it is merged
    with (the fit's own, or with the leader map's common error under
    ``team.transform_covariance = "leader_frame"``).

    Attributes:
        leader_id: the leader.
        step: the control step of a fixed-rate source (None for a variable-rate one).
        encounter: the encounter (None: a map sent on a timer).
        T_true: the transform from the true start poses (None without them).
        message: what the follower sent; leader_map: the leader's map it was aligned with.
        t_start_s: the source's time origin [s] (the record's times are from it).
    """

    leader_id: int
    step: int | None
    encounter: Encounter | None
    T_true: FloatArray | None
    message: FollowerMessage
    leader_map: LandmarkMap
    t_start_s: float = 0.0

    @property
    def kind(self) -> str:
        return "periodic" if self.encounter is None else "encounter"

    @property
    def leader_map_size(self) -> int:
        return len(self.leader_map)

    @property
    def follower_map_size(self) -> int:
        return len(self.message.map)

    @property
    def T_matrix(self) -> list[list[float]]:
        """The transform as the homogeneous 3x3 matrix the paper prints (eq. 1)."""
        return matrix(self.T)

    @property
    def error(self) -> FloatArray | None:
        """``(|dx|, |dy|, |dtheta|)`` of the transform found (None without truth or
        transform)."""
        if self.T_true is None or not self.success:
            return None
        return transform_error(self.T, self.T_true)

    def to_dict(self) -> dict[str, object]:
        """The record in ``rendezvous.json`` (times from the source's start)."""
        out: dict[str, object] = {"index": self.index, "kind": self.kind,
                                  "time_s": self.time_s - self.t_start_s}
        if self.step is not None:
            out["step"] = self.step
        out.update({"leader_id": self.leader_id, "follower_id": self.follower_id})
        e, z_fl = self.encounter, self.message.z_other_self
        if e is not None:
            out.update({
                "t_leader_measurement_s": e.t_leader_s - self.t_start_s,
                "t_follower_measurement_s": e.t_follower_s - self.t_start_s,
                "z_leader_follower": list(e.z_leader_follower),
                "z_follower_leader": None if z_fl is None else [float(z) for z in z_fl],
            })
        out["robot_gate"] = self.robot_gate
        out.update(outcome_dict(self))
        return out


@dataclass(eq=False)
class MissionLeader:
    """The leader's side of a mission: its :class:`~mrslam.team.leader.Leader` (selector,
    checks, merger) and what it has done.

    Attributes:
        leader: the leader (its merger holds the global map).
        sigma_range_m, sigma_bearing_rad: the robot-robot sensor's noise.
        truth: what the source knows, for the records' evaluation only (the transform's true
            value, the true overlap); no decision uses it.
        records: every arrival, in order.
        transforms: each follower's accepted ``T_leader_follower`` of its newest map.
        entry_rendezvous: follower id -> the rendezvous of its map in the global map.
        horizons: follower id -> its smoother's keyframe when that map was handed off (what a
            joint global map may use of its graph; filled where the leader knows it).
    """

    leader: Leader
    leader_id: int
    sigma_range_m: float
    sigma_bearing_rad: float
    truth: SourceTruth | None = None
    records: list[RendezvousRecord] = field(default_factory=list)
    transforms: dict[int, FloatArray] = field(default_factory=dict)
    entry_rendezvous: dict[int, int] = field(default_factory=dict)
    horizons: dict[int, int] = field(default_factory=dict)

    def arrivals_of(self, follower_id: int) -> int:
        """How many of this follower's maps the leader has processed (its next map's
        rendezvous number)."""
        return sum(1 for rv in self.records if rv.follower_id == follower_id)

    def receive(self, snap: LeaderSnapshot, msg: FollowerMessage,
                keyframe: int | None = None) -> RendezvousRecord:
        """Align a follower's message against the leader's snapshot of its rendezvous, check,
        merge and record it (:meth:`mrslam.team.leader.Leader.receive`). ``keyframe``: the
        follower's smoother keyframe its map was handed off at, when known.

        Per follower the global map keeps the map of its latest rendezvous (by the follower's
        counter), so a reordered, older message is aligned and recorded but cannot replace
        newer evidence.
        """
        f = msg.robot_id
        rv = None
        if snap.z_self_other is not None and msg.z_other_self is not None:
            rv = mutual_rendezvous(snap.pose, snap.pose_cov, snap.z_self_other, msg.pose,
                                   msg.pose_cov, msg.z_other_self, self.sigma_range_m,
                                   self.sigma_bearing_rad)
        newest = self.entry_rendezvous.get(f, -1)
        fresh = msg.rendezvous >= newest
        arr = self.leader.receive(snap.leader_map, msg.map, rv, merge=fresh)
        if arr.accepted and fresh:
            self.transforms[f] = np.asarray(arr.result.T, dtype=float)
        if arr.merged:
            self.entry_rendezvous[f] = msg.rendezvous  # the map in the global map
            if keyframe is not None:
                self.horizons[f] = int(keyframe)  # the graph behind the merged map
        truth = self.truth
        T_true = None if truth is None else truth.T_true(self.leader_id, f)
        ids_l, ids_f = snap.leader_map.ids, msg.map.ids
        if truth is not None:
            ids_l, ids_f = truth.true_ids(self.leader_id, ids_l), truth.true_ids(f, ids_f)
            ids_l, ids_f = ids_l[ids_l >= 0], ids_f[ids_f >= 0]  # -1: an unlabelled measurement
        rec = RendezvousRecord(
            **arrival_fields(arr, len(self.records), snap.time_s, T_true,
                             overlap_true(ids_l, ids_f)),
            leader_id=self.leader_id, step=snap.step, encounter=snap.encounter, T_true=T_true,
            message=msg, leader_map=snap.leader_map,
            t_start_s=0.0 if truth is None else truth.start_s)
        self.records.append(rec)
        return rec

    def finish(self, leader_map: LandmarkMap, fusion: str = "kalman",
               joint: Callable[[Mapping[int, FloatArray], Mapping[int, int]], GlobalMap]
               | None = None) -> GlobalMap:
        """The final global map: the leader's final map with every follower's accepted
        contribution, fused as ``fusion`` (``team.global_map``) says: by the merger
        (``kalman``), as its equal-weight intersection, or (``joint``) by ``joint(transforms,
        horizons)`` over the followers the merger holds."""
        gm = self.leader.finish(leader_map)
        if fusion == "intersection":
            return equal_weight_intersection(gm)
        if fusion == "joint":
            assert joint is not None
            return joint({r: T for r, T in self.transforms.items() if r in gm.robots},
                         self.horizons)
        return gm


class LeaderAccount:
    """What a mission's result or share tells of its leader's side (``desk``, a
    :class:`MissionLeader`): every arrival's record, the accepted transforms, the leader."""

    desk: MissionLeader

    @property
    def rendezvous(self) -> list[RendezvousRecord]:
        """Every map arrival the leader processed, in order."""
        return self.desk.records

    @property
    def transforms(self) -> dict[int, FloatArray]:
        """Each merged follower's accepted ``T_leader_follower``."""
        return self.desk.transforms

    @property
    def leader(self) -> Leader:
        return self.desk.leader


def arrival_fields(arr: Arrival, index: int, time_s: float, T_true: FloatArray | None,
                   overlap_true: int) -> dict[str, Any]:
    """The fields of an :class:`~mrslam.team.engine.ArrivalRecord` for what the leader did
    with one follower map."""
    res = arr.result
    log.info("map %d at %.1f s, robot %d: overlap %d, %s; %s", index + 1, time_s,
             arr.follower_id, arr.overlap, arr.reason, arr.verdict.reason)
    return {
        "index": index, "time_s": time_s, "follower_id": arr.follower_id,
        "overlap": arr.overlap, "overlap_true": overlap_true, "decision": arr.decision,
        "method": arr.method, "reason": arr.reason, "success": bool(res.success),
        "T": np.asarray(res.T, dtype=float) if res.success else np.full(3, np.nan),
        "cov": (np.asarray(arr.merge_cov, dtype=float) if res.success
                else np.full((3, 3), np.nan)),
        "alternatives": {k: alternative(v, T_true) for k, v in arr.methods.items()
                         if v is not None or k == "inter_robot"},
        "global_map": arr.global_map, "accepted": arr.accepted, "check": arr.verdict.reason,
        "robot_gate": arr.robot_gate,
    }


__all__ = ["FollowerMessage", "LeaderAccount", "LeaderSnapshot", "MissionLeader",
           "RendezvousRecord", "Transport", "arrival_fields"]
