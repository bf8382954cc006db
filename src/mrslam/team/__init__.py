"""The leader/follower mission: the event stream, the mission engine every source runs through,
rendezvous, messages, alignment and the global map."""

from mrslam.events import EventLog
from mrslam.sim.events import simulation_events
from mrslam.team.engine import run_engine
from mrslam.team.intake import mission_log
from mrslam.team.mission import (
    FollowerMessage,
    LeaderSnapshot,
    MissionResult,
    RendezvousRecord,
    follower_message,
    leader_snapshot,
    merge_config,
    mission_source,
    process_rendezvous,
    rendezvous_events,
    run_mission,
    selection_config,
)
from mrslam.team.result import MissionRun, RobotTrack

__all__ = [
    "EventLog",
    "FollowerMessage",
    "LeaderSnapshot",
    "MissionResult",
    "MissionRun",
    "RendezvousRecord",
    "RobotTrack",
    "follower_message",
    "leader_snapshot",
    "merge_config",
    "mission_log",
    "mission_source",
    "process_rendezvous",
    "rendezvous_events",
    "run_engine",
    "run_mission",
    "selection_config",
    "simulation_events",
]
