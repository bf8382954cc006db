"""Real-data sources by name: each turns a folder into the mission's event stream
(:mod:`mrslam.events`) and the truth it has for scoring
(:class:`~mrslam.scoring.truth.SourceTruth`).

A real-data mission file's ``[source]`` names one (``kind``); ``mrslam mrclam PATH`` picks
``csv`` for a folder with ``meta.csv`` and ``mrclam`` otherwise. A new dataset is a loader and one
registration line::

    register_source("victoria_park", _victoria_park)

where ``_victoria_park(path, cfg)`` returns ``(stream, truth)``; every run after that is the
same (:func:`run_source`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mrslam.config import RealDataConfig
from mrslam.errors import InputError
from mrslam.events import EventLog
from mrslam.experiments.mrclam import dataset_stream, log_stream
from mrslam.scoring.truth import SourceTruth
from mrslam.team.event_mission import run_stream
from mrslam.team.result import MissionRun

#: a source: ``load(folder, settings) -> (event stream, its truth)``
SourceLoader = Callable[[Path, RealDataConfig], tuple[EventLog, SourceTruth]]

SOURCES: dict[str, SourceLoader] = {}


def register_source(name: str, loader: SourceLoader) -> None:
    """Make ``[source] kind = name`` read folders with ``loader``."""
    if not name.isidentifier() or name == "sim":
        raise InputError(f"source name {name!r}: letters, digits and underscores, not 'sim'")
    SOURCES[name] = loader


def check_source(kind: str, field: str = "source.kind") -> None:
    """Raise :class:`~mrslam.errors.InputError` naming ``field`` if no source has ``kind``."""
    if kind not in SOURCES:
        raise InputError(f"{field}: unknown source {kind!r}; registered: "
                         f"{', '.join(sorted(SOURCES))} (or 'sim' for a simulated scenario)")


def open_source(kind: str, path: Path, cfg: RealDataConfig) -> tuple[EventLog, SourceTruth]:
    """The stream and truth of source ``kind`` on ``path``, selected by ``cfg``."""
    check_source(kind)
    return SOURCES[kind](Path(path), cfg)


def run_source(kind: str, path: Path, cfg: RealDataConfig,
               progress: Callable[[int], None] | None = None,
               opened: tuple[EventLog, SourceTruth] | None = None) -> MissionRun:
    """Run a real-data mission on a source (``opened``: its stream and truth, if already read)."""
    stream, truth = opened if opened is not None else open_source(kind, path, cfg)
    return run_stream(stream, truth, cfg, progress)


def _mrclam(path: Path, cfg: RealDataConfig) -> tuple[EventLog, SourceTruth]:
    from mrslam.io.mrclam import load_mrclam

    return dataset_stream(load_mrclam(path, list(cfg.robots)), cfg)


def _csv(path: Path, cfg: RealDataConfig) -> tuple[EventLog, SourceTruth]:
    from mrslam.io.csvlog import read_log

    return log_stream(read_log(path), cfg)


def _victoria_park(path: Path, cfg: RealDataConfig) -> tuple[EventLog, SourceTruth]:
    from mrslam.experiments.victoria_park import victoria_park_source

    return victoria_park_source(path, cfg)


register_source("mrclam", _mrclam)
register_source("csv", _csv)
register_source("victoria_park", _victoria_park)


__all__ = ["SOURCES", "SourceLoader", "check_source", "open_source", "register_source",
           "run_source"]
