"""The leader/follower mission: the event stream, the mission engine every source runs through,
rendezvous, messages, alignment and the global map."""

from mrslam.events import EventLog
from mrslam.sim.events import simulation_events
from mrslam.team.engine import run_engine
from mrslam.team.intake import mission_log
from mrslam.team.mission import (
    MissionResult,
    follower_message,
    leader_snapshot,
    merge_config,
    mission_source,
    rendezvous_events,
    run_mission,
    selection_config,
)
from mrslam.team.rendezvous import FollowerMessage, LeaderSnapshot, MissionLeader, RendezvousRecord
from mrslam.team.result import MissionRun, RobotTrack

__all__ = [
    "EventLog",
    "FollowerMessage",
    "LeaderSnapshot",
    "MissionLeader",
    "MissionResult",
    "MissionRun",
    "RendezvousRecord",
    "RobotTrack",
    "follower_message",
    "leader_snapshot",
    "merge_config",
    "mission_log",
    "mission_source",
    "rendezvous_events",
    "run_engine",
    "run_mission",
    "selection_config",
    "simulation_events",
]
