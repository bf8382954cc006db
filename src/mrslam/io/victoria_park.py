"""Reading the Victoria Park dataset (Guivant and Nebot 2001) into the mission engine's event
stream, with its GPS as trajectory-only truth, and splitting the one drive into ``K`` robots.

The folder (``$MRSLAM_DATA/victoria_park``, see the data README) holds three whitespace tables
without headers, all on one clock (time 0: the first GPS fix):

- ``inputs.dat``: time [s], speed of the rear-left encoder wheel ``v_e`` [m/s], steering angle
  [rad]; 40 Hz;
- ``measurements.dat``: time [s], range [m], bearing [rad] (0..pi across the laser's field of
  view), diameter [m]: tree trunks found by ``detectTreesI16.m``, several per scan;
- ``gps.dat``: time [s], x [m], y [m] (optional: only scoring needs it).

Every file is checked (column count, numbers, NaN, time order, physical bounds) and a
:class:`~mrslam.errors.DataError` names the file, the line and the field.

The stream (:func:`victoria_park_events`): :class:`~mrslam.events.Odometry` with
``model="ackermann"`` (``v_mps`` the encoder speed, ``turn`` the steering angle; sample ``i``
held until the next one, at most ``max_hold_s``), one :class:`~mrslam.events.Scan` per laser
scan with ``ids = -1`` (association unknown), ``z = (range, bearing - pi/2)`` (the laser frame:
0 ahead, counter-clockwise positive) and ``signatures = (diameter, 0)`` (the project's
``(width, height)``); no sightings, no true poses, no world. The motion model for it is
:class:`mrslam.motion.ackermann.AckermannModel` (the laser's pose). :func:`split_drive` cuts the
drive into ``K`` consecutive segments, each its own robot that starts at the origin of its own
frame, and :func:`segment_overlap` measures, against the GPS, how many trees two segments share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mrslam.arrays import FloatArray, IntArray
from mrslam.errors import DataError, InputError
from mrslam.events import KIND_ORDER, Event, EventLog, Odometry, Scan
from mrslam.io.mrclam import read_table
from mrslam.motion.ackermann import AckermannModel, ackermann_path
from mrslam.scoring.gps import GpsTruth, gps_referenced_poses

INPUTS = "inputs.dat"
MEASUREMENTS = "measurements.dat"
GPS = "gps.dat"
#: column names, for messages
INPUT_COLUMNS = ("time_s", "speed_mps", "steering_rad")
MEASUREMENT_COLUMNS = ("time_s", "range_m", "bearing_rad", "diameter_m")
GPS_COLUMNS = ("time_s", "x_m", "y_m")
#: physical bounds (inclusive): a car in a park, a SICK laser with 8191 cm of range
BOUNDS = {
    "speed_mps": (-30.0, 30.0),
    "steering_rad": (-1.0, 1.0),
    "range_m": (0.0, 81.91),
    "bearing_rad": (0.0, math.pi),
    "diameter_m": (0.0, 5.0),
    "x_m": (-1e5, 1e5),
    "y_m": (-1e5, 1e5),
}
#: the robot id of the whole drive
ROBOT = 1


def _data_lines(path: Path) -> IntArray:
    """The 1-based line numbers of the data rows (not blank, not ``#``)."""
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    return np.array([i + 1 for i, ln in enumerate(lines)
                     if ln.strip() and not ln.lstrip().startswith("#")], dtype=np.int64)


def _read(path: Path, columns: tuple[str, ...], strict_time: bool) -> FloatArray:
    """A checked table: ``len(columns)`` finite numbers per line, time ascending (strictly if
    ``strict_time``), every field within :data:`BOUNDS`."""
    table = read_table(path, len(columns))  # column count, numbers, NaN: file and line named
    if table.shape[0] == 0:
        raise DataError(f"{path}: no data rows")
    bad: tuple[int, str] | None = None
    dt = np.diff(table[:, 0])
    back = np.flatnonzero(dt <= 0 if strict_time else dt < 0)
    if back.size:
        bad = (int(back[0]) + 1, f"field 'time_s' {table[back[0] + 1, 0]} is "
               f"{'not after' if strict_time else 'before'} the line before's "
               f"{table[back[0], 0]} (time must {'increase' if strict_time else 'not decrease'})")
    for j, name in enumerate(columns):
        if name not in BOUNDS:
            continue
        lo, hi = BOUNDS[name]
        v = table[:, j]
        out = np.flatnonzero((v < lo) | (v > hi) | ((v == lo) & (name in ("range_m",
                                                                           "diameter_m"))))
        if out.size and (bad is None or out[0] < bad[0]):
            rng = f"({lo}, {hi}]" if name in ("range_m", "diameter_m") else f"[{lo}, {hi}]"
            bad = (int(out[0]), f"field '{name}' = {v[out[0]]} is outside {rng}")
    if bad is not None:
        line = int(_data_lines(path)[bad[0]])
        raise DataError(f"{path}, line {line}: {bad[1]}")
    return table


def read_inputs(path: Path) -> FloatArray:
    """``inputs.dat``: ``(N, 3)`` time [s], encoder speed [m/s], steering [rad]."""
    return _read(Path(path), INPUT_COLUMNS, strict_time=True)


def read_detections(path: Path) -> FloatArray:
    """``measurements.dat``: ``(M, 4)`` time [s], range [m], bearing [rad] in ``[0, pi]``
    (not yet shifted to the laser frame), diameter [m]."""
    return _read(Path(path), MEASUREMENT_COLUMNS, strict_time=False)


def read_gps(path: Path, *, jump_m: float = 5.0, max_speed_mps: float = 8.0,
             gap_s: float = 1.0) -> GpsTruth:
    """``gps.dat`` as :class:`~mrslam.scoring.gps.GpsTruth` with its jumps and gaps flagged."""
    path = Path(path)
    t = _read(path, GPS_COLUMNS, strict_time=True)
    return GpsTruth.from_fixes(t[:, 0], t[:, 1:3], jump_m=jump_m, max_speed_mps=max_speed_mps,
                              gap_s=gap_s, source=str(path))


@dataclass(frozen=True, eq=False)
class VictoriaPark:
    """A loaded Victoria Park folder.

    Attributes:
        path: the folder.
        inputs: ``(N, 3)`` time [s], encoder speed ``v_e`` [m/s], steering [rad].
        detections: ``(M, 4)`` time [s], range [m], bearing [rad] in the laser frame (0
            ahead, counter-clockwise positive), diameter [m]; within the range limits.
        gps: the GPS fixes, None when not loaded or absent.
        n_out_of_range: detections dropped by the range limits.
        until_s: the data were cut at this time [s], None for the whole drive.
    """

    path: Path
    inputs: FloatArray
    detections: FloatArray
    gps: GpsTruth | None
    n_out_of_range: int = 0
    until_s: float | None = None

    @property
    def start_s(self) -> float:
        """The first input's time [s]: the vehicle's time origin."""
        return float(self.inputs[0, 0])

    @property
    def end_s(self) -> float:
        return max(float(self.inputs[-1, 0]),
                   float(self.detections[-1, 0]) if self.detections.size else -math.inf)

    def dead_reckoning(self, model: AckermannModel | None = None) -> tuple[FloatArray, FloatArray]:
        """The drive integrated with ``model`` (default: the Victoria Park car): times ``(N,)``
        and the laser's poses ``(N, 3)`` at each input's time, from the origin."""
        m = model or AckermannModel()
        t = self.inputs[:, 0]
        return t, ackermann_path(m, self.inputs[:-1, 1], self.inputs[:-1, 2], np.diff(t))


def load_victoria_park(path: Path, *, until_s: float | None = None, min_range_m: float = 1.5,
                       max_range_m: float = 80.0, gps: bool = True) -> VictoriaPark:
    """Load a Victoria Park folder (module docstring).

    Args:
        path: the folder.
        until_s: keep the data up to this time [s] (the files' clock), None: all.
        min_range_m, max_range_m: detections outside ``[min_range_m, max_range_m]`` are dropped
            (and counted).
        gps: read ``gps.dat`` when it is there.

    Raises:
        DataError: a missing folder or file, a malformed or out-of-bounds line.
        InputError: bad options.
    """
    path = Path(path)
    if not path.is_dir():
        raise DataError(f"{path}: Victoria Park folder not found")
    for name in (INPUTS, MEASUREMENTS):
        if not (path / name).is_file():
            raise DataError(f"{path}: {name} not found (is it the victoria_park folder?)")
    if not (0.0 <= min_range_m < max_range_m and math.isfinite(max_range_m)):
        raise InputError(f"victoria park: need 0 <= min_range_m < max_range_m, got "
                         f"{min_range_m} and {max_range_m}")
    if until_s is not None and not (math.isfinite(until_s) and until_s > 0):
        raise InputError(f"victoria park: until_s must be > 0, got {until_s}")
    inputs = read_inputs(path / INPUTS)
    det = read_detections(path / MEASUREMENTS)
    fixes = read_gps(path / GPS) if gps and (path / GPS).is_file() else None
    if until_s is not None:
        inputs = inputs[inputs[:, 0] <= until_s]
        det = det[det[:, 0] <= until_s]
        if fixes is not None:
            fixes = fixes.window(-math.inf, until_s)
        if inputs.shape[0] < 2:
            raise InputError(f"victoria park: until_s={until_s} keeps fewer than 2 inputs "
                             f"(the first is at {read_inputs(path / INPUTS)[0, 0]} s)")
    keep = (det[:, 1] >= min_range_m) & (det[:, 1] <= max_range_m)
    det = det[keep].copy()
    det[:, 2] -= 0.5 * math.pi
    return VictoriaPark(path, inputs, det, fixes, int(np.sum(~keep)), until_s)


# ---------------------------------------------------------------------- the event stream
def _events(vp: VictoriaPark, robot: int, t0: float, t1: float, shift: float,
            last: bool, max_hold_s: float) -> list[Event]:
    """Robot ``robot``'s events from the data in ``[t0, t1)`` (``[t0, t1]`` if ``last``),
    times minus ``shift``."""
    t_in = vp.inputs[:, 0]
    lo, hi = np.searchsorted(t_in, [t0, t1], side="left")
    if last:
        hi = t_in.size
    tt = t_in[lo:hi]
    nxt = np.append(t_in[1:], t_in[-1])[lo:hi]  # the drive's last input ends at its own time
    hold = np.minimum(nxt, tt + max_hold_s) - tt
    out: list[Event] = [Odometry(t - shift, robot, v, g, d, "ackermann") for t, v, g, d in zip(
        tt.tolist(), vp.inputs[lo:hi, 1].tolist(), vp.inputs[lo:hi, 2].tolist(),
        hold.tolist(), strict=True)]
    d = vp.detections
    dlo, dhi = np.searchsorted(d[:, 0], [t0, t1], side="left")
    if last:
        dhi = d.shape[0]
    seg = d[dlo:dhi]
    if seg.shape[0]:
        t_u, first = np.unique(seg[:, 0], return_index=True)
        bounds = np.append(first, seg.shape[0])
        for k in range(t_u.size):
            rows = seg[bounds[k]:bounds[k + 1]]
            out.append(Scan(float(t_u[k]) - shift, robot, np.full(rows.shape[0], -1, np.int64),
                            rows[:, 1:3].copy(),
                            np.column_stack([rows[:, 3], np.zeros(rows.shape[0])])))
    return out


def _stream(vp: VictoriaPark, events: list[Event], robots: tuple[int, ...],
            starts: dict[int, float]) -> EventLog:
    kinds = np.array([KIND_ORDER[type(e)] for e in events])
    times = np.array([e.t_s for e in events])
    rid = np.array([getattr(e, "robot_id", 0) for e in events])
    order = np.lexsort((rid, kinds, times))
    return EventLog(dt_s=None, robot_ids=robots, events=tuple(events[i] for i in order.tolist()),
                    world=None, source=str(vp.path), start_s=starts)


def victoria_park_events(vp: VictoriaPark, max_hold_s: float = 0.1) -> EventLog:
    """The whole drive as one robot's (id :data:`ROBOT`) event stream (module docstring); its
    time origin is the first input (scans before it, the data's first at 0.852 s, are left
    out)."""
    _check_hold(max_hold_s)
    ev = _events(vp, ROBOT, vp.start_s, math.inf, 0.0, True, max_hold_s)
    return _stream(vp, ev, (ROBOT,), {ROBOT: vp.start_s})


def _check_hold(max_hold_s: float) -> None:
    if not (math.isfinite(max_hold_s) and max_hold_s > 0):
        raise InputError(f"victoria park: max_hold_s must be > 0, got {max_hold_s}")


@dataclass(frozen=True)
class Segment:
    """One robot cut from the drive.

    Attributes:
        robot_id: its id (``1..K`` in drive order).
        t0_s, t1_s: the part of the drive [s, the files' clock], ``[t0, t1)``.
        shift_s: subtracted from the files' times to give the robot's clock.
        n_inputs, n_scans, n_detections: what it has.
    """

    robot_id: int
    t0_s: float
    t1_s: float
    shift_s: float
    n_inputs: int
    n_scans: int
    n_detections: int


@dataclass(frozen=True, eq=False)
class DriveSplit:
    """:func:`split_drive`'s result.

    Attributes:
        stream: every robot's events on one clock.
        segments: the robots, in drive order.
        gps: each robot's GPS fixes on its clock (None without GPS).
    """

    stream: EventLog
    segments: tuple[Segment, ...]
    gps: dict[int, GpsTruth] | None


def split_drive(vp: VictoriaPark, k: int, *, simultaneous: bool = True,
                max_hold_s: float = 0.1) -> DriveSplit:
    """The drive cut into ``k`` consecutive segments of equal duration, each a robot
    (ids ``1..k``) that starts at the origin of its own frame (its first input), knows nothing
    of the others and never sees another robot.

    With ``simultaneous`` every segment's times are shifted so that all robots start together
    (at the drive's first input time: a team driving at once); otherwise each keeps the files'
    clock and starts when its part of the drive does. Inputs at and after a segment's end
    belong to the next one.
    """
    if not isinstance(k, int) or k < 1:
        raise InputError(f"split_drive: k must be an integer >= 1, got {k!r}")
    _check_hold(max_hold_s)
    t_in = vp.inputs[:, 0]
    edges = np.linspace(vp.start_s, float(t_in[-1]), k + 1)
    # segment boundaries on input samples, so that each robot starts at one of its inputs
    b = np.searchsorted(t_in, edges[1:-1], side="left")
    starts_idx = np.concatenate([[0], b])
    if np.any(np.diff(np.append(starts_idx, t_in.size)) < 2):
        raise InputError(f"split_drive: k={k} leaves a segment with fewer than 2 inputs")
    t0s = t_in[starts_idx]
    t1s = np.append(t0s[1:], math.inf)
    events: list[Event] = []
    segs: list[Segment] = []
    gps: dict[int, GpsTruth] | None = {} if vp.gps is not None else None
    for i in range(k):
        r = i + 1
        shift = float(t0s[i] - t0s[0]) if simultaneous else 0.0
        ev = _events(vp, r, float(t0s[i]), float(t1s[i]), shift, i == k - 1, max_hold_s)
        scans = [e for e in ev if isinstance(e, Scan)]
        segs.append(Segment(r, float(t0s[i]), float(min(t1s[i], vp.end_s)), shift,
                            sum(isinstance(e, Odometry) for e in ev), len(scans),
                            sum(s.ids.size for s in scans)))
        events.extend(ev)
        if gps is not None and vp.gps is not None:
            gps[r] = vp.gps.window(float(t0s[i]), float(t1s[i]), shift)
    starts = {s.robot_id: s.t0_s - s.shift_s for s in segs}
    return DriveSplit(_stream(vp, events, tuple(range(1, k + 1)), starts), tuple(segs), gps)


# ---------------------------------------------------------------------- overlap against GPS
@dataclass(frozen=True, eq=False)
class SegmentOverlap:
    """How many trees two segments share, measured against the GPS.

    Attributes:
        trees: ``(K,)`` distinct trees per segment (clusters of detections).
        shared: ``(K, K)`` ``shared[i, j]``: trees of segment ``i`` with a tree of segment
            ``j`` within ``radius_m`` (the diagonal: ``trees``).
        unplaced: detections without a GPS-referenced pose (long GPS gaps).
        radius_m: the matching radius.
        method: how it was measured (for reports).
    """

    trees: IntArray
    shared: IntArray
    unplaced: int
    radius_m: float
    method: str


def _clusters(xy: FloatArray, link_m: float, min_size: int) -> FloatArray:
    """Centres ``(C, 2)`` of the connected components of points closer than ``link_m``, those
    with at least ``min_size`` points."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    if xy.shape[0] == 0:
        return np.zeros((0, 2))
    pairs = cKDTree(xy).query_pairs(link_m, output_type="ndarray")
    n = xy.shape[0]
    g = coo_matrix((np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    nc, lab = connected_components(g, directed=False)
    size = np.bincount(lab, minlength=nc)
    cx = np.bincount(lab, xy[:, 0], nc) / size
    cy = np.bincount(lab, xy[:, 1], nc) / size
    keep = size >= min_size
    return np.column_stack([cx[keep], cy[keep]])


def segment_overlap(vp: VictoriaPark, segments: tuple[Segment, ...], *, radius_m: float = 3.0,
                    link_m: float = 1.0, min_detections: int = 3, window_s: float = 30.0,
                    model: AckermannModel | None = None) -> SegmentOverlap:
    """Trees shared by the segments, measured against the GPS: the drive's dead reckoning
    (``model``) is put into the GPS frame window by window
    (:func:`~mrslam.scoring.gps.gps_referenced_poses`), every detection placed from the pose
    at its time, each segment's detections clustered into trees (links under ``link_m``, at
    least ``min_detections`` each), and a tree counted as shared with another segment when
    that one has a tree within ``radius_m``."""
    from scipy.spatial import cKDTree

    if vp.gps is None:
        raise InputError("segment_overlap: needs the GPS (load with gps=True)")
    t, pose = vp.dead_reckoning(model)
    ref = gps_referenced_poses(vp.gps, t, pose, window_s=window_s)
    d = vp.detections
    j = np.clip(np.searchsorted(t, d[:, 0], side="right") - 1, 0, t.size - 1)
    p = ref[j]  # the pose of the input at or before the detection (25 ms at most)
    ang = p[:, 2] + d[:, 2]
    xy = np.column_stack([p[:, 0] + d[:, 1] * np.cos(ang), p[:, 1] + d[:, 1] * np.sin(ang)])
    placed = np.all(np.isfinite(xy), axis=1)
    trees = []
    for s in segments:
        k = placed & (d[:, 0] >= s.t0_s) & (d[:, 0] < s.t1_s + (1e-9 if s is segments[-1]
                                                                   else 0.0))
        trees.append(_clusters(xy[k], link_m, min_detections))
    K = len(segments)
    shared = np.zeros((K, K), np.int64)
    for a in range(K):
        for b in range(K):
            if a == b or not trees[a].size or not trees[b].size:
                shared[a, b] = trees[a].shape[0] if a == b else 0
                continue
            dist, _ = cKDTree(trees[b]).query(trees[a], k=1)
            shared[a, b] = int(np.sum(dist <= radius_m))
    method = (f"dead reckoning put into the GPS frame by SE(2) fits over {window_s:g} s "
              f"windows; detections clustered per segment (links < {link_m:g} m, >= "
              f"{min_detections} detections); a tree is shared if the other segment has one "
              f"within {radius_m:g} m")
    return SegmentOverlap(np.array([c.shape[0] for c in trees], np.int64), shared,
                          int(np.sum(~placed)), float(radius_m), method)


__all__ = [
    "BOUNDS",
    "ROBOT",
    "DriveSplit",
    "Segment",
    "SegmentOverlap",
    "VictoriaPark",
    "load_victoria_park",
    "read_detections",
    "read_gps",
    "read_inputs",
    "segment_overlap",
    "split_drive",
    "victoria_park_events",
]
