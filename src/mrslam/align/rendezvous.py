"""Map alignment from inter-robot observations (paper section III.B, eq. 7-9, NOTES.md).

Robot 1 (self) at ``(x1, y1, phi1)`` in its map ``m`` and robot 2 (other) at ``(x2, y2, phi2)`` in
its map ``m'`` measure each other: ranges ``rho_so``, ``rho_os`` [m] and bearings
``theta_so`` (robot 2 as seen by robot 1, relative to robot 1's heading) and ``theta_os`` [rad].
With ``rho = (rho_so + rho_os) / 2``:

    Theta = wrap(phi1 + theta_so - theta_os + pi - phi2)                        (eq. 9)
    d     = p1 + rho [cos(phi1 + theta_so), sin(phi1 + theta_so)] - R(Theta) p2  (eq. 7-8)

The 3x3 covariance of ``T = (dx, dy, Theta)`` follows to first order from both poses' 3x3
covariances (e.g. the particle spread) and the four measurement noises:
``cov_T = F_z cov_z F_z^T`` with ``z`` the 10-vector of :func:`rendezvous_model`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from mrslam.align._checks import check_covariance, check_positive, check_vector
from mrslam.align.result import AlignmentResult
from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import rot, wrap_angle

#: order of the 10-vector ``z`` used by :func:`rendezvous_model` and :func:`rendezvous_jacobian`
Z_FIELDS = (
    "x1", "y1", "phi1", "x2", "y2", "phi2",
    "range_self_other", "bearing_self_other", "range_other_self", "bearing_other_self",
)


@dataclass(frozen=True)
class RendezvousObservation:
    """The two robots' measurements of each other and their noise (1-sigma).

    Attributes:
        range_self_other_m: range to the other robot measured by self [m].
        bearing_self_other_rad: bearing of the other robot measured by self, relative to self's
            heading [rad].
        range_other_self_m: range to self measured by the other robot [m].
        bearing_other_self_rad: bearing of self measured by the other robot, relative to its
            heading [rad].
        sigma_*: standard deviation of each measurement [m] / [rad].
    """

    range_self_other_m: float
    bearing_self_other_rad: float
    range_other_self_m: float
    bearing_other_self_rad: float
    sigma_range_self_other_m: float = 0.1
    sigma_bearing_self_other_rad: float = math.radians(1.0)
    sigma_range_other_self_m: float = 0.1
    sigma_bearing_other_self_rad: float = math.radians(1.0)

    def __post_init__(self) -> None:
        for name in ("range_self_other_m", "range_other_self_m"):
            check_positive(getattr(self, name), f"RendezvousObservation.{name}", allow_zero=True)
        for name in ("bearing_self_other_rad", "bearing_other_self_rad"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise InputError(
                    f"RendezvousObservation.{name}: must be a finite number, got {v!r}"
                )
        for name in ("sigma_range_self_other_m", "sigma_bearing_self_other_rad",
                     "sigma_range_other_self_m", "sigma_bearing_other_self_rad"):
            check_positive(getattr(self, name), f"RendezvousObservation.{name}", allow_zero=True)

    @property
    def noise_cov(self) -> FloatArray:
        """``(4, 4)`` diagonal covariance of ``(rho_so, theta_so, rho_os, theta_os)``."""
        return np.diag([
            self.sigma_range_self_other_m**2,
            self.sigma_bearing_self_other_rad**2,
            self.sigma_range_other_self_m**2,
            self.sigma_bearing_other_self_rad**2,
        ])


@dataclass(frozen=True, eq=False)
class Rendezvous:
    """Everything eq. 7-9 needs.

    Attributes:
        pose_self: ``(3,)`` self robot's pose ``(x1, y1, phi1)`` in its map ``m`` [m, m, rad].
        pose_other: ``(3,)`` other robot's pose ``(x2, y2, phi2)`` in its map ``m'``.
        observation: the mutual range-bearing measurements.
        pose_self_cov: ``(3, 3)`` covariance of ``pose_self`` (zero: exactly known).
        pose_other_cov: ``(3, 3)`` covariance of ``pose_other``.
    """

    pose_self: FloatArray
    pose_other: FloatArray
    observation: RendezvousObservation
    pose_self_cov: FloatArray = field(default_factory=lambda: np.zeros((3, 3)))
    pose_other_cov: FloatArray = field(default_factory=lambda: np.zeros((3, 3)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose_self", check_vector(self.pose_self, (3,), "pose_self"))
        object.__setattr__(self, "pose_other", check_vector(self.pose_other, (3,), "pose_other"))
        if not isinstance(self.observation, RendezvousObservation):
            raise InputError(
                "observation: expected RendezvousObservation, got "
                f"{type(self.observation).__name__}"
            )
        object.__setattr__(
            self, "pose_self_cov", check_covariance(self.pose_self_cov, 3, "pose_self_cov")
        )
        object.__setattr__(
            self, "pose_other_cov", check_covariance(self.pose_other_cov, 3, "pose_other_cov")
        )

    @property
    def z(self) -> FloatArray:
        """``(10,)`` the model input in :data:`Z_FIELDS` order."""
        o = self.observation
        return np.concatenate([
            self.pose_self,
            self.pose_other,
            [o.range_self_other_m, o.bearing_self_other_rad,
             o.range_other_self_m, o.bearing_other_self_rad],
        ])

    @property
    def z_cov(self) -> FloatArray:
        """``(10, 10)`` block-diagonal covariance of :attr:`z` (poses and noise independent)."""
        C = np.zeros((10, 10))
        C[:3, :3] = self.pose_self_cov
        C[3:6, 3:6] = self.pose_other_cov
        C[6:, 6:] = self.observation.noise_cov
        return C


def rendezvous_model(z: ArrayLike) -> FloatArray:
    """Eq. 7-9: ``T_m_m' = (dx, dy, Theta)`` from ``z`` (``(10,)`` or a batch ``(..., 10)``).

    ``z`` is ordered as :data:`Z_FIELDS`: ``(x1, y1, phi1, x2, y2, phi2, rho_so, theta_so,
    rho_os, theta_os)``.
    """
    v = np.asarray(z, dtype=float)
    x1, y1, phi1, x2, y2, phi2, r_so, b_so, r_os, b_os = np.moveaxis(v, -1, 0)
    rho = 0.5 * (r_so + r_os)
    Theta = wrap_angle(phi1 + b_so - b_os + np.pi - phi2)
    alpha = phi1 + b_so
    c, s = np.cos(Theta), np.sin(Theta)
    dx = x1 + rho * np.cos(alpha) - (c * x2 - s * y2)
    dy = y1 + rho * np.sin(alpha) - (s * x2 + c * y2)
    return np.stack([dx, dy, Theta], axis=-1)


def rendezvous_jacobian(z: ArrayLike) -> FloatArray:
    """``(3, 10)`` Jacobian ``F_z = d T / d z`` of :func:`rendezvous_model` at one ``z``."""
    _, _, phi1, x2, y2, phi2, r_so, b_so, r_os, b_os = np.asarray(z, dtype=float).reshape(10)
    rho = 0.5 * (r_so + r_os)
    Theta = float(wrap_angle(phi1 + b_so - b_os + np.pi - phi2))
    alpha = phi1 + b_so
    ca, sa = math.cos(alpha), math.sin(alpha)
    c, s = math.cos(Theta), math.sin(Theta)
    dRp2 = np.array([-s * x2 - c * y2, c * x2 - s * y2])  # dR/dTheta p2
    F = np.zeros((3, 10))
    F[0, 0] = 1.0
    F[1, 1] = 1.0
    # d/dphi1 and d/dtheta_so: rho u_perp(alpha) - dR/dTheta p2 ; Theta row: +1
    dd_alpha = rho * np.array([-sa, ca]) - dRp2
    F[:2, 2] = dd_alpha
    F[:2, 7] = dd_alpha
    F[2, 2] = 1.0
    F[2, 7] = 1.0
    # p2: -R(Theta)
    F[:2, 3:5] = -rot(Theta)
    # d/dphi2 and d/dtheta_os: +dR/dTheta p2 ; Theta row: -1
    F[:2, 5] = dRp2
    F[:2, 9] = dRp2
    F[2, 5] = -1.0
    F[2, 9] = -1.0
    # ranges enter through rho = mean
    F[:2, 6] = 0.5 * np.array([ca, sa])
    F[:2, 8] = 0.5 * np.array([ca, sa])
    return F


def rendezvous_transform(rendezvous: Rendezvous) -> AlignmentResult:
    """Eq. 7-9 with first-order covariance: ``T_m_m'`` from one rendezvous.

    Returns:
        ``AlignmentResult`` with ``method="inter_robot"``, ``cov = F_z cov_z F_z^T`` (3x3).

    Raises:
        InputError: ``rendezvous`` is not a :class:`Rendezvous`.
    """
    if not isinstance(rendezvous, Rendezvous):
        raise InputError(f"rendezvous: expected Rendezvous, got {type(rendezvous).__name__}")
    z = rendezvous.z
    T = rendezvous_model(z)
    F = rendezvous_jacobian(z)
    cov = F @ rendezvous.z_cov @ F.T
    rho = 0.5 * (rendezvous.observation.range_self_other_m
                 + rendezvous.observation.range_other_self_m)
    return AlignmentResult(
        T=T,
        cov=0.5 * (cov + cov.T),
        method="inter_robot",
        success=True,
        reason=f"inter-robot observation at range {rho:.2f} m (eq. 7-9)",
    )


def observe_rendezvous(
    pose_self_world: ArrayLike,
    pose_other_world: ArrayLike,
    *,
    sigma_range_m: float = 0.1,
    sigma_bearing_rad: float = math.radians(1.0),
    rng: np.random.Generator | None = None,
) -> RendezvousObservation:
    """The mutual measurements of two robots from their TRUE poses in a common world frame.

    Without ``rng`` the measurements are exact (noise-free) and carry the given sigmas as their
    stated noise; with ``rng`` Gaussian noise of those sigmas is added (bearings wrapped).

    Args:
        pose_self_world: ``(3,)`` true pose of self in the world [m, m, rad].
        pose_other_world: ``(3,)`` true pose of the other robot in the world.
        sigma_range_m: range noise (both ranges) [m].
        sigma_bearing_rad: bearing noise (both bearings) [rad].
        rng: random generator for noisy measurements, or None for exact ones.
    """
    a = check_vector(pose_self_world, (3,), "pose_self_world")
    b = check_vector(pose_other_world, (3,), "pose_other_world")
    check_positive(sigma_range_m, "sigma_range_m", allow_zero=True)
    check_positive(sigma_bearing_rad, "sigma_bearing_rad", allow_zero=True)
    delta = b[:2] - a[:2]
    rng_m = float(np.hypot(delta[0], delta[1]))
    if rng_m == 0.0:
        raise InputError("pose_other_world: the two robots are at the same position")
    b_so = float(np.arctan2(delta[1], delta[0]) - a[2])
    b_os = float(np.arctan2(-delta[1], -delta[0]) - b[2])
    r_so = r_os = rng_m
    if rng is not None:
        n = rng.standard_normal(4)
        r_so = max(0.0, r_so + sigma_range_m * float(n[0]))
        r_os = max(0.0, r_os + sigma_range_m * float(n[2]))
        b_so += sigma_bearing_rad * float(n[1])
        b_os += sigma_bearing_rad * float(n[3])
    return RendezvousObservation(
        range_self_other_m=r_so,
        bearing_self_other_rad=float(wrap_angle(b_so)),
        range_other_self_m=r_os,
        bearing_other_self_rad=float(wrap_angle(b_os)),
        sigma_range_self_other_m=sigma_range_m,
        sigma_bearing_self_other_rad=sigma_bearing_rad,
        sigma_range_other_self_m=sigma_range_m,
        sigma_bearing_other_self_rad=sigma_bearing_rad,
    )
