"""One exception base for the whole package, with a subclass per area.

The CLI turns any :class:`MrSlamError` into a one-line message and exit code 1; anything else is a
bug and keeps its traceback.
"""

from __future__ import annotations


class MrSlamError(Exception):
    """Base of every error mrslam raises on purpose (bad input, impossible requests)."""


class ConfigError(MrSlamError):
    """A scenario or experiment file is missing, malformed or fails validation.

    The message names the file, the field and the problem.
    """

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        self.source = source
        self.field = field
        parts = []
        if source:
            parts.append(str(source))
        if field:
            parts.append(f"field '{field}'")
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class DataError(MrSlamError):
    """A data file (CSV, dataset, stored map) cannot be read or holds invalid values."""


class InputError(MrSlamError, ValueError):
    """A library function got arguments of the wrong shape, type or value."""


class AlignmentError(MrSlamError):
    """Two maps cannot be aligned (too few landmarks, no admissible pair, bad covariances)."""


class MergeError(MrSlamError):
    """Maps cannot be merged."""


class PlanningError(MrSlamError):
    """No path can be planned (goal inside an obstacle, enclosed, out of bounds)."""


class NetworkError(MrSlamError):
    """A team message is malformed, unauthenticated or cannot be delivered."""


class OutputError(MrSlamError, OSError):
    """A result cannot be written (folder not writable, a file in the way, disk full)."""
