"""The Victoria Park vehicle: an Ackermann car whose speed is measured at the rear left wheel and
whose pose is that of its laser, ahead of and beside the rear axle (Guivant and Nebot 2001).

State ``(x [m], y [m], phi [rad])``: the **laser's** position and the vehicle's heading (so the
range-bearing measurement model stays the laser-centred one). Controls: ``v_e [m/s]``, the speed
of the encoder wheel, ``H [m]`` to the left of the rear axle's centre, and the steering angle
``G [rad]``. Geometry: wheelbase ``L [m]``, laser ``a [m]`` ahead of the rear axle and ``b [m]``
to its left. The axle-centre speed and the yaw rate are::

    v_c = v_e / (1 - tan(G) H / L),        w = v_c tan(G) / L

and the laser point moves with ``v_c`` plus ``w x (a, b)``; one Euler step of ``dt [s]``::

    x'   = x + dt (v_c cos phi - w (a sin phi + b cos phi))
    y'   = y + dt (v_c sin phi + w (a cos phi - b sin phi))
    phi' = phi + dt w

In the frame of the pose before the step the displacement is constant,
``u = dt (v_c - w b, w a, w)``; :func:`ackermann_increment` composes ``K`` such steps exactly as
:func:`mrslam.motion.bicycle.bicycle_increment` does (the same sums, another ``u`` and ``B``).

Derivatives of the controls' two functions (``t = tan G``, ``k = H / L``, ``s = 1 - t k``)::

    dv_c/dv_e = 1 / s               dv_c/dG = v_e k sec^2(G) / s^2
    dw/dv_e   = t / (L s)           dw/dG   = v_e sec^2(G) / (L s^2)

Bounds: ``|G| <= max_steer_rad`` (default 1.0 rad, beyond any car's lock; ``tan`` blows up at
``+-pi/2``) and ``s >= min_speed_factor`` (default 0.05; ``s = 0`` at ``tan G = L / H``, the
encoder-to-centre conversion's singularity); controls outside raise
:class:`~mrslam.errors.InputError` naming the sample.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle
from mrslam.motion.base import body_step_f, body_step_F_u, body_step_F_x

#: the Victoria Park car (``info.txt``; ``a`` as every published use of the data has it)
VICTORIA_PARK = {"wheelbase_m": 2.83, "encoder_offset_m": 0.76, "laser_ahead_m": 3.78,
                 "laser_left_m": 0.50}


class AckermannModel:
    """The Ackermann car as a :class:`~mrslam.motion.base.MotionModel` (see the module
    docstring): controls ``(v_e [m/s], G [rad])``, the pose the laser's.

    Args:
        wheelbase_m: ``L`` (> 0).
        encoder_offset_m: ``H``, the encoder wheel's offset to the left of the rear axle's centre.
        laser_ahead_m: ``a``, the laser ahead of the rear axle.
        laser_left_m: ``b``, the laser to the left of the vehicle's centre line.
        max_steer_rad: the largest ``|G|`` accepted, in ``(0, pi/2)``.
        min_speed_factor: the smallest ``1 - tan(G) H / L`` accepted, in ``(0, 1]``.
    """

    name = "ackermann"

    def __init__(self, wheelbase_m: float = 2.83, encoder_offset_m: float = 0.76,
                 laser_ahead_m: float = 3.78, laser_left_m: float = 0.50,
                 max_steer_rad: float = 1.0, min_speed_factor: float = 0.05) -> None:
        for name, value in (("wheelbase_m", wheelbase_m), ("encoder_offset_m", encoder_offset_m),
                            ("laser_ahead_m", laser_ahead_m), ("laser_left_m", laser_left_m),
                            ("max_steer_rad", max_steer_rad),
                            ("min_speed_factor", min_speed_factor)):
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise InputError(f"ackermann model: {name} must be a finite number, got {value!r}")
        if wheelbase_m <= 0.0:
            raise InputError(f"ackermann model: wheelbase_m must be > 0, got {wheelbase_m}")
        if not 0.0 < max_steer_rad < 0.5 * math.pi:
            raise InputError(f"ackermann model: max_steer_rad must be in (0, pi/2), got "
                             f"{max_steer_rad}")
        if not 0.0 < min_speed_factor <= 1.0:
            raise InputError(f"ackermann model: min_speed_factor must be in (0, 1], got "
                             f"{min_speed_factor}")
        self.wheelbase_m = float(wheelbase_m)
        self.encoder_offset_m = float(encoder_offset_m)
        self.laser_ahead_m = float(laser_ahead_m)
        self.laser_left_m = float(laser_left_m)
        self.max_steer_rad = float(max_steer_rad)
        self.min_speed_factor = float(min_speed_factor)

    # ------------------------------------------------------------------ the controls
    def _controls(self, speed_mps: ArrayLike, steer_rad: ArrayLike, dt_s: ArrayLike
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The controls as float arrays, checked (:class:`InputError` naming the first bad
        sample)."""
        v = np.asarray(speed_mps, dtype=float)
        G = np.asarray(steer_rad, dtype=float)
        dt = np.asarray(dt_s, dtype=float)
        for name, arr in (("speed_mps", v), ("steer_rad", G), ("dt_s", dt)):
            if not np.all(np.isfinite(arr)):
                raise InputError(f"ackermann model: {name} has a NaN or infinite value at "
                                 f"sample {_first(~np.isfinite(arr))}")
        if np.any(dt < 0.0):
            raise InputError(f"ackermann model: dt_s must be >= 0, got {float(dt[dt < 0].flat[0])}"
                             f" at sample {_first(dt < 0.0)}")
        over = np.abs(G) > self.max_steer_rad
        if np.any(over):
            raise InputError(f"ackermann model: steer_rad {float(G[over].flat[0]):.4f} at sample "
                             f"{_first(over)} is beyond max_steer_rad={self.max_steer_rad} "
                             "(tan(steer) blows up at +-pi/2)")
        s = 1.0 - np.tan(G) * (self.encoder_offset_m / self.wheelbase_m)
        low = s < self.min_speed_factor
        if np.any(low):
            s_low = float(s[low].flat[0])
            raise InputError(f"ackermann model: steer_rad {float(G[low].flat[0]):.4f} at sample "
                             f"{_first(low)} gives 1 - tan(steer) H / L = {s_low:.4f}"
                             f" < min_speed_factor={self.min_speed_factor} (the encoder-to-centre "
                             "speed conversion is singular at tan(steer) = L / H)")
        return v, G, dt

    def _rates(self, v: FloatArray, G: FloatArray
               ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """``v_c``, ``w`` and their derivatives by ``v_e`` and ``G`` (module docstring)."""
        L = self.wheelbase_m
        t = np.tan(G)
        s = 1.0 - t * (self.encoder_offset_m / L)
        sec2 = 1.0 + t * t
        vc = v / s
        w = vc * t / L
        dvc_dv = 1.0 / s
        dvc_dG = v * (self.encoder_offset_m / L) * sec2 / (s * s)
        dw_dv = t / (L * s)
        dw_dG = v * sec2 / (L * s * s)
        return vc, w, dvc_dv, dvc_dG, dw_dv, dw_dG

    def _body_step(self, v: FloatArray, G: FloatArray, dt: FloatArray
                   ) -> tuple[FloatArray, FloatArray]:
        """One step's displacement ``u (..., 3)`` in the frame of the pose before it and its
        Jacobian ``B (..., 3, 2)`` by ``(v_e, G)``."""
        a, b = self.laser_ahead_m, self.laser_left_m
        vc, w, dvc_dv, dvc_dG, dw_dv, dw_dG = self._rates(v, G)
        shape = np.broadcast_shapes(vc.shape, dt.shape)
        u = np.empty(shape + (3,))
        u[..., 0] = dt * (vc - w * b)
        u[..., 1] = dt * w * a
        u[..., 2] = dt * w
        B = np.empty(shape + (3, 2))
        B[..., 0, 0] = dt * (dvc_dv - dw_dv * b)
        B[..., 0, 1] = dt * (dvc_dG - dw_dG * b)
        B[..., 1, 0] = dt * dw_dv * a
        B[..., 1, 1] = dt * dw_dG * a
        B[..., 2, 0] = dt * dw_dv
        B[..., 2, 1] = dt * dw_dG
        return u, B

    # ------------------------------------------------------------------ MotionModel
    def f(self, pose: ArrayLike, speed_mps: ArrayLike, steer_rad: ArrayLike, dt_s: ArrayLike
          ) -> FloatArray:
        """The laser's pose ``(..., 3)`` after one step (heading wrapped to ``[-pi, pi)``);
        poses broadcast against the controls."""
        return body_step_f(_poses(pose),
                           self._body_step(*self._controls(speed_mps, steer_rad, dt_s))[0])

    def F_x(self, pose: ArrayLike, speed_mps: ArrayLike, steer_rad: ArrayLike, dt_s: ArrayLike
            ) -> FloatArray:
        """Jacobian ``(..., 3, 3)`` of :meth:`f` by the pose: the identity plus the heading
        column ``(-(y' - y), x' - x, 1)``."""
        return body_step_F_x(_poses(pose),
                             self._body_step(*self._controls(speed_mps, steer_rad, dt_s))[0])

    def F_u(self, pose: ArrayLike, speed_mps: ArrayLike, steer_rad: ArrayLike, dt_s: ArrayLike
            ) -> FloatArray:
        """Jacobian ``(..., 3, 2)`` of :meth:`f` by the controls ``(v_e, G)``: the body-frame
        ``B`` with its position rows rotated by the heading."""
        return body_step_F_u(_poses(pose),
                             self._body_step(*self._controls(speed_mps, steer_rad, dt_s))[1])

    def increment(self, speed_mps: ArrayLike, steer_rad: ArrayLike, dt_s: ArrayLike,
                  motion_cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """:func:`ackermann_increment` with this model's geometry."""
        return ackermann_increment(self, speed_mps, steer_rad, dt_s, motion_cov)

    def __repr__(self) -> str:
        return (f"AckermannModel(wheelbase_m={self.wheelbase_m}, encoder_offset_m="
                f"{self.encoder_offset_m}, laser_ahead_m={self.laser_ahead_m}, laser_left_m="
                f"{self.laser_left_m})")


def ackermann_increment(model: AckermannModel, speed_mps: ArrayLike, steer_rad: ArrayLike,
                        dt_s: ArrayLike, motion_cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Compose ``K`` steps of ``model`` into one increment of the laser's pose in the frame of
    the pose at the start, with its covariance.

    Step ``i`` moves by ``u_i`` (module docstring) in the frame of the pose before it, with the
    heading ``h_i = sum_{j<i} u_j[2]`` and the position ``p_{i+1} = p_i + R(h_i) u_i[:2]``. The
    remaining motion's Jacobian by the pose after step ``i`` is the shear
    ``G_i = [[1, 0, -(y_K - y_{i+1})], [0, 1, x_K - x_{i+1}], [0, 0, 1]]``, so for independent
    control noise ``motion_cov`` at every step::

        cov = sum_i G_i R_i B_i motion_cov B_i^T R_i^T G_i^T

    the covariance of ``K`` EKF predictions (:meth:`AckermannModel.f`, ``F_x``, ``F_u``) from
    zero.

    Args:
        model: the vehicle.
        speed_mps, steer_rad, dt_s: ``(K,)`` controls ``(v_e [m/s], G [rad])`` and durations
            [s] (scalars: one step).
        motion_cov: ``(2, 2)`` covariance of ``(v_e, G)`` [m^2/s^2, rad^2, m rad/s].

    Returns:
        ``delta`` ``(3,)`` (heading wrapped) and ``cov`` ``(3, 3)``.
    """
    Q = np.asarray(motion_cov, dtype=float)
    if Q.shape != (2, 2) or not np.all(np.isfinite(Q)):
        raise InputError(f"ackermann increment: motion_cov must be a finite (2, 2) array, got "
                         f"shape {Q.shape}")
    v, G, dt = model._controls(np.atleast_1d(np.asarray(speed_mps, dtype=float)),
                               np.atleast_1d(np.asarray(steer_rad, dtype=float)),
                               np.atleast_1d(np.asarray(dt_s, dtype=float)))
    try:
        v, G, dt = np.broadcast_arrays(v, G, dt)
    except ValueError:
        raise InputError(f"ackermann increment: the controls' shapes {v.shape}, {G.shape}, "
                         f"{dt.shape} do not broadcast") from None
    if v.ndim != 1:
        raise InputError(f"ackermann increment: controls must be (K,) arrays, got {v.shape}")
    K = v.shape[0]
    if K == 0:
        return np.zeros(3), np.zeros((3, 3))
    u, B = model._body_step(v, G, dt)
    heading_after = np.cumsum(u[:, 2])
    hb = heading_after - u[:, 2]
    ch, sh = np.cos(hb), np.sin(hb)
    xs = np.cumsum(ch * u[:, 0] - sh * u[:, 1])
    ys = np.cumsum(sh * u[:, 0] + ch * u[:, 1])
    A = np.empty((K, 3, 2))
    A[:, 0] = (ch[:, None] * B[:, 0] - sh[:, None] * B[:, 1]
               - (ys[-1] - ys)[:, None] * B[:, 2])
    A[:, 1] = (sh[:, None] * B[:, 0] + ch[:, None] * B[:, 1]
               + (xs[-1] - xs)[:, None] * B[:, 2])
    A[:, 2] = B[:, 2]
    cov = np.einsum("kil,kml->im", A @ Q, A)
    delta = np.array([xs[-1], ys[-1], float(wrap_angle(heading_after[-1]))])
    return delta, 0.5 * (cov + cov.T)


def ackermann_path(model: AckermannModel, speed_mps: ArrayLike, steer_rad: ArrayLike,
                   dt_s: ArrayLike, start: ArrayLike = (0.0, 0.0, 0.0)) -> FloatArray:
    """Dead reckoning: the poses ``(K + 1, 3)`` before and after each of ``K`` steps from
    ``start`` (the same sums as :func:`ackermann_increment`, every partial one kept; headings
    not wrapped, so they stay continuous)."""
    v, G, dt = model._controls(np.atleast_1d(np.asarray(speed_mps, dtype=float)),
                               np.atleast_1d(np.asarray(steer_rad, dtype=float)),
                               np.atleast_1d(np.asarray(dt_s, dtype=float)))
    v, G, dt = np.broadcast_arrays(v, G, dt)
    x0 = _poses(start).reshape(3)
    u, _ = model._body_step(v, G, dt)
    h = x0[2] + np.concatenate([[0.0], np.cumsum(u[:, 2])])
    ch, sh = np.cos(h[:-1]), np.sin(h[:-1])
    out = np.empty((v.shape[0] + 1, 3))
    out[:, 0] = x0[0] + np.concatenate([[0.0], np.cumsum(ch * u[:, 0] - sh * u[:, 1])])
    out[:, 1] = x0[1] + np.concatenate([[0.0], np.cumsum(sh * u[:, 0] + ch * u[:, 1])])
    out[:, 2] = h
    return out


def _poses(pose: ArrayLike) -> FloatArray:
    x = np.asarray(pose, dtype=float)
    if x.ndim == 0 or x.shape[-1] != 3:
        raise InputError(f"ackermann model: poses must be (..., 3), got shape {x.shape}")
    return x


def _first(mask: np.ndarray) -> int:
    """The flat index of the first True of ``mask``."""
    return int(np.flatnonzero(np.ravel(mask))[0])


__all__ = ["VICTORIA_PARK", "AckermannModel", "ackermann_increment", "ackermann_path"]
