"""FastSLAM 2.0 vectorised over particles (known or unknown data association), and the GTSAM
smoother (known association, or unknown by nearest neighbour on its marginals)."""

from mrslam.slam.estimator import (
    ESTIMATORS,
    Estimator,
    EstimatorSpec,
    make_estimator,
    register_estimator,
)
from mrslam.slam.fastslam2 import FastSlam2, weighted_pose_stats
from mrslam.slam.models import FilterNoise
from mrslam.slam.particles import ParticleSet
from mrslam.slam.resampling import (
    effective_sample_size,
    normalise_log_weights,
    systematic_resample,
)
from mrslam.slam.runner import RobotRunner, estimator_map, filter_noise, make_filter
from mrslam.slam.smoother import Smoother

__all__ = [
    "ESTIMATORS",
    "Estimator",
    "EstimatorSpec",
    "FastSlam2",
    "FilterNoise",
    "ParticleSet",
    "RobotRunner",
    "Smoother",
    "effective_sample_size",
    "estimator_map",
    "filter_noise",
    "make_estimator",
    "make_filter",
    "normalise_log_weights",
    "register_estimator",
    "systematic_resample",
    "weighted_pose_stats",
]
