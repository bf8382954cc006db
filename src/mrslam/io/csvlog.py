"""A mission log as a folder of CSV files (format: ``docs/log_format.md``).

:func:`read_log` validates a log and gives its time-ordered event stream
(:class:`mrslam.events.EventLog`), the same stream the simulator or an MRCLAM folder gives.
A log's ``motion_model`` (``meta.csv``) says which: ``bicycle`` (the default) is a fixed-rate
log of bicycle controls, one per ``dt_s``, which :func:`mrslam.team.run_mission` runs unchanged;
``unicycle`` is a variable-rate log of wheel odometry (speed, angular velocity, each row with
its own duration) and ``ackermann`` one of a car's (rear-wheel encoder speed, steering angle;
:class:`mrslam.motion.ackermann.AckermannModel`), which
:func:`mrslam.experiments.mrclam.run_events` runs as real data; an optional ``gps.csv``
(:func:`read_gps`) scores trajectories against GPS fixes.
:func:`write_log` writes a stream (e.g. :func:`mrslam.sim.events.simulation_events` of a
simulated mission, or :func:`mrslam.io.mrclam.mrclam_events` of a dataset) as such a log, floats
in ``repr`` precision so that reading it back gives the very same numbers.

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

from mrslam import limits
from mrslam.errors import DataError, OutputError
from mrslam.events import (
    Event,
    EventLog,
    Odometry,
    Scan,
    Sighting,
    TruePose,
    World,
    sorted_events,
)
from mrslam.scoring.gps import GpsTruth

#: the ``format`` value of ``meta.csv``
FORMAT = "mrslam-log-1"

#: the motion models of ``meta.csv``'s ``motion_model``
MODELS = ("bicycle", "unicycle", "ackermann")

#: the columns of ``odometry.csv`` by motion model
ODOMETRY_COLUMNS: dict[str, tuple[str, ...]] = {
    "bicycle": ("t_s", "robot_id", "v_mps", "steer_rad"),
    "unicycle": ("t_s", "robot_id", "v_mps", "omega_radps", "dt_s"),
    "ackermann": ("t_s", "robot_id", "v_mps", "steer_rad", "dt_s"),
}

#: the column of a variable-rate log's turn control, by motion model
TURN_COLUMN = {"unicycle": "omega_radps", "ackermann": "steer_rad"}

#: a unicycle row may start this much [s] before the previous row of its robot ends (float
#: rounding of times such as Unix epochs)
TIME_TOLERANCE_S = 1e-6

#: file -> (its columns in order, whether the file is required); ``odometry.csv``'s are those
#: of a bicycle log (see :data:`ODOMETRY_COLUMNS`)
FILES: dict[str, tuple[tuple[str, ...], bool]] = {
    "meta.csv": (("key", "value"), True),
    "odometry.csv": (ODOMETRY_COLUMNS["bicycle"], True),
    "landmarks.csv": (("t_s", "robot_id", "range_m", "bearing_rad", "landmark_id", "width_m",
                       "height_m"), True),
    "scans.csv": (("t_s", "robot_id"), False),
    "sightings.csv": (("t_s", "observer_id", "observed_id", "range_m", "bearing_rad"), False),
    "groundtruth.csv": (("t_s", "robot_id", "x_m", "y_m", "theta_rad"), False),
    "landmarks_truth.csv": (("landmark_id", "x_m", "y_m", "width_m", "height_m"), False),
    "gps.csv": (("t_s", "robot_id", "x_m", "y_m"), False),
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
        quantity = limits.COLUMNS.get(column)
        why = None if quantity is None else limits.violation(v, quantity)
        if why is not None:
            raise self.fail(column, why)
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

    def when(self, dt_s: float | None, first: int = 0) -> float:
        """The row's ``t_s``: a multiple of ``dt_s`` (from step ``first``) in a fixed-rate log,
        any finite time in a variable-rate one (``dt_s`` None)."""
        if dt_s is None:
            return self.real("t_s")
        return self.step(dt_s, first) * dt_s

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


def _rows(folder: Path, name: str, columns: tuple[str, ...] | None = None) -> Iterator[_Row]:
    """The rows of one file, after checking its header (``columns``: other than
    :data:`FILES`'); nothing if an optional file is absent."""
    default, required = FILES[name]
    columns = default if columns is None else columns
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
        try:
            header = [h.strip() for h in next(reader, [])]
        except (UnicodeDecodeError, csv.Error) as exc:
            raise DataError(f"{path}: row 1: not UTF-8 CSV text ({type(exc).__name__})"
                            ) from None
        missing = [c for c in columns if c not in header]
        if missing:
            raise DataError(f"{path}: row 1, column {missing[0]}: missing from the header "
                            f"(needs {','.join(columns)})")
        extra = [c for c in header if c not in columns]
        if extra:
            raise DataError(f"{path}: row 1, column {extra[0]}: unknown column (the columns "
                            f"are {','.join(columns)})")
        try:
            for cells in reader:
                line = reader.line_num
                if not cells or all(not c.strip() for c in cells):
                    continue
                if len(cells) != len(header):
                    raise DataError(f"{path}: row {line}: {len(cells)} cells, the header has "
                                    f"{len(header)}")
                yield _Row(path, line, dict(zip(header, cells, strict=True)))
        except (UnicodeDecodeError, csv.Error) as exc:
            raise DataError(f"{path}: row {reader.line_num + 1}: not UTF-8 CSV text "
                            f"({type(exc).__name__}: {str(exc)[:80]})") from None


@dataclass(frozen=True)
class _Meta:
    model: str
    dt_s: float | None


def _meta(folder: Path) -> _Meta:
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
    unknown = [k for k in values if k not in ("format", "motion_model", "dt_s")]
    if unknown:
        raise values[unknown[0]][0].fail("key", f"unknown key {unknown[0]!r} (keys: format, "
                                         "motion_model, dt_s)")
    model = "bicycle"
    if "motion_model" in values:
        row, model = values["motion_model"]
        if model not in MODELS:
            raise row.fail("value", f"motion_model {model!r} is not one of {', '.join(MODELS)}")
    if model in TURN_COLUMN:
        if "dt_s" in values:
            raise values["dt_s"][0].fail("key", f"a {model} log has no dt_s row; each "
                                         "odometry row gives its own dt_s")
        return _Meta(model, None)
    if "dt_s" not in values:
        raise DataError(f"{path}: no 'dt_s' row (the control period in seconds of a bicycle "
                        "log)")
    row, _ = values["dt_s"]
    dt = row.number("value")
    assert dt is not None
    if dt <= 0:
        raise row.fail("value", f"dt_s {dt!r} must be positive")
    return _Meta(model, dt)


def _robot(row: _Row, column: str, robots: set[int]) -> int:
    r = row.id_(column)
    if r not in robots:
        raise row.fail(column, f"robot {r} has no odometry (odometry.csv)")
    return r


def _world(folder: Path, numbered: bool) -> World | None:
    """The true landmarks; ``numbered``: their ids must be ``0..N-1`` (a bicycle log's, the
    simulator's worlds), else any distinct ids, kept in file order."""
    rows = list(_rows(folder, "landmarks_truth.csv"))
    if not rows:
        return None
    n = len(rows)
    ids = np.zeros(n, dtype=np.int64)
    xy = np.zeros((n, 2))
    width = np.zeros(n)
    height = np.zeros(n)
    seen: dict[int, int] = {}
    for k, row in enumerate(rows):
        i = row.id_("landmark_id")
        if numbered and i >= n:
            raise row.fail("landmark_id", f"{i} is not in 0..{n - 1}; the true landmarks of a "
                           "bicycle log are numbered 0..N-1")
        if i in seen:
            raise row.fail("landmark_id", f"landmark {i} is given twice (also row {seen[i]})")
        seen[i] = row.line
        j = i if numbered else k
        ids[j] = i
        xy[j] = row.real("x_m"), row.real("y_m")
        width[j] = row.distance("width_m")
        height[j] = row.real("height_m")
    return World(ids=ids, xy=xy, z=height, width=width)


def read_log(folder: str | Path) -> EventLog:
    """Read and validate a CSV mission log: its time-ordered event stream.

    A bicycle log gives a fixed-rate stream (``EventLog.dt_s``), a unicycle log a variable-rate
    one (``dt_s`` None; :class:`~mrslam.events.Odometry` with ``model="unicycle"`` and
    each row's own ``dt_s``).

    Raises:
        DataError: a missing file or column, an unreadable or out-of-range value, a time that is
            not a multiple of ``dt_s`` (bicycle) or odometry rows out of time order (unicycle),
            a robot without odometry, a measured landmark id the true landmarks do not have; the
            message names the file, row and column.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: not a folder; a log is a folder of CSV files")
    meta = _meta(folder)
    dt = meta.dt_s
    events: list[Event] = []
    if dt is None:
        events += _variable_rate_odometry(folder, meta.model)
    else:
        events += _bicycle_odometry(folder, dt)
    robots = {e.robot_id for e in events if isinstance(e, Odometry)}
    if not robots:
        raise DataError(f"{folder / 'odometry.csv'}: no rows; every robot needs its odometry")
    # a fixed-rate robot with T control steps: measurements at steps 1..T, truth at 0..T
    n_steps = {r: 0 for r in robots}
    if dt is not None:
        for e in events:
            if isinstance(e, Odometry):
                n_steps[e.robot_id] = max(n_steps[e.robot_id], round(e.t_s / dt) + 1)
    world = _world(folder, numbered=dt is not None)
    known = None if world is None else {int(i) for i in world.ids}
    # scan instants: scans.csv if given, else every (time, robot) of landmarks.csv
    scans: dict[tuple[int, float], list[tuple[int, float, float, float, float]]] = {}
    explicit = False
    for row in _rows(folder, "scans.csv"):
        explicit = True
        key = (_robot(row, "robot_id", robots), row.when(dt, first=1))
        if key in scans:
            raise row.fail("t_s", f"robot {key[0]} scan at t_s {key[1]!r} is listed twice")
        _within(row, key[0], key[1], n_steps, dt)
        scans[key] = []
    for row in _rows(folder, "landmarks.csv"):
        r = _robot(row, "robot_id", robots)
        t = row.when(dt, first=1)
        _within(row, r, t, n_steps, dt)
        lid = row.integer("landmark_id", optional=True)
        w = row.number("width_m", optional=True)
        h = row.number("height_m", optional=True)
        if (w is None) != (h is None):
            raise row.fail("width_m" if w is None else "height_m",
                           "is empty but the other signature column is not; give both or none")
        if lid is not None and known is not None and lid not in known:
            raise row.fail("landmark_id", f"landmark {lid} is not among the {len(known)} true "
                           "landmarks (landmarks_truth.csv)")
        if (r, t) not in scans:
            if explicit:
                raise row.fail("t_s", f"robot {r} has no scan at t_s {t!r} in scans.csv")
            scans[(r, t)] = []
        scans[(r, t)].append((-1 if lid is None else lid, row.distance("range_m"),
                              row.bearing("bearing_rad"), 0.0 if w is None else w,
                              0.0 if h is None else h))
    for (r, t), meas in scans.items():
        m = np.asarray([x[1:] for x in meas], dtype=float).reshape(-1, 4)
        events.append(Scan(t, r, np.asarray([x[0] for x in meas], dtype=np.int64), m[:, :2],
                           m[:, 2:]))
    for row in _rows(folder, "sightings.csv"):
        i = _robot(row, "observer_id", robots)
        # a variable-rate log may hold sightings of robots it has no odometry of (not run)
        j = _robot(row, "observed_id", robots) if dt is not None else row.id_("observed_id")
        if i == j:
            raise row.fail("observed_id", f"robot {i} cannot sight itself")
        t = row.when(dt, first=1)
        events.append(Sighting(t, i, j, row.distance("range_m"), row.bearing("bearing_rad")))
    last_truth: dict[int, tuple[float, int]] = {}
    for row in _rows(folder, "groundtruth.csv"):
        r = _robot(row, "robot_id", robots)
        t = row.when(dt)
        if dt is not None and round(t / dt) > n_steps[r]:
            raise row.fail("t_s", f"robot {r}: {t!r} is after its last pose "
                           f"({n_steps[r] * dt!r}, after its last control step)")
        prev = last_truth.get(r)
        if dt is None and prev is not None and t <= prev[0]:
            raise row.fail("t_s", f"robot {r}: {t!r} is not after its previous true pose "
                           f"({prev[0]!r}, row {prev[1]}); a robot's true poses are in "
                           "increasing time order")
        last_truth[r] = (t, row.line)
        events.append(TruePose(t, r, row.real("x_m"), row.real("y_m"), row.real("theta_rad")))
    return EventLog(dt_s=dt, robot_ids=tuple(sorted(robots)), events=sorted_events(events),
                    world=world, source=str(folder))


def read_gps(folder: str | Path, robots: tuple[int, ...] | None = None) -> dict[int, GpsTruth]:
    """A log's ``gps.csv`` (optional; scoring only): each robot's GPS fixes (positions in the
    GPS's frame, on the log's clock, strictly increasing times per robot) with their jumps and
    gaps flagged (:meth:`~mrslam.scoring.gps.GpsTruth.from_fixes`); ``robots``: the robots
    allowed (None: any). Empty without the file.

    Raises:
        DataError: a malformed row, times out of order, a robot not in ``robots``.
    """
    folder = Path(folder)
    fixes: dict[int, list[tuple[float, float, float]]] = {}
    last: dict[int, tuple[float, int]] = {}
    for row in _rows(folder, "gps.csv"):
        r = row.id_("robot_id")
        if robots is not None and r not in robots:
            raise row.fail("robot_id", f"robot {r} has no odometry (odometry.csv)")
        t = row.real("t_s")
        prev = last.get(r)
        if prev is not None and t <= prev[0]:
            raise row.fail("t_s", f"robot {r}: {t!r} is not after its previous fix ({prev[0]!r}, "
                           f"row {prev[1]}); a robot's fixes are in increasing time order")
        last[r] = (t, row.line)
        fixes.setdefault(r, []).append((t, row.real("x_m"), row.real("y_m")))
    out = {}
    for r, f in fixes.items():
        a = np.asarray(f, dtype=float)
        out[r] = GpsTruth.from_fixes(a[:, 0], a[:, 1:], source=f"{folder / 'gps.csv'} robot {r}")
    return out


def _bicycle_odometry(folder: Path, dt: float) -> list[Odometry]:
    """A fixed-rate log's controls: consecutive multiples of ``dt`` from 0 per robot."""
    out: list[Odometry] = []
    last: dict[int, int] = {}
    for row in _rows(folder, "odometry.csv", ODOMETRY_COLUMNS["bicycle"]):
        k, r = row.step(dt), row.id_("robot_id")
        prev = last.get(r)
        expected = 0 if prev is None else prev + 1
        if k != expected:
            raise row.fail("t_s", f"robot {r}: step {k} (t_s {k * dt!r}) where step {expected} "
                           f"(t_s {expected * dt!r}) is due; a robot's odometry rows are "
                           "consecutive multiples of dt_s from 0, in time order")
        last[r] = k
        out.append(Odometry(k * dt, r, row.real("v_mps"), row.real("steer_rad"), dt))
    return out


def _variable_rate_odometry(folder: Path, model: str) -> list[Odometry]:
    """A variable-rate (unicycle or Ackermann) log's controls: per robot in time order, each
    held over
    ``[t_s, t_s + dt_s)``, ``dt_s >= 0``, a row starting no earlier than the previous one ends
    (to within :data:`TIME_TOLERANCE_S`)."""
    out: list[Odometry] = []
    last: dict[int, tuple[float, float, int]] = {}
    turn = TURN_COLUMN[model]
    for row in _rows(folder, "odometry.csv", ODOMETRY_COLUMNS[model]):
        t, r = row.real("t_s"), row.id_("robot_id")
        d = row.real("dt_s")
        if d < 0:
            raise row.fail("dt_s", f"{d!r} is negative; a control's duration is >= 0")
        prev = last.get(r)
        if prev is not None:
            t0, d0, line = prev
            if t < t0:
                raise row.fail("t_s", f"robot {r}: {t!r} is before its previous row's t_s "
                               f"{t0!r} (row {line}); a robot's odometry rows are in time order")
            if t < t0 + d0 - TIME_TOLERANCE_S:
                raise row.fail("t_s", f"robot {r}: {t!r} is before its previous control ends "
                               f"(row {line}: t_s {t0!r} + dt_s {d0!r}); controls must not "
                               "overlap")
        last[r] = (t, d, row.line)
        out.append(Odometry(t, r, row.real("v_mps"), row.real(turn), d,
                            "unicycle" if model == "unicycle" else "ackermann"))
    return out


def _within(row: _Row, robot: int, t_s: float, n_steps: dict[int, int],
            dt: float | None) -> None:
    if dt is not None and round(t_s / dt) > n_steps[robot]:
        raise row.fail("t_s", f"robot {robot}: {t_s!r} is after its last control step "
                       f"ends ({n_steps[robot] * dt!r})")


# ---------------------------------------------------------------------- writing
def _f(x: float) -> str:
    return repr(float(x))


def write_log(folder: str | Path, stream: EventLog) -> Path:
    """Write a stream as a CSV log (every file, floats in ``repr`` precision); returns the
    folder. A fixed-rate stream of bicycle controls gives a bicycle log, a stream of unicycle
    controls (any timing) a unicycle log. Scans without detections are kept in ``scans.csv``.

    Raises:
        OutputError: the stream mixes motion models, or holds bicycle controls without a fixed
            rate; the folder cannot be written.
    """
    folder = Path(folder)
    dt = stream.dt_s
    models = {e.model for e in stream if isinstance(e, Odometry)}
    if len(models) == 1 and next(iter(models)) in TURN_COLUMN:
        model = next(iter(models))
    elif models <= {"bicycle"} and dt is not None:
        model = "bicycle"
    else:
        raise OutputError(f"{folder}: a CSV log holds bicycle controls at a fixed rate or "
                          f"unicycle controls; {stream.source} has {sorted(models)} controls"
                          + ("" if dt is not None else " without a fixed rate"))
    rows: dict[str, list[str]] = {name: [",".join(cols)] for name, (cols, _) in FILES.items()}
    rows["odometry.csv"] = [",".join(ODOMETRY_COLUMNS[model])]
    if model == "bicycle":
        assert dt is not None
        rows["meta.csv"] += [f"format,{FORMAT}", f"dt_s,{_f(dt)}"]
    else:
        rows["meta.csv"] += [f"format,{FORMAT}", f"motion_model,{model}"]
    for ev in stream:
        if isinstance(ev, Odometry):
            rows["odometry.csv"].append(f"{_f(ev.t_s)},{ev.robot_id},{_f(ev.v_mps)},"
                                        f"{_f(ev.turn)}"
                                        + (f",{_f(ev.dt_s)}" if model != "bicycle" else ""))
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





def write_gps(folder: str | Path, gps: dict[int, GpsTruth]) -> Path:
    """Write each robot's GPS fixes as the log's ``gps.csv`` (floats in ``repr`` precision);
    returns the file.

    Raises:
        OutputError: the file cannot be written.
    """
    path = Path(folder) / "gps.csv"
    lines = [",".join(FILES["gps.csv"][0])]
    for r in sorted(gps):
        g = gps[r]
        lines += [f"{_f(t)},{r},{_f(x)},{_f(y)}" for t, (x, y) in zip(g.t_s, g.xy, strict=True)]
    try:
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror})") from exc
    return path


__all__ = ["FILES", "FORMAT", "MODELS", "ODOMETRY_COLUMNS", "TURN_COLUMN", "read_gps",
           "read_log", "write_gps", "write_log"]
