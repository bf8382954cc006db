"""The leader/follower mission: rendezvous, messages, alignment and the global map."""

from mrslam.team.mission import (
    FollowerMessage,
    MissionResult,
    RendezvousRecord,
    merge_config,
    rendezvous_events,
    run_mission,
    selection_config,
)

__all__ = [
    "FollowerMessage",
    "MissionResult",
    "RendezvousRecord",
    "merge_config",
    "rendezvous_events",
    "run_mission",
    "selection_config",
]
