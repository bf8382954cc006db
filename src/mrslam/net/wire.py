"""The team's wire format as an in-process transport for the simulated mission.

:class:`WireRoundTrip` sends each follower message through what the networked team sends
(encode, authenticate, validate, decode: :mod:`mrslam.net.schema`) and hands the leader what came
out. The round trip is exact, so a mission's results do not change; what it checks is that every
message a mission produces passes the schema the network enforces.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field

from mrslam.net.schema import MapMessage, decode, encode
from mrslam.team.rendezvous import FollowerMessage


@dataclass
class WireRoundTrip:
    """A :data:`mrslam.team.mission.Transport` through the wire format, under a fresh key."""

    key: bytes = field(default_factory=lambda: secrets.token_bytes(32))

    def __call__(self, msg: FollowerMessage, step: int) -> FollowerMessage:
        wire = MapMessage(msg.robot_id, 4 * step + 1, msg.time_s, msg.rendezvous, msg.map,
                          msg.pose, msg.pose_cov, msg.z_other_self)
        got = decode(encode(wire, self.key), self.key)
        assert isinstance(got, MapMessage)
        return FollowerMessage(robot_id=got.sender, time_s=got.time_s, map=got.map,
                               pose=got.pose, pose_cov=got.pose_cov,
                               z_other_self=got.z_other_self, rendezvous=got.rendezvous)


__all__ = ["WireRoundTrip"]
