"""Process-wide settings read from the environment (one place)."""

from __future__ import annotations

import os
from pathlib import Path


def data_dir() -> Path:
    """The shared data folder: ``$MRSLAM_DATA``, default ``../shared/data`` from the working dir.

    When the default does not exist, the folder beside the source checkout is tried too, so the
    package works from any working directory inside the repository.
    """
    env = os.environ.get("MRSLAM_DATA")
    if env:
        return Path(env).expanduser()
    default = Path("../shared/data")
    if default.exists():
        return default
    repo_default = Path(__file__).resolve().parents[3] / "shared" / "data"
    return repo_default if repo_default.exists() else default
