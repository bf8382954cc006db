"""FastSLAM 2.0 vectorised over particles, with known or unknown data association."""

from mrslam.slam.fastslam2 import FastSlam2, FilterNoise, ParticleSet, weighted_pose_stats
from mrslam.slam.resampling import (
    effective_sample_size,
    normalise_log_weights,
    systematic_resample,
)
from mrslam.slam.runner import RobotRunner, filter_noise, make_filter

__all__ = [
    "FastSlam2",
    "FilterNoise",
    "ParticleSet",
    "RobotRunner",
    "effective_sample_size",
    "filter_noise",
    "make_filter",
    "normalise_log_weights",
    "systematic_resample",
    "weighted_pose_stats",
]
