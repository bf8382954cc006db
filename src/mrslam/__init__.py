"""mrslam: networked multi-robot SLAM.

Each robot builds its own landmark map with FastSLAM 2.0 in its own frame; a leader aligns the
followers' maps (RANSAC data association or inter-robot observations), merges them with their
covariances into one global map and plans paths on it.
"""

from mrslam.errors import MrSlamError

__all__ = ["MrSlamError", "__version__"]


def __getattr__(name: str) -> str:
    """``__version__`` on first use (importlib.metadata costs more to import than mrslam)."""
    if name != "__version__":
        raise AttributeError(f"module 'mrslam' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("mrslam")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
        v = "0.0.0+unknown"
    globals()["__version__"] = v
    return v
