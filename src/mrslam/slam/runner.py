"""Replay one robot's control and scan stream through its estimator and record its estimates.

The estimator is any :class:`~mrslam.slam.estimator.Estimator` (``filter.estimator``:
FastSLAM 2.0, the smoother or a registered one); :func:`make_filter` builds it,
:class:`RobotRunner` steps it and :func:`estimator_map` gives the map it hands over.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from mrslam.arrays import FloatArray
from mrslam.config import (
    FilterConfig,
    MapCombineConfig,
    SensorConfig,
    SmootherConfig,
    VehicleConfig,
)
from mrslam.maps import LandmarkMap
from mrslam.slam.estimator import Estimator, EstimatorSpec, make_estimator
from mrslam.slam.models import FilterNoise


class Scan(Protocol):
    @property
    def ids(self) -> NDArray[np.int64]: ...
    @property
    def z(self) -> FloatArray: ...
    @property
    def signatures(self) -> FloatArray: ...


class RobotStream(Protocol):
    """What a filter needs of a robot's log (``mrslam.sim.RobotLog`` is one)."""

    @property
    def robot_id(self) -> int: ...
    @property
    def dt_s(self) -> float: ...
    @property
    def controls(self) -> FloatArray: ...
    @property
    def obs_steps(self) -> NDArray[np.int64]: ...
    @property
    def scans(self) -> Sequence[Scan]: ...


def filter_noise(vehicle: VehicleConfig, sensor: SensorConfig,
                 inflation: float = 1.0) -> FilterNoise:
    """The filter's noise models from the vehicle and sensor settings.

    ``inflation`` scales the standard deviations.
    """
    k2 = inflation * inflation
    return FilterNoise(
        motion_cov=np.diag([vehicle.sigma_speed_mps**2, vehicle.sigma_steer_rad**2]) * k2,
        range_bearing_cov=np.diag([sensor.sigma_range_m**2, sensor.sigma_bearing_rad**2]) * k2,
        wheelbase_m=vehicle.wheelbase_m,
        signature_cov=np.diag([max(sensor.sigma_width_m, 1e-3) ** 2,
                               max(sensor.sigma_z_m, 1e-3) ** 2]) * k2,
    )


def make_filter(cfg: FilterConfig, vehicle: VehicleConfig, sensor: SensorConfig,
                rng: np.random.Generator, smoother: SmootherConfig | None = None
                ) -> Estimator:
    """The estimator of ``cfg.estimator`` (:func:`~mrslam.slam.estimator.make_estimator`) with
    the noise models of a simulated robot's vehicle and sensor and the ``[smoother]`` settings
    (``smoother``; defaults if None)."""
    noise = filter_noise(vehicle, sensor, cfg.noise_inflation)
    return make_estimator(EstimatorSpec(filter=cfg, smoother=smoother or SmootherConfig(),
                                        noise=noise, rng=rng))


def estimator_map(est: Estimator, map_cfg: MapCombineConfig, robot_id: int) -> LandmarkMap:
    """The map a robot hands to alignment, merging and planning (:meth:`Estimator.handoff_map`:
    FastSLAM's combined particle maps, the smoother's marginals)."""
    return est.handoff_map(map_cfg, robot_id)


@dataclass
class RobotRunner:
    """Steps a filter through a robot's stream, one control step at a time.

    Records the weighted-mean pose after every control step and, after every scan, the pose
    covariance of the particle set (for the NEES).
    """

    stream: RobotStream
    slam: Estimator
    step_index: int = 0
    _scan_index: int = 0

    def __post_init__(self) -> None:
        T = self.stream.controls.shape[0]
        self.est_pose = np.zeros((T + 1, 3))
        S = len(self.stream.obs_steps)
        self.scan_pose = np.zeros((S, 3))
        self.scan_cov = np.zeros((S, 3, 3))
        self.est_pose[0] = self.slam.pose_mean()
        self.update_time_s = 0.0
        self.predict_time_s = 0.0

    @property
    def done(self) -> bool:
        return self.step_index >= self.stream.controls.shape[0]

    def step(self) -> bool:
        """Advance one control step (and the scan after it, if any). Returns True after a scan."""
        t = self.step_index
        V, G = self.stream.controls[t]
        t0 = time.perf_counter()
        self.slam.predict(float(V), float(G), self.stream.dt_s)
        t1 = time.perf_counter()
        self.predict_time_s += t1 - t0
        self.step_index = t + 1
        scanned = False
        obs = self.stream.obs_steps
        if self._scan_index < len(obs) and obs[self._scan_index] == self.step_index:
            scan = self.stream.scans[self._scan_index]
            self.slam.update(scan.z, scan.signatures, scan.ids)
            mean, cov = self.slam.pose_estimate()
            self.scan_pose[self._scan_index] = mean
            self.scan_cov[self._scan_index] = cov
            self._scan_index += 1
            self.est_pose[self.step_index] = mean
            self.update_time_s += time.perf_counter() - t1
            scanned = True
        else:
            # (FastSLAM defers and composes control steps until the next scan)
            self.est_pose[self.step_index] = self.slam.pose_mean()
        return scanned

    def run(self, until_step: int | None = None,
            progress: Callable[[int], None] | None = None) -> None:
        """Step until ``until_step`` (default: the end); ``progress(n)`` reports steps done."""
        end = self.stream.controls.shape[0] if until_step is None else min(
            until_step, self.stream.controls.shape[0])
        chunk = 500
        while self.step_index < end:
            self.step()
            if progress is not None and self.step_index % chunk == 0:
                progress(chunk)
        if progress is not None:
            progress(self.step_index % chunk)
