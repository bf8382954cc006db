"""Reading MRCLAM dataset folders (Leung et al., IJRR 2011) and writing ``mrslam mrclam`` results.

A dataset folder holds, for robots ``N = 1..5``:

- ``RobotN_Odometry.dat``: time [s, Unix epoch], forward velocity v [m/s], angular velocity w
  [rad/s] (about 100 Hz, with gaps);
- ``RobotN_Measurement.dat``: time [s], barcode, range [m], bearing [rad];
- ``RobotN_Groundtruth.dat`` (optional: only evaluation needs it): time [s], x [m], y [m],
  heading [rad] from Vicon;

and ``Barcodes.dat`` (subject, barcode: subjects 1-5 are robots, 6-20 landmarks) and
``Landmark_Groundtruth.dat`` (subject, x [m], y [m], std-dev x [m], std-dev y [m]; optional).
Lines starting with ``#`` are headers; columns are separated by any mix of tabs and spaces.

Parsing is vectorised: the data lines of a file are joined and converted by numpy in one call;
only when that fails is the file scanned line by line, to name the first malformed line in the
:class:`~mrslam.errors.DataError`. Measurements of barcodes that are not in ``Barcodes.dat`` are
dropped and counted. :func:`mrclam_events` gives a dataset as the mission engine's event stream
(:mod:`mrslam.events`). There is no maths here beyond sorting and lookup.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam import limits
from mrslam.arrays import FloatArray, IntArray
from mrslam.errors import DataError
from mrslam.events import KIND_ORDER, EventLog, Odometry, Scan, Sighting, TruePose, World

#: subjects 1-5 are robots, 6-20 landmarks (Barcodes.dat)
MAX_ROBOT_SUBJECT = 5

_ROBOT_FILE = re.compile(r"^Robot(\d+)_Odometry\.dat$")


def read_table(path: Path, n_columns: int) -> FloatArray:
    """The numeric table of a ``.dat`` file, ``(N, n_columns)`` float64.

    Header lines (``#``) and blank lines are skipped. Raises :class:`DataError` naming the file
    and the 1-based line number of the first line that does not hold ``n_columns`` finite
    numbers.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise DataError(f"{path}: file not found") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    lines = text.splitlines()
    data_rows = [i for i, ln in enumerate(lines)
                 if ln.strip() and not ln.lstrip().startswith("#")]
    if not data_rows:
        return np.zeros((0, n_columns))
    tokens = " ".join([lines[i] for i in data_rows]).split()
    table: FloatArray | None = None
    if len(tokens) == len(data_rows) * n_columns:
        try:
            table = np.array(tokens, dtype=np.float64).reshape(len(data_rows), n_columns)
        except ValueError:
            table = None
    if table is not None:
        bad = ~np.all(np.isfinite(table), axis=1)
        if not bad.any():
            return table
        i = data_rows[int(np.flatnonzero(bad)[0])]
        raise DataError(f"{path}, line {i + 1}: non-finite value in {lines[i].strip()!r}")
    # slow path, only to locate the first malformed line
    for i in data_rows:
        parts = lines[i].split()
        if len(parts) != n_columns:
            raise DataError(f"{path}, line {i + 1}: expected {n_columns} columns, got "
                            f"{len(parts)} in {lines[i].strip()!r}")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise DataError(f"{path}, line {i + 1}: not a number in {lines[i].strip()!r}"
                            ) from None
        if not all(np.isfinite(vals)):
            raise DataError(f"{path}, line {i + 1}: non-finite value in {lines[i].strip()!r}")
    raise DataError(f"{path}: cannot parse the table")  # pragma: no cover - unreachable


def _bounded(table: FloatArray, path: Path, **columns: int) -> FloatArray:
    """``table`` if every named column (quantity of :mod:`mrslam.limits` -> column index) is
    within its physical limit, else :class:`DataError` naming the file, data row and column."""
    for quantity, col in columns.items():
        lo, hi = limits.TABLE[quantity.rstrip("_0123456789")]
        v = table[:, col]
        bad = (v < lo) | (v > hi)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataError(f"{path}: data row {i + 1}: column {col + 1}: "
                            f"{limits.violation(v[i], quantity.rstrip('_0123456789'))}")
    return table


def _integer_column(table: FloatArray, col: int, path: Path) -> IntArray:
    v = table[:, col]
    bad = v != np.round(v)
    if bad.any():
        raise DataError(f"{path}: data row {int(np.flatnonzero(bad)[0]) + 1}: column {col + 1} "
                        f"must be an integer, got {v[bad][0]}")
    return v.astype(np.int64)


def _sorted_by_time(table: FloatArray) -> FloatArray:
    if table.shape[0] > 1 and np.any(np.diff(table[:, 0]) < 0):
        return table[np.argsort(table[:, 0], kind="stable")]
    return table


@dataclass(frozen=True, eq=False)
class RobotData:
    """One robot's streams, each sorted by time.

    Attributes:
        robot_id: the robot's subject number (1-5).
        odometry: ``(N, 3)`` time [s], v [m/s], w [rad/s].
        measurements: ``(K, 4)`` time [s], range [m], bearing [rad], subject; unknown barcodes
            removed. Subjects ``<= 5`` are robots, the others landmarks.
        groundtruth: ``(G, 4)`` time [s], x [m], y [m], heading [rad] (Vicon, world frame), or
            None when the file is absent.
        n_unknown_barcodes: measurements dropped because their barcode is not in Barcodes.dat.
        unknown_barcodes: the distinct dropped barcodes.
    """

    robot_id: int
    odometry: FloatArray
    measurements: FloatArray
    groundtruth: FloatArray | None
    n_unknown_barcodes: int = 0
    unknown_barcodes: tuple[int, ...] = ()

    @property
    def subjects(self) -> IntArray:
        """``(K,)`` the measured subject of each measurement."""
        return self.measurements[:, 3].astype(np.int64)

    @property
    def is_robot(self) -> NDArray[np.bool_]:
        """``(K,)`` True for robot-to-robot measurements."""
        return self.subjects <= MAX_ROBOT_SUBJECT

    @property
    def start_s(self) -> float:
        """First odometry time [s] (the filter's origin), or the first measurement's."""
        if self.odometry.shape[0]:
            return float(self.odometry[0, 0])
        return float(self.measurements[0, 0]) if self.measurements.shape[0] else 0.0

    @property
    def end_s(self) -> float:
        ends = [float(a[-1, 0]) for a in (self.odometry, self.measurements) if a.shape[0]]
        return max(ends) if ends else 0.0

    def until(self, t_end_s: float) -> RobotData:
        """The data up to time ``t_end_s`` [s, epoch] (inclusive); ground truth kept whole."""
        o = self.odometry[self.odometry[:, 0] <= t_end_s]
        m = self.measurements[self.measurements[:, 0] <= t_end_s]
        return RobotData(self.robot_id, o, m, self.groundtruth, self.n_unknown_barcodes,
                         self.unknown_barcodes)


@dataclass(frozen=True, eq=False)
class MrclamDataset:
    """A loaded MRCLAM folder.

    Attributes:
        path: the folder.
        robots: ``robot_id -> RobotData``.
        barcodes: ``barcode -> subject``.
        landmark_ids: ``(L,)`` landmark subjects with ground truth (empty if the file is absent).
        landmark_xy: ``(L, 2)`` their positions [m] (world frame).
        landmark_std: ``(L, 2)`` their position standard deviations [m].
    """

    path: Path
    robots: dict[int, RobotData]
    barcodes: dict[int, int]
    landmark_ids: IntArray
    landmark_xy: FloatArray
    landmark_std: FloatArray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def start_s(self) -> float:
        """Earliest robot start (first odometry) [s, epoch]: time 0 of ``--until``."""
        return min(r.start_s for r in self.robots.values())

    @property
    def end_s(self) -> float:
        return max(r.end_s for r in self.robots.values())

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def has_groundtruth(self) -> bool:
        return all(r.groundtruth is not None for r in self.robots.values())

    @property
    def n_unknown_barcodes(self) -> int:
        return sum(r.n_unknown_barcodes for r in self.robots.values())

    def landmark_position(self, subjects: IntArray) -> FloatArray:
        """True positions ``(K, 2)`` of landmark subjects (NaN where unknown)."""
        lut = np.full(int(max(self.landmark_ids.max(initial=0), subjects.max(initial=0))) + 1,
                      -1, np.int64)
        lut[self.landmark_ids] = np.arange(self.landmark_ids.shape[0])
        idx = lut[subjects]
        out = np.full((subjects.shape[0], 2), np.nan)
        ok = idx >= 0
        out[ok] = self.landmark_xy[idx[ok]]
        return out

    def until(self, seconds: float) -> MrclamDataset:
        """The first ``seconds`` [s] of the dataset (from :attr:`start_s`)."""
        t_end = self.start_s + seconds
        return MrclamDataset(self.path, {k: r.until(t_end) for k, r in self.robots.items()},
                             self.barcodes, self.landmark_ids, self.landmark_xy,
                             self.landmark_std, dict(self.meta, until_s=seconds))


def available_robots(path: Path) -> list[int]:
    """Robot ids with an odometry file in a dataset folder."""
    path = Path(path)
    out = []
    for p in path.iterdir():
        m = _ROBOT_FILE.match(p.name)
        if m:
            out.append(int(m.group(1)))
    return sorted(out)


def read_barcodes(path: Path) -> dict[int, int]:
    """``barcode -> subject`` from ``Barcodes.dat``."""
    t = read_table(path, 2)
    if t.shape[0] == 0:
        raise DataError(f"{path}: no barcodes (a line 'subject barcode' per robot and landmark "
                        "is needed)")
    subj = _integer_column(t, 0, path)
    code = _integer_column(t, 1, path)
    if len(np.unique(code)) != code.shape[0]:
        raise DataError(f"{path}: a barcode is listed twice")
    return {int(c): int(s) for c, s in zip(code, subj, strict=True)}


def read_robot(folder: Path, robot_id: int, barcodes: dict[int, int]) -> RobotData:
    """One robot's odometry, measurements (barcodes mapped to subjects) and ground truth."""
    folder = Path(folder)
    opath = folder / f"Robot{robot_id}_Odometry.dat"
    odo = _sorted_by_time(_bounded(read_table(opath, 3), opath, time=0, speed=1,
                                   turn_rate=2))
    mpath = folder / f"Robot{robot_id}_Measurement.dat"
    raw = _sorted_by_time(_bounded(read_table(mpath, 4), mpath, time=0, angle=3))
    code = _integer_column(raw, 1, mpath)
    codes = np.array(sorted(barcodes), dtype=np.int64)
    subjects = np.array([barcodes[int(c)] for c in codes], dtype=np.int64)
    pos = np.clip(np.searchsorted(codes, code), 0, max(codes.shape[0] - 1, 0))
    known = (codes[pos] == code) if codes.shape[0] else np.zeros(code.shape[0], bool)
    meas = np.column_stack([raw[known, 0], raw[known, 2], raw[known, 3],
                            subjects[pos[known]].astype(float)])
    if np.any(meas[:, 1] < 0):
        raise DataError(f"{mpath}: negative range")
    _bounded(raw, mpath, range=2)
    gpath = folder / f"Robot{robot_id}_Groundtruth.dat"
    gt = (_sorted_by_time(_bounded(read_table(gpath, 4), gpath, time=0, coordinate=1,
                                   coordinate_2=2, angle=3))
          if gpath.exists() else None)
    return RobotData(robot_id=robot_id, odometry=odo, measurements=meas, groundtruth=gt,
                     n_unknown_barcodes=int(np.sum(~known)),
                     unknown_barcodes=tuple(int(c) for c in np.unique(code[~known])))


def load_mrclam(path: Path, robots: list[int] | tuple[int, ...] | None = None) -> MrclamDataset:
    """Load an MRCLAM dataset folder.

    Args:
        path: the folder (``MRCLAM_DatasetN``).
        robots: robot ids to load (default: every robot with an odometry file).

    Raises:
        DataError: missing folder or files, malformed lines (file and line named), unknown robot
            ids.
    """
    path = Path(path)
    if not path.is_dir():
        raise DataError(f"{path}: dataset folder not found")
    present = available_robots(path)
    if not present:
        raise DataError(f"{path}: no RobotN_Odometry.dat files (is it an MRCLAM folder?)")
    ids = present if robots is None else [int(r) for r in robots]
    missing = [r for r in ids if r not in present]
    if missing:
        raise DataError(f"{path}: no data for robot(s) {missing}; available: {present}")
    if len(set(ids)) != len(ids):
        raise DataError(f"robot ids repeated: {ids}")
    barcodes = read_barcodes(path / "Barcodes.dat")
    lpath = path / "Landmark_Groundtruth.dat"
    if lpath.exists():
        lt = _bounded(read_table(lpath, 5), lpath, coordinate=1, coordinate_2=2)
        lids = _integer_column(lt, 0, lpath)
        lxy, lstd = lt[:, 1:3].copy(), lt[:, 3:5].copy()
    else:
        lids, lxy, lstd = np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2))
    data = {r: read_robot(path, r, barcodes) for r in ids}
    return MrclamDataset(path=path, robots=data, barcodes=barcodes, landmark_ids=lids,
                         landmark_xy=lxy, landmark_std=lstd)


# ---------------------------------------------------------------------- the event stream
@dataclass(frozen=True, eq=False)
class OdometrySegments:
    """Piecewise-constant odometry: sample ``i`` drives ``(v_i, w_i)`` over ``[start_i, end_i)``.

    Attributes:
        start_s, end_s: ``(N,)`` [s]; ``end_i = min(t_{i+1}, t_i + max_hold_s)``, the last
            sample ends at its own time.
        v_mps, w_radps: ``(N,)``.
    """

    start_s: FloatArray
    end_s: FloatArray
    v_mps: FloatArray
    w_radps: FloatArray

    @classmethod
    def from_odometry(cls, odometry: FloatArray, max_hold_s: float) -> OdometrySegments:
        t = odometry[:, 0]
        end = np.append(np.minimum(t[1:], t[:-1] + max_hold_s), t[-1:]) if t.size else t
        return cls(t.copy(), end, odometry[:, 1].copy(), odometry[:, 2].copy())

    def steps(self, t_from: float, t_to: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(v, w, dt)`` of the motion between two times [s], clipped to ``[t_from, t_to]``."""
        lo = max(int(np.searchsorted(self.start_s, t_from, side="right")) - 1, 0)
        hi = int(np.searchsorted(self.start_s, t_to, side="left"))
        if hi <= lo:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        s = np.maximum(self.start_s[lo:hi], t_from)
        e = np.minimum(self.end_s[lo:hi], t_to)
        dt = np.maximum(e - s, 0.0)
        keep = dt > 0
        return self.v_mps[lo:hi][keep], self.w_radps[lo:hi][keep], dt[keep]


def mrclam_events(ds: MrclamDataset, max_hold_s: float = 1.1, truth: bool = True) -> EventLog:
    """A dataset as the mission engine's event stream (:mod:`mrslam.events`).

    - odometry: unicycle controls, sample ``i`` held until the next one, at most
      ``max_hold_s`` (longer gaps: the robot is taken as stopped; :class:`OdometrySegments`);
    - a :class:`~mrslam.events.Scan` per robot and time with landmark measurements: ids
      are the landmark subjects (known association), the signature ``(subject, 0)``; a run
      with unknown association removes both before any estimator sees them
      (:func:`mrslam.experiments.mrclam.dataset_stream`);
    - a :class:`~mrslam.events.Sighting` per robot-to-robot measurement (subject <= 5);
    - with ``truth`` the robots' Vicon poses as :class:`~mrslam.events.TruePose` (up to
      the first one after the robot's last odometry or measurement), and the surveyed
      landmarks (when the folder has them) as the stream's ``world`` (ids: the landmark
      subjects; width and height 0).

    Measurements of unknown barcodes were dropped by :func:`read_robot`. Each robot's time
    origin is its first odometry time (:attr:`RobotData.start_s`).
    """
    items: list[Any] = []
    times: list[float] = []
    kinds: list[int] = []
    robots: list[int] = []

    def add(objs: list[Any], ts: list[float], kind: int, r: int) -> None:
        items.extend(objs)
        times.extend(ts)
        kinds.extend([kind] * len(objs))
        robots.extend([r] * len(objs))

    for r, rd in ds.robots.items():
        seg = OdometrySegments.from_odometry(rd.odometry, max_hold_s)
        t_o = seg.start_s.tolist()
        add([Odometry(t, r, v, w, d, "unicycle") for t, v, w, d in zip(
            t_o, seg.v_mps.tolist(), seg.w_radps.tolist(), (seg.end_s - seg.start_s).tolist(),
            strict=True)], t_o, KIND_ORDER[Odometry], r)
        m = rd.measurements
        lm = m[~rd.is_robot]
        if lm.shape[0]:
            t_u, first = np.unique(lm[:, 0], return_index=True)
            bounds = np.append(first, lm.shape[0])
            scans = []
            for k in range(t_u.size):
                rows = lm[bounds[k]:bounds[k + 1]]
                ids = rows[:, 3].astype(np.int64)
                scans.append(Scan(float(t_u[k]), r, ids, rows[:, 1:3].copy(),
                                  np.column_stack([ids.astype(float), np.zeros(ids.size)])))
            add(scans, t_u.tolist(), KIND_ORDER[Scan], r)
        rm = m[rd.is_robot]
        add([Sighting(t, r, int(j), rng, b) for t, rng, b, j in rm.tolist()],
            rm[:, 0].tolist(), KIND_ORDER[Sighting], r)
        if truth and rd.groundtruth is not None:
            # up to the first pose after the robot's last datum: enough to interpolate its span
            gt = rd.groundtruth
            gt = gt[:int(np.searchsorted(gt[:, 0], rd.end_s, side="right")) + 1]
            add([TruePose(t, r, x, y, th) for t, x, y, th in gt.tolist()], gt[:, 0].tolist(),
                KIND_ORDER[TruePose], r)
    order = np.lexsort((np.asarray(robots), np.asarray(kinds), np.asarray(times)))
    n = ds.landmark_ids.size
    world = (World(ids=ds.landmark_ids.copy(), xy=ds.landmark_xy.copy(), z=np.zeros(n),
                   width=np.zeros(n)) if truth and n else None)
    return EventLog(dt_s=None, robot_ids=tuple(sorted(ds.robots)),
                    events=tuple(items[i] for i in order.tolist()), world=world,
                    source=str(ds.path), start_s={r: rd.start_s for r, rd in ds.robots.items()})
