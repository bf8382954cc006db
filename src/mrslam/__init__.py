"""mrslam: networked multi-robot SLAM.

Each robot builds its own landmark map with FastSLAM 2.0 in its own frame; a leader aligns the
followers' maps (RANSAC data association or inter-robot observations), merges them with their
covariances into one global map and plans paths on it.
"""

from importlib.metadata import PackageNotFoundError, version

from mrslam.errors import MrSlamError

try:
    __version__ = version("mrslam")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0+unknown"

__all__ = ["MrSlamError", "__version__"]
