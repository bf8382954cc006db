"""The types every part of mrslam shares: a mission's input as one time-ordered stream of
sensor events, and the truth a source may have for scoring.

A mission consumes, per robot, its odometry (controls of the robot's motion model, each held for
its ``dt_s``; :mod:`mrslam.motion`), its landmark scans (range-bearing measurements with ids and
signatures) and the robots' sightings of each other; a source may add, for scoring only, the
robots' true poses (:class:`TruePose`) and the true landmarks (:class:`World`). Every event has a
time ``t_s`` [s] on one clock. Every source gives such a stream: the simulator
(:func:`mrslam.sim.events.simulation_events`), a CSV log on disk
(:func:`mrslam.io.csvlog.read_log`, format in ``docs/log_format.md``), an MRCLAM dataset folder
(:func:`mrslam.io.mrclam.mrclam_events`).
The mission (:mod:`mrslam.team.mission`) runs every robot's estimator over a stream; no estimator
ever sees the truth.

The simulator and bicycle CSV logs are fixed-rate (``EventLog.dt_s``): odometry row ``k`` is
the control held over ``[k dt, (k + 1) dt)``; a scan, a sighting or a true pose at step ``s``
is at ``s dt``, after control step ``s`` (scans and sightings need ``s >= 1``).

This module is the bottom layer: it imports nothing of mrslam but the errors.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mrslam.arrays import FloatArray
from mrslam.errors import DataError, InputError


@dataclass(frozen=True, eq=False)
class World:
    """True landmarks.

    Attributes:
        ids: ``(N,)`` landmark ids: ``0..N-1`` in the simulator's worlds; a dataset's true
            landmarks (a unicycle log's, MRCLAM's) may have any distinct ids.
        xy: ``(N, 2)`` positions [m] in the world frame.
        z: ``(N,)`` heights [m] (robots move in the plane; z is part of the signature).
        width: ``(N,)`` widths [m], the landmark's signature as in the paper.
    """

    ids: NDArray[np.int64]
    xy: FloatArray
    z: FloatArray
    width: FloatArray

    def __post_init__(self) -> None:
        n = len(self.ids)
        for name, arr, shape in (("xy", self.xy, (n, 2)), ("z", self.z, (n,)),
                                 ("width", self.width, (n,))):
            a = np.asarray(arr, dtype=float)
            if a.shape != shape:
                raise InputError(f"World.{name}: expected shape {shape}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise InputError(f"World.{name}: contains NaN or infinite values")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if np.any(self.width < 0):
            raise InputError("World.width: widths must be >= 0")

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def signatures(self) -> FloatArray:
        """``(N, 2)`` true (width, z)."""
        return np.stack([self.width, self.z], axis=1)


#: a robot's motion model: ``"bicycle"`` (speed, steering angle; the simulator's vehicles) or
#: ``"unicycle"`` (speed, angular velocity; wheel odometry such as MRCLAM's) or ``"ackermann"``
#: (rear-left encoder speed, steering angle; the Victoria Park car, :mod:`mrslam.motion.ackermann`)
MotionModelName = Literal["bicycle", "unicycle", "ackermann"]


@dataclass(frozen=True, slots=True)
class Odometry:
    """Robot ``robot_id``'s control held over ``[t_s, t_s + dt_s)`` in its motion model: speed
    ``v_mps`` [m/s] and ``turn``, the steering angle [rad] of the bicycle model
    (``vehicle.wheelbase_m``), the angular velocity [rad/s] of the unicycle model, or the
    steering angle [rad] of the Ackermann model (whose ``v_mps`` is the rear-left encoder
    wheel's speed)."""

    t_s: float
    robot_id: int
    v_mps: float
    turn: float
    dt_s: float
    model: MotionModelName = "bicycle"


@dataclass(frozen=True, eq=False, slots=True)
class Scan:
    """One landmark scan of robot ``robot_id`` at time ``t_s``: ``ids`` ``(K,)`` (``-1``:
    unknown), ``z`` ``(K, 2)`` (range [m], bearing [rad] from the heading), ``signatures``
    ``(K, 2)`` (width [m], height [m]; any two numbers that tell landmarks apart)."""

    t_s: float
    robot_id: int
    ids: NDArray[np.int64]
    z: FloatArray
    signatures: FloatArray


@dataclass(frozen=True, slots=True)
class Sighting:
    """Robot ``observer_id`` measured robot ``observed_id`` at time ``t_s``: range [m] and
    bearing [rad] from the observer's heading to the observed robot's position."""

    t_s: float
    observer_id: int
    observed_id: int
    range_m: float
    bearing_rad: float


@dataclass(frozen=True, slots=True)
class TruePose:
    """Ground truth: robot ``robot_id``'s pose (x [m], y [m], heading [rad]) in the world frame
    at time ``t_s`` (scoring only; no filter sees it)."""

    t_s: float
    robot_id: int
    x_m: float
    y_m: float
    theta_rad: float


Event = Odometry | Scan | Sighting | TruePose

#: order of event kinds at one instant: what was measured at ``t``, then the control from it
KIND_ORDER = {Scan: 0, Sighting: 1, TruePose: 2, Odometry: 3}


def event_key(ev: Event) -> tuple[float, int, int]:
    """The stream's order: time, then kind (scans, sightings, truth, odometry), then robot."""
    robot = ev.observer_id if isinstance(ev, Sighting) else ev.robot_id
    return ev.t_s, KIND_ORDER[type(ev)], robot


@dataclass(frozen=True, eq=False)
class EventLog:
    """A source's whole stream.

    Attributes:
        dt_s: the control period [s] of a fixed-rate stream (every time a multiple of it), None
            for a variable-rate one.
        robot_ids: the robots, ascending.
        events: every event in :func:`event_key` order.
        world: the true landmarks (world frame), None if the source has none.
        source: where it came from (a folder, ``"simulator"``), for messages.
        start_s: each robot's time origin [s] (its frame is its pose then); None: each robot's
            first odometry time.
    """

    dt_s: float | None
    robot_ids: tuple[int, ...]
    events: tuple[Event, ...]
    world: World | None = None
    source: str = "simulator"
    start_s: dict[int, float] | None = None

    def __iter__(self) -> Iterator[Event]:
        return iter(self.events)

    @property
    def n_steps(self) -> int:
        """The longest robot's number of control steps of a fixed-rate stream."""
        dt = self.dt_s
        if dt is None:
            raise DataError(f"{self.source}: a variable-rate stream has no control steps; a "
                            "simulated mission needs a fixed-rate one (run a unicycle log with "
                            "mrslam mrclam DIR)")
        return 1 + max((round(e.t_s / dt) for e in self.events if isinstance(e, Odometry)),
                       default=-1)

    def starts(self) -> dict[int, float]:
        """Each robot's time origin [s]: :attr:`start_s`, else its first odometry time."""
        if self.start_s is not None:
            return dict(self.start_s)
        out: dict[int, float] = {}
        for ev in self.events:
            if isinstance(ev, Odometry) and ev.robot_id not in out:
                out[ev.robot_id] = ev.t_s
        return out


def sorted_events(events: Iterable[Event]) -> tuple[Event, ...]:
    return tuple(sorted(events, key=event_key))


def same_event(a: Event, b: Event) -> bool:
    """Whether two events are equal field by field (a :class:`Scan` holds arrays, so it is not
    compared by ``==``)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, Scan):
        assert isinstance(b, Scan)
        return ((a.t_s, a.robot_id) == (b.t_s, b.robot_id) and np.array_equal(a.ids, b.ids)
                and np.array_equal(a.z, b.z) and np.array_equal(a.signatures, b.signatures))
    return bool(a == b)


__all__ = [
    "KIND_ORDER",
    "Event",
    "EventLog",
    "MotionModelName",
    "Odometry",
    "Scan",
    "Sighting",
    "TruePose",
    "World",
    "event_key",
    "same_event",
    "sorted_events",
]
