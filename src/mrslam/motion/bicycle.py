"""Bailey's bicycle (kinematic steering) motion model.

State ``(x [m], y [m], phi [rad])``; controls speed ``V [m/s]`` and steering angle ``G [rad]``
relative to the heading; wheelbase ``WB [m]``. One step of length ``dt [s]``::

    x'   = x + V dt cos(G + phi)
    y'   = y + V dt sin(G + phi)
    phi' = phi + V dt sin(G) / WB

:func:`f`, :func:`F_x` and :func:`F_u` are the model and its Jacobians (the EKF prediction
``P' = F_x P F_x^T + F_u motion_cov F_u^T``); :func:`predict_true` is the scalar step the
simulator and the planners drive with; :func:`bicycle_increment` composes a run of steps into one
increment in the robot's frame with its covariance (FastSLAM's prediction).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle, wrap_angle_scalar


def f(pose: ArrayLike, speed_mps: ArrayLike, steer_rad: ArrayLike, wheelbase_m: float,
      dt_s: float) -> NDArray[np.float64]:
    """Motion model, one pose ``(3,)`` or a batch ``(M, 3)``; controls broadcast."""
    x = np.asarray(pose, dtype=float)
    V = np.asarray(speed_mps, dtype=float)
    G = np.asarray(steer_rad, dtype=float)
    a = G + x[..., 2]
    out = np.empty(np.broadcast_shapes(x.shape[:-1], V.shape, G.shape) + (3,))
    out[..., 0] = x[..., 0] + V * dt_s * np.cos(a)
    out[..., 1] = x[..., 1] + V * dt_s * np.sin(a)
    out[..., 2] = wrap_angle(x[..., 2] + V * dt_s * np.sin(G) / wheelbase_m)
    return out


def F_x(pose: ArrayLike, speed_mps: float, steer_rad: float, dt_s: float) -> NDArray[np.float64]:
    """Jacobian of :func:`f` with respect to the pose, ``(..., 3, 3)``."""
    x = np.asarray(pose, dtype=float)
    a = steer_rad + x[..., 2]
    J = np.zeros(x.shape[:-1] + (3, 3))
    J[..., 0, 0] = 1.0
    J[..., 1, 1] = 1.0
    J[..., 2, 2] = 1.0
    J[..., 0, 2] = -speed_mps * dt_s * np.sin(a)
    J[..., 1, 2] = speed_mps * dt_s * np.cos(a)
    return J


def F_u(pose: ArrayLike, speed_mps: float, steer_rad: float, wheelbase_m: float,
        dt_s: float) -> NDArray[np.float64]:
    """Jacobian of :func:`f` with respect to the controls ``(V, G)``, ``(..., 3, 2)``."""
    x = np.asarray(pose, dtype=float)
    a = steer_rad + x[..., 2]
    J = np.zeros(x.shape[:-1] + (3, 2))
    J[..., 0, 0] = dt_s * np.cos(a)
    J[..., 0, 1] = -speed_mps * dt_s * np.sin(a)
    J[..., 1, 0] = dt_s * np.sin(a)
    J[..., 1, 1] = speed_mps * dt_s * np.cos(a)
    J[..., 2, 0] = dt_s * math.sin(steer_rad) / wheelbase_m
    J[..., 2, 1] = speed_mps * dt_s * math.cos(steer_rad) / wheelbase_m
    return J


def predict_true(pose: tuple[float, float, float], speed_mps: float, steer_rad: float,
                 wheelbase_m: float, dt_s: float) -> tuple[float, float, float]:
    """Scalar fast path of :func:`f` for the true vehicle (Bailey's ``vehicle_model``)."""
    x, y, phi = pose
    a = steer_rad + phi
    d = speed_mps * dt_s
    phi_new = phi + d * math.sin(steer_rad) / wheelbase_m
    phi_new = wrap_angle_scalar(phi_new)
    return (x + d * math.cos(a), y + d * math.sin(a), phi_new)


def compose_step(delta: tuple[float, float, float], speed_mps: float, steer_rad: float,
                 dt_s: float, wheelbase_m: float) -> tuple[float, float, float]:
    """The body-frame increment ``delta`` ``(x, y, phi)`` followed by one step ``(V, G, dt)``,
    in scalar arithmetic: the mean of :func:`bicycle_increment` built up step by step (equal to
    it up to rounding; no covariance)."""
    x, y, th = delta
    d = speed_mps * dt_s
    c, s_ = math.cos(th), math.sin(th)
    bx, by = d * math.cos(steer_rad), d * math.sin(steer_rad)
    return (x + c * bx - s_ * by, y + s_ * bx + c * by,
            th + d * math.sin(steer_rad) / wheelbase_m)


#: up to this many pending control steps are composed in scalar arithmetic (NumPy's per-call
#: cost dominates short arrays)
_SCALAR_STEPS = 24


def _bicycle_increment_scalar(steps: Sequence[tuple[float, float, float]],
                              motion_cov: FloatArray, wheelbase_m: float
                              ) -> tuple[FloatArray, FloatArray]:
    """:func:`bicycle_increment` of the steps ``(V, G, dt)``, in scalar arithmetic (the same
    formulas, step by step)."""
    q00, q01 = float(motion_cov[0, 0]), float(motion_cov[0, 1])
    q10, q11 = float(motion_cov[1, 0]), float(motion_cov[1, 1])
    rows = []
    heading = x = y = 0.0
    for V, G, dt in steps:
        d = V * dt
        cG, sG = math.cos(G), math.sin(G)
        dphi = d * sG / wheelbase_m
        ch, sh = math.cos(heading), math.sin(heading)  # heading before the step
        heading += dphi
        x += d * (ch * cG - sh * sG)
        y += d * (sh * cG + ch * sG)
        rows.append((ch, sh, dt * cG, -d * sG, dt * sG, d * cG, x, y))
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    for ch, sh, b00, b01, b10, b11, xi, yi in rows:
        b20, b21 = b10 / wheelbase_m, b11 / wheelbase_m
        ry, rx = y - yi, x - xi
        a00 = ch * b00 - sh * b10 - ry * b20
        a01 = ch * b01 - sh * b11 - ry * b21
        a10 = sh * b00 + ch * b10 + rx * b20
        a11 = sh * b01 + ch * b11 + rx * b21
        # rows of A Q, then (A Q) A^T
        e00, e01 = a00 * q00 + a01 * q10, a00 * q01 + a01 * q11
        e10, e11 = a10 * q00 + a11 * q10, a10 * q01 + a11 * q11
        e20, e21 = b20 * q00 + b21 * q10, b20 * q01 + b21 * q11
        c00 += e00 * a00 + e01 * a01
        c01 += 0.5 * ((e00 * a10 + e01 * a11) + (e10 * a00 + e11 * a01))
        c02 += 0.5 * ((e00 * b20 + e01 * b21) + (e20 * a00 + e21 * a01))
        c11 += e10 * a10 + e11 * a11
        c12 += 0.5 * ((e10 * b20 + e11 * b21) + (e20 * a10 + e21 * a11))
        c22 += e20 * b20 + e21 * b21
    cov = np.array([[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]])
    return np.array([x, y, heading]), cov


def bicycle_increment(speed_mps: ArrayLike, steer_rad: ArrayLike, dt_s: ArrayLike,
                      motion_cov: ArrayLike, wheelbase_m: float) -> tuple[FloatArray, FloatArray]:
    """Compose ``K`` bicycle-model steps (:func:`f`) into one body-frame increment with its
    covariance, exactly as :func:`mrslam.motion.unicycle.unicycle_increment` does for the
    unicycle.

    In the frame of the pose before it, step ``i`` moves by
    ``u_i = (V dt cos G, V dt sin G, V dt sin G / WB)`` with control Jacobian
    ``B_i = [[dt cos G, -V dt sin G], [dt sin G, V dt cos G], [dt sin G / WB, V dt cos G / WB]]``
    (``F_u`` at heading 0); rotated into the start frame and sheared by the remaining motion,
    ``cov = sum_i G_i R_i B_i motion_cov B_i^T R_i^T G_i^T``.

    Args:
        speed_mps, steer_rad, dt_s: ``(K,)`` controls (V [m/s], G [rad]) and durations [s].
        motion_cov: ``(2, 2)`` covariance of (V, G).
        wheelbase_m: ``WB``.

    Returns:
        ``delta`` ``(3,)`` and ``cov`` ``(3, 3)`` in the start frame.
    """
    V, G, dt = np.broadcast_arrays(np.atleast_1d(np.asarray(speed_mps, dtype=float)),
                                   np.atleast_1d(np.asarray(steer_rad, dtype=float)),
                                   np.atleast_1d(np.asarray(dt_s, dtype=float)))
    Q = np.asarray(motion_cov, dtype=float)
    K = V.shape[0]
    if K == 0:
        return np.zeros(3), np.zeros((3, 3))
    d = V * dt
    cG, sG = np.cos(G), np.sin(G)
    dphi = d * sG / wheelbase_m
    heading_after = np.cumsum(dphi)
    hb = heading_after - dphi
    ch, sh = np.cos(hb), np.sin(hb)
    xs = np.cumsum(d * (ch * cG - sh * sG))
    ys = np.cumsum(d * (sh * cG + ch * sG))
    # A_i = G_i R_i B_i row by row: R_i rotates B_i's position rows by the heading before the
    # step, the shear G_i adds the heading row times the remaining displacement
    b0 = np.stack([dt * cG, -d * sG], -1)
    b1 = np.stack([dt * sG, d * cG], -1)
    b2 = np.stack([dt * sG, d * cG], -1) / wheelbase_m
    A = np.empty((K, 3, 2))
    A[:, 0] = ch[:, None] * b0 - sh[:, None] * b1 - (ys[-1] - ys)[:, None] * b2
    A[:, 1] = sh[:, None] * b0 + ch[:, None] * b1 + (xs[-1] - xs)[:, None] * b2
    A[:, 2] = b2
    cov = np.einsum("kil,kml->im", A @ Q, A)
    delta = np.array([xs[-1], ys[-1], heading_after[-1]])
    return delta, 0.5 * (cov + cov.T)


def bicycle_increment_of_steps(steps: Sequence[tuple[float, float, float]],
                               motion_cov: FloatArray, wheelbase_m: float
                               ) -> tuple[FloatArray, FloatArray]:
    """:func:`bicycle_increment` of the steps ``(V, G, dt)``, in scalar arithmetic for up to
    ``_SCALAR_STEPS`` of them (NumPy's per-call cost dominates short arrays), else vectorised.
    """
    if len(steps) <= _SCALAR_STEPS:
        return _bicycle_increment_scalar(steps, motion_cov, wheelbase_m)
    c = np.asarray(steps)
    return bicycle_increment(c[:, 0], c[:, 1], c[:, 2], motion_cov, wheelbase_m)


class BicycleModel:
    """The bicycle model as a :class:`~mrslam.motion.base.MotionModel`: controls
    ``(V [m/s], G [rad])``, the wheelbase fixed."""

    name = "bicycle"

    def __init__(self, wheelbase_m: float) -> None:
        if not (math.isfinite(wheelbase_m) and wheelbase_m > 0.0):
            raise InputError(f"bicycle model: the wheelbase must be > 0, got {wheelbase_m}")
        self.wheelbase_m = float(wheelbase_m)

    def f(self, pose: ArrayLike, speed_mps: float, steer_rad: float, dt_s: float
          ) -> FloatArray:
        """:func:`f`."""
        return f(pose, speed_mps, steer_rad, self.wheelbase_m, dt_s)

    def F_x(self, pose: ArrayLike, speed_mps: float, steer_rad: float, dt_s: float
            ) -> FloatArray:
        """:func:`F_x`."""
        return F_x(pose, speed_mps, steer_rad, dt_s)

    def F_u(self, pose: ArrayLike, speed_mps: float, steer_rad: float, dt_s: float
            ) -> FloatArray:
        """:func:`F_u`."""
        return F_u(pose, speed_mps, steer_rad, self.wheelbase_m, dt_s)

    def increment(self, speed_mps: ArrayLike, steer_rad: ArrayLike, dt_s: ArrayLike,
                  motion_cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """:func:`bicycle_increment`."""
        return bicycle_increment(speed_mps, steer_rad, dt_s, motion_cov, self.wheelbase_m)

    def __repr__(self) -> str:
        return f"BicycleModel(wheelbase_m={self.wheelbase_m})"
