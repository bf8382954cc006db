"""``mrslam log check DIR``: a CSV mission log validated (:func:`~mrslam.io.csvlog.read_log`, whose
errors name the file, row and column) and summarised for a user to sanity-check: the robots,
each stream's span, rate and gaps, the units, the association the measurements allow and what
the truth allows to score."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mrslam.events import EventLog, Odometry, Scan, Sighting, TruePose
from mrslam.io.csvlog import read_gps, read_log

#: a stream's silence longer than this many times its median period is reported as a gap
GAP_FACTOR = 10.0
#: ... and at least this long [s]
MIN_GAP_S = 1.0


@dataclass(frozen=True)
class StreamSummary:
    """One robot's stream of one kind: ``n`` rows from ``first_s`` to ``last_s`` (times from the
    log's start), its median rate [Hz] and its gaps ``(start, end)`` [s from the log's start]."""

    name: str
    n: int
    first_s: float
    last_s: float
    rate_hz: float
    gaps_s: list[tuple[float, float]] = field(default_factory=list)

    def line(self) -> str:
        if self.n == 0:
            return f"{self.name}: none"
        rate = f"{self.rate_hz:.3g} Hz" if np.isfinite(self.rate_hz) else "one row"
        gaps = (f"; {len(self.gaps_s)} gap(s), longest {max(b - a for a, b in self.gaps_s):.2f} s "
                f"(first at {self.gaps_s[0][0]:.2f} s)" if self.gaps_s else "; no gaps")
        return (f"{self.name}: {self.n} rows, {self.first_s:.3f} .. {self.last_s:.3f} s, "
                f"{rate}{gaps}")


def _stream(name: str, times: list[float], t0: float, ends: list[float] | None = None
            ) -> StreamSummary:
    t = np.asarray(times, dtype=float)
    if t.size == 0:
        return StreamSummary(name, 0, float("nan"), float("nan"), float("nan"))
    order = np.argsort(t, kind="stable")
    t = t[order]
    e = t if ends is None else np.asarray(ends, dtype=float)[order]
    d = np.diff(np.unique(t))
    period = float(np.median(d)) if d.size else float("nan")
    silent = t[1:] - e[:-1]
    limit = max(MIN_GAP_S, GAP_FACTOR * period) if np.isfinite(period) else np.inf
    gaps = [(float(e[i] - t0), float(t[i + 1] - t0)) for i in np.flatnonzero(silent > limit)]
    return StreamSummary(name, int(t.size), float(t[0] - t0), float(e[-1] - t0),
                         1.0 / period if np.isfinite(period) and period > 0 else float("nan"),
                         gaps)


def association_kind(stream: EventLog) -> str:
    """What the landmark measurements allow: known association (every one labelled), unknown by
    signature, unknown by geometry alone (no label, no signature), or a mix."""
    scans = [e for e in stream if isinstance(e, Scan)]
    n = sum(e.ids.size for e in scans)
    if n == 0:
        return "no landmark measurements"
    labelled = sum(int(np.sum(e.ids >= 0)) for e in scans)
    signed = sum(int(np.sum(np.any(e.signatures != 0, axis=1))) for e in scans)
    if labelled == n:
        return (f"known: all {n} measurements labelled (association = 'known'; also runs "
                "'unknown', the labels then only score)")
    tail = ("by signature" if signed else "by geometry alone (no signature: RANSAC on positions)")
    return (f"unknown: {labelled} of {n} measurements labelled, {signed} with a signature; "
            f"runs with association = 'unknown' (FastSLAM 2.0 or the smoother), matched {tail}")


def check_log(folder: str | Path) -> list[str]:
    """Read and validate the log at ``folder`` and return its summary, line by line.

    Raises:
        DataError: the first problem, naming the file, row and column.
    """
    folder = Path(folder)
    stream = read_log(folder)
    gps = read_gps(folder, stream.robot_ids)
    models = sorted({e.model for e in stream if isinstance(e, Odometry)})
    starts = stream.starts()
    t0 = min(starts.values())
    rate = "fixed rate, dt_s " + repr(stream.dt_s) if stream.dt_s is not None else "variable rate"
    out = [f"{folder}: a valid mrslam-log-1 log, {', '.join(models)} odometry ({rate})",
           f"clock: times below are seconds from {t0!r} s (the earliest robot's first odometry "
           "row); units metres, seconds, radians (bearings checked within [-pi, pi])",
           f"robots: {', '.join(str(r) for r in stream.robot_ids)}"]
    truth: dict[int, list[TruePose]] = {}
    for e in stream:
        if isinstance(e, TruePose):
            truth.setdefault(e.robot_id, []).append(e)
    for r in stream.robot_ids:
        odo = [e for e in stream if isinstance(e, Odometry) and e.robot_id == r]
        scans = [e for e in stream if isinstance(e, Scan) and e.robot_id == r]
        sights = [e for e in stream if isinstance(e, Sighting) and e.observer_id == r]
        span = odo[-1].t_s + odo[-1].dt_s - odo[0].t_s if odo else 0.0
        out.append(f"robot {r}: {span:.2f} s of odometry from {starts[r] - t0:.3f} s")
        out.append("  " + _stream("odometry", [e.t_s for e in odo], t0,
                                  [e.t_s + e.dt_s for e in odo]).line())
        n_meas = sum(e.ids.size for e in scans)
        out.append("  " + _stream("scans", [e.t_s for e in scans], t0).line()
                   + f"; {n_meas} landmark measurements")
        seen = sorted({e.observed_id for e in sights})
        out.append("  " + _stream("sightings", [e.t_s for e in sights], t0).line()
                   + (f" (of robots {seen})" if seen else ""))
        out.append("  " + _truth_line(truth.get(r, []), starts[r], odo, t0))
        if r in gps:
            g = gps[r]
            out.append("  " + _stream("gps", g.t_s.tolist(), t0).line()
                       + f"; {int(np.sum(g.jump))} jump(s) flagged")
    out.append(f"association: {association_kind(stream)}")
    out.append("score: " + "; ".join(_scores(stream, truth, gps)))
    return out


def _truth_line(poses: list[TruePose], start: float, odo: list[Odometry], t0: float) -> str:
    from mrslam.scoring.truth import TRUTH_GAP_S

    s = _stream("true poses", [p.t_s for p in poses], t0)
    if not poses or not odo:
        return s.line()
    t = np.array([p.t_s for p in poses])
    end = odo[-1].t_s + odo[-1].dt_s
    notes = []
    if t[0] > start + 1e-3:
        notes.append(f"start {t[0] - start:.3f} s after the robot's first odometry row (its "
                     "frame's origin: errors in its own frame and true transforms not scored)")
    if t[-1] < end - 1e-3:  # a millisecond: the odometry's own rounding
        notes.append(f"end {end - t[-1]:.3f} s before its odometry does")
    big = int(np.sum(np.diff(t) > TRUTH_GAP_S))
    if big:
        notes.append(f"{big} gap(s) over {TRUTH_GAP_S:g} s (not interpolated across)")
    return s.line() + ("; " + "; ".join(notes) if notes else "; cover the whole run")


def _scores(stream: EventLog, truth: dict[int, list[TruePose]], gps: Mapping[int, object]
            ) -> list[str]:
    out = []
    if stream.world is not None:
        out.append(f"maps against {len(stream.world.ids)} true landmarks (aligned RMSE, NEES, "
                   "duplicates; under unknown association the estimated landmarks are matched to "
                   "them through the measurements' labels, so an unlabelled log's are not)")
    else:
        out.append("no map errors (landmarks_truth.csv absent)")
    with_t = [r for r in stream.robot_ids if r in truth]
    if with_t:
        out.append(f"trajectories (ATE) of robot(s) {with_t}")
    with_g = [r for r in stream.robot_ids if r in gps and r not in truth]
    if with_g:
        out.append(f"trajectories of robot(s) {with_g} against GPS positions after an SE(2) fit")
    lack = [r for r in stream.robot_ids if r not in truth and r not in gps]
    if lack:
        out.append(f"no trajectory errors for robot(s) {lack} (groundtruth.csv or gps.csv)")
    return out


__all__ = ["GAP_FACTOR", "MIN_GAP_S", "StreamSummary", "association_kind", "check_log"]
