"""What a robot's estimator must do, and the one factory that builds it.

Every robot runs one estimator in its own frame (the frame in which its start pose is the
origin). The mission drives it through :class:`Estimator`, a ``Protocol``: controls in the
robot's motion model (:mod:`mrslam.motion`), landmark scans, and, when the robot meets the leader,
the map and pose it hands over. Nothing outside this module asks which estimator it is.

Built in: ``"fastslam"`` (FastSLAM 2.0, :class:`~mrslam.slam.fastslam2.FastSlam2`) and
``"smoother"`` (iSAM2, :class:`~mrslam.slam.smoother.Smoother`). A new estimator is a class with
these methods plus one registration line::

    register_estimator("dead_reckoning", lambda spec: DeadReckoning(spec.noise))

after which ``filter.estimator = "dead_reckoning"`` in a scenario (or ``estimator`` in a
real-data mission file) runs it (the README's "Layout" shows a whole one).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.config import FilterConfig, MapCombineConfig, SmootherConfig
from mrslam.errors import InputError
from mrslam.maps import LandmarkMap
from mrslam.slam.models import FilterNoise


class Estimator(Protocol):
    """One robot's SLAM estimator, in the robot's own frame.

    Shapes and units: poses ``(3,)`` (x [m], y [m], heading [rad]), pose covariances
    ``(3, 3)``; a scan is ``K`` range [m] / bearing [rad] measurements ``(K, 2)`` with their
    signatures ``(K, 2)`` (width [m], height [m]) and landmark ids ``(K,)`` (``-1``: unknown).
    """

    @property
    def tags_are_ids(self) -> bool:
        """Whether the map's landmark ids are the true ids (known association)."""
        ...

    def predict(self, speed_mps: float, steer_rad: float, dt_s: float) -> None:
        """One control of the bicycle model (:mod:`mrslam.motion.bicycle`) held ``dt_s``."""
        ...

    def predict_increment(self, delta: FloatArray, cov: FloatArray) -> None:
        """A motion in any motion model, already composed: the body-frame increment ``(3,)``
        from the current pose and its covariance ``(3, 3)`` (what
        :meth:`~mrslam.motion.MotionModel.increment` gives for a run of control samples)."""
        ...

    def update(self, z_range_bearing: ArrayLike, signatures: ArrayLike | None = None,
               ids: ArrayLike | None = None) -> object:
        """One landmark scan."""
        ...

    def pose_mean(self) -> FloatArray:
        """The current pose estimate, cheaply (every control step records it)."""
        ...

    def pose_estimate(self) -> tuple[FloatArray, FloatArray]:
        """The current pose and its covariance (after every scan; the pose NEES uses it)."""
        ...

    def pose_samples(self) -> FloatArray:
        """Poses ``(N, 3)`` that picture the pose uncertainty (a particle filter's particles;
        the mean alone for others), for live views."""
        ...

    def handoff_map(self, combine: MapCombineConfig, robot_id: int) -> LandmarkMap:
        """The map the robot sends to the leader (and plans on): means, covariances,
        signatures, counts, in its frame; ``combine`` says how a particle filter makes one map
        of many."""
        ...

    def handoff_pose(self, combine: MapCombineConfig) -> tuple[FloatArray, FloatArray]:
        """The pose and covariance that belong to :meth:`handoff_map`."""
        ...

    def counters(self) -> Mapping[str, int]:
        """The estimator's own counts for the metrics (e.g. ``resamples``, ``keyframes``)."""
        ...


@dataclass(frozen=True, eq=False)
class EstimatorSpec:
    """What a factory gets: the ``[filter]`` and ``[smoother]`` settings, the noise models and
    the robot's own generator (every random draw comes from it)."""

    filter: FilterConfig
    smoother: SmootherConfig
    noise: FilterNoise
    rng: np.random.Generator


EstimatorFactory = Callable[[EstimatorSpec], Estimator]

ESTIMATORS: dict[str, EstimatorFactory] = {}


def register_estimator(name: str, factory: EstimatorFactory) -> None:
    """Make ``filter.estimator = name`` build ``factory(spec)``."""
    if not name.isidentifier():
        raise InputError(f"estimator name {name!r}: use letters, digits and underscores")
    ESTIMATORS[name] = factory


def estimator_names() -> tuple[str, ...]:
    return tuple(sorted(ESTIMATORS))


def check_estimator(name: str, field: str = "filter.estimator") -> None:
    """Raise :class:`~mrslam.errors.InputError` naming ``field`` if no estimator has ``name``."""
    if name not in ESTIMATORS:
        raise InputError(f"{field}: unknown estimator {name!r}; registered: "
                         f"{', '.join(estimator_names())}")


def make_estimator(spec: EstimatorSpec) -> Estimator:
    """The estimator ``spec.filter.estimator`` names, built from the spec: the one factory."""
    check_estimator(spec.filter.estimator)
    return ESTIMATORS[spec.filter.estimator](spec)


def _fastslam(spec: EstimatorSpec) -> Estimator:
    from mrslam.slam.fastslam2 import FastSlam2

    f = spec.filter
    return FastSlam2(n_particles=f.particles, noise=spec.noise, rng=spec.rng,
                     association=f.association, resample_threshold=f.resample_threshold,
                     gate_reject=f.gate_reject, gate_augment=f.gate_augment,
                     loop_closure_radius_m=f.loop_closure_radius_m,
                     signature_gate=f.signature_gate,
                     known_gate_probability=f.known_gate_probability, compiled=f.compiled,
                     weighting=f.weighting, drop_misses=f.drop_misses,
                     view_range_m=f.view_range_m,
                     view_half_angle_rad=math.radians(f.view_half_angle_deg))


def _smoother(spec: EstimatorSpec) -> Estimator:
    from mrslam.slam.smoother import Smoother

    return Smoother(noise=spec.noise, association=spec.filter.association,
                    settings=spec.smoother,
                    loop_closure_radius_m=spec.filter.loop_closure_radius_m,
                    signature_gate=spec.filter.signature_gate)


register_estimator("fastslam", _fastslam)
register_estimator("smoother", _smoother)


__all__ = [
    "ESTIMATORS",
    "Estimator",
    "EstimatorFactory",
    "EstimatorSpec",
    "check_estimator",
    "estimator_names",
    "make_estimator",
    "register_estimator",
]
