"""The physical limits of everything a robot sends or a file holds: one table, checked at the
team messages' schema (:mod:`mrslam.net.schema`), the leader's state, and every reader (CSV logs,
MRCLAM files, scenario files).

A value may be finite and still absurd: one landmark at ``(1e300, 1e300)`` overflows the merge's
squared distances and crash-looped the leader, an odometry speed of ``1e308`` m/s makes GTSAM
raise deep inside its solver, and a control period of ``1e-300`` s runs forever. Every quantity
below has a bound far outside any robot this library serves (ground robots of up to a few tens of
m/s mapping areas of up to some hundreds of km), and far inside what float64 arithmetic keeps
exact enough: squares and products of the bounded values stay below ``1e30``.

=====================  ===========================  =====================================
quantity               limit                        where
=====================  ===========================  =====================================
coordinate             ``|x| <= 1e6`` m             landmark means, poses, start, waypoints,
                                                    true positions, transforms
landmark signature     ``|s| <= 1e3`` m             width/height of a landmark
angle                  ``|a| <= 1e4`` rad           headings (not wrapped yet), steering
variance (covariance)  ``<= 1e12`` m^2 (or rad^2)   every covariance's diagonal
landmark variance      ``>= 1e-12`` m^2             a landmark covariance's eigenvalues
observation count      ``0 <= n <= 1e9``            a landmark's sightings
landmarks per map      ``<= 100,000``               a follower map, a state entry
range                  ``0 <= r <= 1e4`` m          landmark and robot-robot ranges
speed                  ``|v| <= 100`` m/s           odometry, a robot's cruise speed
turn rate              ``|w| <= 100`` rad/s         odometry
control period         ``1e-4 <= dt <= 100`` s      a simulation's or log's control step
time                   ``0 <= t <= 1e10`` s         timestamps (Unix seconds fit)
=====================  ===========================  =====================================

The minimum cruise speed of a simulated robot (:data:`MIN_SPEED_MPS`) keeps a route from taking
billions of steps.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: |coordinate| [m]
COORDINATE_M = 1e6
#: |signature component| [m]
SIGNATURE_M = 1e3
#: |angle| [rad]
ANGLE_RAD = 1e4
#: largest variance on a covariance's diagonal [m^2 or rad^2]
VARIANCE = 1e12
#: smallest eigenvalue of a landmark covariance [m^2]
MIN_LANDMARK_VARIANCE_M2 = 1e-12
#: a landmark's observation count
COUNT = 10**9
#: landmarks in one map
LANDMARKS = 100_000
#: range [m]
RANGE_M = 1e4
#: |speed| [m/s]
SPEED_MPS = 100.0
#: smallest cruise speed of a simulated robot [m/s]
MIN_SPEED_MPS = 1e-3
#: |turn rate| [rad/s]
TURN_RATE_RADPS = 100.0
#: control period bounds [s]
MIN_DT_S, MAX_DT_S = 1e-4, 100.0
#: time stamps [s]
TIME_S = 1e10

#: the bound of each named quantity, as ``(low, high)`` (CSV columns and message fields)
TABLE: dict[str, tuple[float, float]] = {
    "coordinate": (-COORDINATE_M, COORDINATE_M),
    "signature": (-SIGNATURE_M, SIGNATURE_M),
    "angle": (-ANGLE_RAD, ANGLE_RAD),
    "range": (0.0, RANGE_M),
    "speed": (-SPEED_MPS, SPEED_MPS),
    "turn_rate": (-TURN_RATE_RADPS, TURN_RATE_RADPS),
    "time": (0.0, TIME_S),
    "duration": (0.0, MAX_DT_S),
    "count": (0.0, float(COUNT)),
}

#: the quantity of each CSV column of a mission log or MRCLAM file (by column name)
COLUMNS: dict[str, str] = {
    "x_m": "coordinate", "y_m": "coordinate", "theta_rad": "angle",
    "width_m": "signature", "height_m": "signature",
    "range_m": "range", "v_mps": "speed", "omega_radps": "turn_rate", "steer_rad": "angle",
    "t_s": "time", "dt_s": "duration",
}


def violation(values: Any, quantity: str) -> str | None:
    """Why ``values`` (a number or array) break the bound of ``quantity`` (:data:`TABLE`), or
    None when every value is finite and within it."""
    lo, hi = TABLE[quantity]
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return None
    if not np.all(np.isfinite(a)):
        return "NaN or infinite values"
    worst = float(a.flat[int(np.argmax(np.maximum(lo - a, a - hi)))])
    if worst < lo or worst > hi:
        what = "is negative:" if lo == 0.0 and worst < 0 else "is"
        return (f"{worst!r} {what} outside the {quantity} limit [{_g(lo)}, {_g(hi)}] "
                "(mrslam.limits)")
    return None


def covariance_violation(covs: Any, landmark: bool = False) -> str | None:
    """Why ``(..., n, n)`` covariances break the limits (diagonal above :data:`VARIANCE`; for a
    landmark, an eigenvalue below :data:`MIN_LANDMARK_VARIANCE_M2`), or None."""
    c = np.asarray(covs, dtype=float)
    if c.size == 0:
        return None
    if not np.all(np.isfinite(c)):
        return "NaN or infinite values"
    diag = np.diagonal(c, axis1=-2, axis2=-1)
    if np.max(np.abs(diag)) > VARIANCE:
        return (f"a variance of {float(np.max(np.abs(diag)))!r} is above the limit "
                f"{_g(VARIANCE)} (mrslam.limits)")
    if landmark:
        low = float(np.min(np.linalg.eigvalsh(0.5 * (c + np.swapaxes(c, -1, -2)))))
        if low < MIN_LANDMARK_VARIANCE_M2:
            return (f"an eigenvalue of {low!r} is below the landmark variance limit "
                    f"{_g(MIN_LANDMARK_VARIANCE_M2)} m^2 (mrslam.limits)")
    return None


def map_violation(m: Any) -> str | None:
    """Why a :class:`~mrslam.maps.LandmarkMap` breaks the limits (its size, means, covariances,
    signatures, counts), naming the field, or None."""
    if len(m) > LANDMARKS:
        return f"{len(m)} landmarks, more than the limit {LANDMARKS} (mrslam.limits)"
    for field, values, quantity in (("means", m.means, "coordinate"),
                                    ("signatures", m.signatures, "signature"),
                                    ("counts", m.counts, "count")):
        why = violation(values, quantity)
        if why is not None:
            return f"{field}: {why}"
    why = covariance_violation(m.covs, landmark=True)
    return None if why is None else f"covs: {why}"


def _g(x: float) -> str:
    return f"{x:g}" if math.isfinite(x) else str(x)


__all__ = ["ANGLE_RAD", "COLUMNS", "COORDINATE_M", "COUNT", "LANDMARKS", "MAX_DT_S",
           "MIN_DT_S", "MIN_LANDMARK_VARIANCE_M2", "MIN_SPEED_MPS", "RANGE_M", "SIGNATURE_M",
           "SPEED_MPS", "TABLE", "TIME_S", "TURN_RATE_RADPS", "VARIANCE", "covariance_violation",
           "map_violation", "violation"]
