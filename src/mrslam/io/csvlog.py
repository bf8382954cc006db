"""A mission log as a folder of CSV files (format: ``docs/log_format.md``).

:func:`read_log` validates a log and gives its time-ordered event stream
(:class:`mrslam.team.events.EventLog`), the same stream the simulator gives, so
:func:`mrslam.team.run_mission` runs on it unchanged. :func:`write_log` writes a stream (e.g.
:func:`mrslam.team.events.simulation_events` of a simulated mission) as such a log, floats in
``repr`` precision so that reading it back gives the very same numbers.

Every problem is a :class:`~mrslam.errors.DataError` naming the file, the row (the file's line
number, the header being row 1), the column and the problem.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mrslam.errors import DataError, OutputError
from mrslam.sim.world import World
from mrslam.team.events import (
    Event,
    EventLog,
    Odometry,
    Scan,
    Sighting,
    TruePose,
    sorted_events,
)

#: the ``format`` value of ``meta.csv``
FORMAT = "mrslam-log-1"

#: file -> (its columns in order, whether the file is required)
FILES: dict[str, tuple[tuple[str, ...], bool]] = {
    "meta.csv": (("key", "value"), True),
    "odometry.csv": (("t_s", "robot_id", "v_mps", "steer_rad"), True),
    "landmarks.csv": (("t_s", "robot_id", "range_m", "bearing_rad", "landmark_id", "width_m",
                       "height_m"), True),
    "scans.csv": (("t_s", "robot_id"), False),
    "sightings.csv": (("t_s", "observer_id", "observed_id", "range_m", "bearing_rad"), False),
    "groundtruth.csv": (("t_s", "robot_id", "x_m", "y_m", "theta_rad"), False),
    "landmarks_truth.csv": (("landmark_id", "x_m", "y_m", "width_m", "height_m"), False),
}


# ---------------------------------------------------------------------- reading
@dataclass(frozen=True)
class _Row:
    """One data row: its file, line number and cells by column."""

    path: Path
    line: int
    cells: dict[str, str]

    def fail(self, column: str, problem: str) -> DataError:
        return DataError(f"{self.path}: row {self.line}, column {column}: {problem}")

    def text(self, column: str) -> str:
        return self.cells[column].strip()

    def number(self, column: str, optional: bool = False) -> float | None:
        s = self.text(column)
        if s == "":
            if optional:
                return None
            raise self.fail(column, "is empty; a number is needed")
        try:
            v = float(s)
        except ValueError:
            raise self.fail(column, f"{s!r} is not a number") from None
        if not math.isfinite(v):
            raise self.fail(column, f"{s!r} is not a finite number")
        return v

    def real(self, column: str) -> float:
        v = self.number(column)
        assert v is not None
        return v

    def integer(self, column: str, optional: bool = False) -> int | None:
        s = self.text(column)
        if s == "" and optional:
            return None
        try:
            v = int(s)
        except ValueError:
            raise self.fail(column, f"{s!r} is not an integer") from None
        if v < 0:
            raise self.fail(column, f"{v} is negative; ids are integers >= 0")
        return v

    def id_(self, column: str) -> int:
        v = self.integer(column)
        assert v is not None
        return v

    def step(self, dt_s: float, first: int = 0) -> int:
        t = self.real("t_s")
        k = round(t / dt_s)
        if abs(t - k * dt_s) > 1e-6 * dt_s:
            raise self.fail("t_s", f"{t!r} is not a multiple of dt_s {dt_s!r} (meta.csv)")
        if k < first:
            raise self.fail("t_s", f"{t!r} is before {first * dt_s!r}, the first allowed time"
                            + (" (measurements come after a control step)" if first else ""))
        return k

    def bearing(self, column: str) -> float:
        b = self.real(column)
        if abs(b) > math.pi + 1e-9:
            raise self.fail(column, f"{b!r} is outside [-pi, pi]")
        return b

    def distance(self, column: str) -> float:
        r = self.real(column)
        if r < 0:
            raise self.fail(column, f"{r!r} is negative")
        return r


def _rows(folder: Path, name: str) -> Iterator[_Row]:
    """The rows of one file, after checking its header; nothing if an optional file is absent."""
    columns, required = FILES[name]
    path = folder / name
    if not path.is_file():
        if required:
            needed = ", ".join(n for n, (_, req) in FILES.items() if req)
            raise DataError(f"{path}: missing; a log needs {needed} (docs/log_format.md)")
        return
    try:
        fh = path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise DataError(f"{path}: cannot be read ({exc.strerror})") from exc
    with fh:
        reader = csv.reader(fh)
        header = [h.strip() for h in next(reader, [])]
        missing = [c for c in columns if c not in header]
        if missing:
            raise DataError(f"{path}: row 1, column {missing[0]}: missing from the header "
                            f"(needs {','.join(columns)})")
        extra = [c for c in header if c not in columns]
        if extra:
            raise DataError(f"{path}: row 1, column {extra[0]}: unknown column (the columns "
                            f"are {','.join(columns)})")
        for cells in reader:
            line = reader.line_num
            if not cells or all(not c.strip() for c in cells):
                continue
            if len(cells) != len(header):
                raise DataError(f"{path}: row {line}: {len(cells)} cells, the header has "
                                f"{len(header)}")
            yield _Row(path, line, dict(zip(header, cells, strict=True)))


def _meta(folder: Path) -> float:
    values: dict[str, tuple[_Row, str]] = {}
    for row in _rows(folder, "meta.csv"):
        key = row.text("key")
        if key in values:
            raise row.fail("key", f"{key!r} is given twice")
        values[key] = (row, row.text("value"))
    path = folder / "meta.csv"
    if "format" not in values:
        raise DataError(f"{path}: no 'format' row; the first row should be format,{FORMAT}")
    row, fmt = values["format"]
    if fmt != FORMAT:
        raise row.fail("value", f"format {fmt!r} is not {FORMAT!r}")
    if "dt_s" not in values:
        raise DataError(f"{path}: no 'dt_s' row (the control period in seconds)")
    row, _ = values["dt_s"]
    dt = row.number("value")
    assert dt is not None
    if dt <= 0:
        raise row.fail("value", f"dt_s {dt!r} must be positive")
    unknown = [k for k in values if k not in ("format", "dt_s")]
    if unknown:
        raise values[unknown[0]][0].fail("key", f"unknown key {unknown[0]!r} (keys: format, "
                                         "dt_s)")
    return dt


def _robot(row: _Row, column: str, robots: set[int]) -> int:
    r = row.id_(column)
    if r not in robots:
        raise row.fail(column, f"robot {r} has no odometry (odometry.csv)")
    return r


def _world(folder: Path) -> World | None:
    rows = list(_rows(folder, "landmarks_truth.csv"))
    if not rows:
        return None
    n = len(rows)
    xy = np.zeros((n, 2))
    width = np.zeros(n)
    height = np.zeros(n)
    seen: dict[int, int] = {}
    for row in rows:
        i = row.id_("landmark_id")
        if i >= n:
            raise row.fail("landmark_id", f"{i} is not in 0..{n - 1}; the true landmarks are "
                           "numbered 0..N-1")
        if i in seen:
            raise row.fail("landmark_id", f"landmark {i} is given twice (also row {seen[i]})")
        seen[i] = row.line
        xy[i] = row.real("x_m"), row.real("y_m")
        width[i] = row.distance("width_m")
        height[i] = row.real("height_m")
    return World(ids=np.arange(n, dtype=np.int64), xy=xy, z=height, width=width)


def read_log(folder: str | Path) -> EventLog:
    """Read and validate a CSV mission log: its time-ordered event stream.

    Raises:
        DataError: a missing file or column, an unreadable or out-of-range value, a time that is
            not a multiple of ``dt_s``, a robot without odometry, a measured landmark id the true
            landmarks do not have; the message names the file, row and column.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: not a folder; a log is a folder of CSV files")
    dt = _meta(folder)
    events: list[Event] = []
    odo_rows: list[tuple[_Row, int, int]] = []
    for row in _rows(folder, "odometry.csv"):
        k, r = row.step(dt), row.id_("robot_id")
        odo_rows.append((row, r, k))
        events.append(Odometry(k * dt, r, row.real("v_mps"), row.real("steer_rad"), dt))
    robots = {r for _, r, _ in odo_rows}
    if not robots:
        raise DataError(f"{folder / 'odometry.csv'}: no rows; every robot needs its odometry")
    last: dict[int, tuple[int, int]] = {}
    for row, r, k in odo_rows:
        prev = last.get(r)
        expected = 0 if prev is None else prev[0] + 1
        if k != expected:
            raise row.fail("t_s", f"robot {r}: step {k} (t_s {k * dt!r}) where step {expected} "
                           f"(t_s {expected * dt!r}) is due; a robot's odometry rows are "
                           "consecutive multiples of dt_s from 0, in time order")
        last[r] = (k, row.line)
    n_steps = {r: k + 1 for r, (k, _) in last.items()}
    world = _world(folder)
    # scan instants: scans.csv if given, else every (time, robot) of landmarks.csv
    scans: dict[tuple[int, int], list[tuple[int, float, float, float, float]]] = {}
    explicit = False
    for row in _rows(folder, "scans.csv"):
        explicit = True
        key = (_robot(row, "robot_id", robots), row.step(dt, first=1))
        if key in scans:
            raise row.fail("t_s", f"robot {key[0]} scan at t_s {key[1] * dt!r} is listed twice")
        _within(row, key[0], key[1], n_steps, dt)
        scans[key] = []
    for row in _rows(folder, "landmarks.csv"):
        r = _robot(row, "robot_id", robots)
        k = row.step(dt, first=1)
        _within(row, r, k, n_steps, dt)
        lid = row.integer("landmark_id", optional=True)
        w = row.number("width_m", optional=True)
        h = row.number("height_m", optional=True)
        if (w is None) != (h is None):
            raise row.fail("width_m" if w is None else "height_m",
                           "is empty but the other signature column is not; give both or none")
        if lid is None and w is None:
            raise row.fail("landmark_id", "is empty and so is the signature; a measurement "
                           "needs a landmark_id or width_m and height_m")
        if lid is not None and world is not None and lid >= len(world):
            raise row.fail("landmark_id", f"landmark {lid} is not among the {len(world)} true "
                           "landmarks (landmarks_truth.csv)")
        if (r, k) not in scans:
            if explicit:
                raise row.fail("t_s", f"robot {r} has no scan at t_s {k * dt!r} in scans.csv")
            scans[(r, k)] = []
        scans[(r, k)].append((-1 if lid is None else lid, row.distance("range_m"),
                              row.bearing("bearing_rad"), 0.0 if w is None else w,
                              0.0 if h is None else h))
    for (r, k), meas in scans.items():
        m = np.asarray([x[1:] for x in meas], dtype=float).reshape(-1, 4)
        events.append(Scan(k * dt, r, np.asarray([x[0] for x in meas], dtype=np.int64), m[:, :2],
                           m[:, 2:]))
    for row in _rows(folder, "sightings.csv"):
        i = _robot(row, "observer_id", robots)
        j = _robot(row, "observed_id", robots)
        if i == j:
            raise row.fail("observed_id", f"robot {i} cannot sight itself")
        k = row.step(dt, first=1)
        events.append(Sighting(k * dt, i, j, row.distance("range_m"), row.bearing("bearing_rad")))
    for row in _rows(folder, "groundtruth.csv"):
        r = _robot(row, "robot_id", robots)
        k = row.step(dt)
        if k > n_steps[r]:
            raise row.fail("t_s", f"robot {r}: {k * dt!r} is after its last pose "
                           f"({n_steps[r] * dt!r}, after its last control step)")
        events.append(TruePose(k * dt, r, row.real("x_m"), row.real("y_m"),
                               row.real("theta_rad")))
    return EventLog(dt_s=dt, robot_ids=tuple(sorted(robots)), events=sorted_events(events),
                    world=world, source=str(folder))


def _within(row: _Row, robot: int, step: int, n_steps: dict[int, int], dt: float) -> None:
    if step > n_steps[robot]:
        raise row.fail("t_s", f"robot {robot}: {step * dt!r} is after its last control step "
                       f"ends ({n_steps[robot] * dt!r})")


# ---------------------------------------------------------------------- writing
def _f(x: float) -> str:
    return repr(float(x))


def write_log(folder: str | Path, stream: EventLog) -> Path:
    """Write a stream as a CSV log (every file, floats in ``repr`` precision); returns the
    folder. Scans without detections are kept in ``scans.csv``."""
    folder = Path(folder)
    dt = stream.dt_s
    if dt is None or any(isinstance(e, Odometry) and e.model != "bicycle" for e in stream):
        raise OutputError(f"{folder}: a CSV log holds a fixed-rate stream of bicycle controls; "
                          f"{stream.source} is not one")
    rows: dict[str, list[str]] = {name: [",".join(cols)] for name, (cols, _) in FILES.items()}
    rows["meta.csv"] += [f"format,{FORMAT}", f"dt_s,{_f(dt)}"]
    for ev in stream:
        if isinstance(ev, Odometry):
            rows["odometry.csv"].append(f"{_f(ev.t_s)},{ev.robot_id},{_f(ev.v_mps)},"
                                        f"{_f(ev.turn)}")
        elif isinstance(ev, Scan):
            t = _f(ev.t_s)
            rows["scans.csv"].append(f"{t},{ev.robot_id}")
            for lid, (rng, b), (w, h) in zip(ev.ids, ev.z, ev.signatures, strict=True):
                rows["landmarks.csv"].append(
                    f"{t},{ev.robot_id},{_f(rng)},{_f(b)},{'' if lid < 0 else int(lid)},"
                    f"{_f(w)},{_f(h)}")
        elif isinstance(ev, Sighting):
            rows["sightings.csv"].append(f"{_f(ev.t_s)},{ev.observer_id},"
                                         f"{ev.observed_id},{_f(ev.range_m)},"
                                         f"{_f(ev.bearing_rad)}")
        else:
            rows["groundtruth.csv"].append(f"{_f(ev.t_s)},{ev.robot_id},{_f(ev.x_m)},"
                                           f"{_f(ev.y_m)},{_f(ev.theta_rad)}")
    if stream.world is not None:
        w = stream.world
        rows["landmarks_truth.csv"] += [
            f"{int(i)},{_f(p[0])},{_f(p[1])},{_f(wd)},{_f(z)}"
            for i, p, wd, z in zip(w.ids, w.xy, w.width, w.z, strict=True)]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for name, lines in rows.items():
            if len(lines) > 1 or FILES[name][1]:
                (folder / name).write_text("\n".join(lines) + "\n", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{folder}: cannot write the log ({exc.strerror})") from exc
    return folder


__all__ = ["FILES", "FORMAT", "read_log", "write_log"]
