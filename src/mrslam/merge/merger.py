"""Stateful merging that never counts a follower's evidence twice.

The global map is always recomputed from the leader's latest map and each follower's LATEST map
under its LATEST transform (:func:`mrslam.merge.merge_maps`), so a repeated rendezvous replaces the
follower's previous contribution instead of adding to it: merging the same follower map twice
gives exactly the global map of merging it once. Updates are validated and computed before they
are committed, so a rejected update leaves the merger exactly as it was.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from types import MappingProxyType

from numpy.typing import ArrayLike

from mrslam.align._checks import check_map
from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap
from mrslam.merge.global_map import FollowerEntry, GlobalMap, MergeConfig, merge_maps

logger = logging.getLogger(__name__)


class MapMerger:
    """The leader's map plus, per follower robot, its latest map and transform.

    Args:
        leader: the leader's map (its ``robot_id`` is the leader's id).
        config: merging settings (default :class:`MergeConfig()`).
    """

    def __init__(self, leader: LandmarkMap, config: MergeConfig | None = None) -> None:
        check_map(leader, "leader")
        if config is None:
            config = MergeConfig()
        if not isinstance(config, MergeConfig):
            raise InputError(f"config: expected MergeConfig, got {type(config).__name__}")
        self._config = config
        self._leader = leader
        self._followers: dict[int, FollowerEntry] = {}
        self._global = merge_maps(leader, {}, config)

    @property
    def leader_id(self) -> int:
        return self._leader.robot_id

    @property
    def leader_map(self) -> LandmarkMap:
        return self._leader

    @property
    def config(self) -> MergeConfig:
        return self._config

    @property
    def followers(self) -> Mapping[int, FollowerEntry]:
        """Read-only view ``robot_id -> FollowerEntry``."""
        return MappingProxyType(self._followers)

    @property
    def global_map(self) -> GlobalMap:
        """The current global map."""
        return self._global

    def _commit(self, leader: LandmarkMap, followers: dict[int, FollowerEntry]) -> GlobalMap:
        gm = merge_maps(leader, followers, self._config)  # raises before any state changes
        self._leader, self._followers, self._global = leader, followers, gm
        return gm

    def update_follower(
        self,
        follower: LandmarkMap,
        T_leader_follower: ArrayLike,
        cov_T: ArrayLike | None = None,
    ) -> GlobalMap:
        """Set robot ``follower.robot_id``'s latest map and transform; returns the new global map.

        Raises:
            InputError: invalid map/transform/covariance, or the follower is the leader.
        """
        check_map(follower, "follower")
        rid = follower.robot_id
        if rid == self.leader_id:
            raise InputError(f"follower: robot {rid} is the leader")
        entry = FollowerEntry(follower, T_leader_follower, cov_T)  # type: ignore[arg-type]
        followers = dict(self._followers)
        followers[rid] = entry
        gm = self._commit(self._leader, followers)
        logger.info("global map: follower %d updated (%d landmarks)", rid, len(gm))
        return gm

    def update_leader(self, leader: LandmarkMap) -> GlobalMap:
        """Replace the leader's map (same robot id); returns the new global map."""
        check_map(leader, "leader")
        if leader.robot_id != self.leader_id:
            raise InputError(
                f"leader: robot_id {leader.robot_id} differs from the leader's {self.leader_id}"
            )
        return self._commit(leader, dict(self._followers))

    def remove_follower(self, robot_id: int) -> GlobalMap:
        """Drop a follower's contribution; returns the new global map."""
        if robot_id not in self._followers:
            raise InputError(f"robot_id: no follower {robot_id} in the merger")
        followers = {k: v for k, v in self._followers.items() if k != robot_id}
        return self._commit(self._leader, followers)
