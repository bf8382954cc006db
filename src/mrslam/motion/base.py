"""The motion-model interface: the :class:`MotionModel` protocol and the motion-model registry.

A motion model moves a pose ``(x [m], y [m], phi [rad])`` by two controls ``(u0, u1)`` held
for a step of ``dt [s]``: ``(V [m/s], G [rad])`` for the bicycle
(:mod:`mrslam.motion.bicycle`), ``(v [m/s], w [rad/s])`` for the unicycle
(:mod:`mrslam.motion.unicycle`). The pose is that of the point the range-bearing sensor measures
from (the unicycle's sensor, which may sit ahead of / beside the point its odometry refers to;
the Ackermann car's laser), with the vehicle's heading. What the estimators consume:

- FastSLAM's prediction and the smoother's odometry factors: :meth:`MotionModel.increment`, a
  run of ``K`` control samples composed exactly into one increment in the robot's frame at the
  start of the run, with its ``3x3`` covariance (the control noise propagated, as ``K`` EKF
  predictions started at zero covariance would);
- one EKF prediction step (the smoother's bicycle factors): :meth:`MotionModel.f` and its
  Jacobians :meth:`MotionModel.F_x`, :meth:`MotionModel.F_u`,
  ``P' = F_x P F_x^T + F_u motion_cov F_u^T``.

This package sits at the bottom of the library: it imports NumPy, :mod:`mrslam.geometry` and
:mod:`mrslam.errors` only.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle


@runtime_checkable
class MotionModel(Protocol):
    """A motion model with two controls ``(u0, u1)`` (see the module docstring).

    Poses are ``(3,)`` or batches ``(..., 3)``; ``f``, ``F_x`` and ``F_u`` take the controls of
    one step, ``increment`` those of ``K`` consecutive steps as ``(K,)`` arrays (or scalars for
    one step).
    """

    #: registry name ("bicycle", "unicycle")
    name: str

    def f(self, pose: ArrayLike, u0: float, u1: float, dt_s: float, /) -> FloatArray:
        """The pose ``(..., 3)`` after one step (heading wrapped to ``[-pi, pi)``)."""
        ...

    def F_x(self, pose: ArrayLike, u0: float, u1: float, dt_s: float, /) -> FloatArray:
        """Jacobian ``(..., 3, 3)`` of :meth:`f` with respect to the pose."""
        ...

    def F_u(self, pose: ArrayLike, u0: float, u1: float, dt_s: float, /) -> FloatArray:
        """Jacobian ``(..., 3, 2)`` of :meth:`f` with respect to the controls."""
        ...

    def increment(self, u0: ArrayLike, u1: ArrayLike, dt_s: ArrayLike, motion_cov: ArrayLike,
                  /) -> tuple[FloatArray, FloatArray]:
        """``K`` steps composed into one increment: ``delta`` ``(3,)``, the end pose in the
        frame of the start pose, and its covariance ``(3, 3)`` for independent control noise
        ``motion_cov`` ``(2, 2)`` (the covariance of ``(u0, u1)``) at every step."""
        ...


#: builds a model from its parameters (the bicycle's ``wheelbase_m``, the unicycle's sensor
#: offset ``sensor_ahead_m`` / ``sensor_left_m``, the Ackermann car's geometry)
MotionModelFactory = Callable[..., MotionModel]
#: registry name -> factory (filled by :mod:`mrslam.motion`)
MOTION_MODELS: dict[str, MotionModelFactory] = {}


def register_motion_model(name: str, factory: MotionModelFactory) -> None:
    """Make ``motion_model(name, ...)`` build a model with ``factory(...)`` (replaces an old
    entry)."""
    if not name or not name.strip():
        raise InputError("register_motion_model: the name must not be empty")
    MOTION_MODELS[name] = factory


def available_motion_models() -> tuple[str, ...]:
    """Names accepted by :func:`motion_model`, sorted."""
    return tuple(sorted(MOTION_MODELS))


def motion_model(name: str, **params: Any) -> MotionModel:
    """A motion model by registry name, e.g. ``motion_model("bicycle", wheelbase_m=4.0)`` or
    ``motion_model("unicycle")``."""
    try:
        factory = MOTION_MODELS[name]
    except KeyError:
        raise InputError(f"unknown motion model '{name}'; available: "
                         f"{', '.join(available_motion_models())}") from None
    try:
        return factory(**params)
    except TypeError as e:  # a missing or unknown parameter
        raise InputError(f"motion model '{name}': {e}") from None


# ---------------------------------------------------------------------- a body-frame step
# A model whose step is an increment ``u = (dx, dy, dtheta)`` in the robot's frame with
# Jacobian ``B = du/d(controls)`` (the Ackermann car, the unicycle with an offset sensor) moves
# a pose and differentiates the move the same way: these three.
def body_step_f(pose: FloatArray, u: FloatArray) -> FloatArray:
    """``pose (+) u`` ``(..., 3)``, the heading wrapped; poses broadcast against steps."""
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    out = np.empty(np.broadcast_shapes(pose.shape[:-1], u.shape[:-1]) + (3,))
    out[..., 0] = pose[..., 0] + c * u[..., 0] - s * u[..., 1]
    out[..., 1] = pose[..., 1] + s * u[..., 0] + c * u[..., 1]
    out[..., 2] = wrap_angle(pose[..., 2] + u[..., 2])
    return out


def body_step_F_x(pose: FloatArray, u: FloatArray) -> FloatArray:
    """Jacobian ``(..., 3, 3)`` of :func:`body_step_f` by the pose: the identity plus the
    heading column ``(-(y' - y), x' - x, 1)``."""
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    J = np.zeros(np.broadcast_shapes(pose.shape[:-1], u.shape[:-1]) + (3, 3))
    J[..., 0, 0] = J[..., 1, 1] = J[..., 2, 2] = 1.0
    J[..., 0, 2] = -(s * u[..., 0] + c * u[..., 1])
    J[..., 1, 2] = c * u[..., 0] - s * u[..., 1]
    return J


def body_step_F_u(pose: FloatArray, B: FloatArray) -> FloatArray:
    """Jacobian ``(..., 3, 2)`` of :func:`body_step_f` by the controls: the body-frame ``B``
    with its position rows rotated by the heading."""
    shape = np.broadcast_shapes(pose.shape[:-1], B.shape[:-2])
    c = np.broadcast_to(np.cos(pose[..., 2]), shape)[..., None]
    s = np.broadcast_to(np.sin(pose[..., 2]), shape)[..., None]
    B = np.broadcast_to(B, shape + (3, 2))
    J = np.empty(shape + (3, 2))
    J[..., 0, :] = c * B[..., 0, :] - s * B[..., 1, :]
    J[..., 1, :] = s * B[..., 0, :] + c * B[..., 1, :]
    J[..., 2, :] = B[..., 2, :]
    return J
