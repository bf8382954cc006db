"""The unicycle (odometry) motion model: measured forward velocity ``v [m/s]`` and angular
velocity ``w [rad/s]`` held constant over a step ``dt [s]``.

State ``(x [m], y [m], phi [rad])``. The robot drives an arc, exactly (:func:`unicycle_f`);
:func:`unicycle_increment` composes a run of steps into one increment in the robot's frame
with its covariance, which FastSLAM's prediction (:meth:`mrslam.slam.FastSlam2.predict_unicycle`)
and the smoother's motion factors consume.

**Sensor offset** (:class:`UnicycleModel`'s ``sensor_ahead_m = a``, ``sensor_left_m = b``): the
odometry's ``(v, w)`` are those of the robot's reference point ``P`` (the point whose forward
speed is ``v``: a differential drive's axle centre), the range-bearing sensor sits at
``S = P + R(phi) (a, b)``, and the model's pose is the **sensor's** (as the Ackermann car's is its
laser's, :mod:`mrslam.motion.ackermann`), with the robot's heading. ``S`` moves with ``v`` plus
``w x (a, b)``, i.e. ``(v - w b, w a)`` in the body frame. With the offset pose
``O = (a, b, 0)``, a motion of the reference point by ``delta_P`` (in its start frame) moves the
sensor by the conjugate ``delta_S = O^-1 (+) delta_P (+) O``::

    delta_S = (x_P + a (cos t - 1) - b sin t,  y_P + a sin t + b (cos t - 1),  t)

(``t`` the heading change), exactly, for one arc or any run of them (the conjugates of a
composition compose). Its Jacobian by ``delta_P`` is the identity plus the heading column
``(-a sin t - b cos t, a cos t - b sin t, 1)``, so the increment's covariance is that Jacobian
applied to :func:`unicycle_increment`'s, which equals ``K`` EKF predictions of the sensor's pose
(:meth:`UnicycleModel.f`, ``F_x``, ``F_u``) from zero covariance. A zero offset takes the
functions above unchanged (bit-identical).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle, wrap_angle_scalar
from mrslam.motion.base import body_step_f, body_step_F_u, body_step_F_x

#: the bounds of a sensor offset [m] (as :class:`mrslam.config.UnicycleConfig` has them)
SENSOR_AHEAD_BOUND_M = 20.0
SENSOR_LEFT_BOUND_M = 5.0


def _sinc_and_derivative(a: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``s(a) = sin(a) / a`` and ``s'(a)``, with series near zero (no division by ~0)."""
    small = np.abs(a) < 1e-4
    safe = np.where(small, 1.0, a)
    s = np.where(small, 1.0 - a * a / 6.0, np.sin(safe) / safe)
    ds = np.where(small, -a / 3.0 + a**3 / 30.0,
                  (safe * np.cos(safe) - np.sin(safe)) / (safe * safe))
    return s, ds


def _arc(pose: ArrayLike, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike
         ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Pose, w, dt, chord length ``d`` and chord direction ``h`` of a unicycle arc."""
    x = np.asarray(pose, dtype=float)
    v = np.asarray(v_mps, dtype=float)
    w = np.asarray(w_radps, dtype=float)
    dt = np.asarray(dt_s, dtype=float)
    a = 0.5 * w * dt
    s, _ = _sinc_and_derivative(a)
    return x, w, dt, v * dt * s, x[..., 2] + a


def unicycle_f(pose: ArrayLike, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike
               ) -> FloatArray:
    """Exact unicycle motion for constant ``(v, w)`` over ``dt``: the pose ``(..., 3)`` after it.

    The robot drives an arc; its chord has length ``d = v dt sin(a) / a`` with ``a = w dt / 2``
    and direction ``phi + a``::

        x' = x + d cos(phi + a),  y' = y + d sin(phi + a),  phi' = wrap(phi + w dt)

    which is exact (no small-step approximation) and regular at ``w = 0``. Poses ``(..., 3)``
    [m, m, rad] broadcast against the controls ``v`` [m/s], ``w`` [rad/s], ``dt`` [s].
    """
    x, w, dt, d, h = _arc(pose, v_mps, w_radps, dt_s)
    return np.stack([x[..., 0] + d * np.cos(h), x[..., 1] + d * np.sin(h),
                     wrap_angle(x[..., 2] + w * dt)], -1)


def unicycle_F_x(pose: ArrayLike, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike
                 ) -> FloatArray:
    """Jacobian ``(..., 3, 3)`` of :func:`unicycle_f` with respect to the pose."""
    x, _, _, d, h = _arc(pose, v_mps, w_radps, dt_s)
    shape = np.broadcast_shapes(x.shape[:-1], np.shape(h))
    F = np.zeros(shape + (3, 3))
    F[..., 0, 0] = F[..., 1, 1] = F[..., 2, 2] = 1.0
    F[..., 0, 2] = -d * np.sin(h)
    F[..., 1, 2] = d * np.cos(h)
    return F


def unicycle_F_u(pose: ArrayLike, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike
                 ) -> FloatArray:
    """Jacobian ``(..., 3, 2)`` of :func:`unicycle_f` with respect to the controls ``(v, w)``.

    With ``s(a) = sin(a)/a``, ``a = w dt / 2``, ``d = v dt s(a)``, ``h = phi + a``:
    ``dd/dv = dt s``, ``dd/dw = v dt s'(a) dt / 2``, ``dh/dw = dt / 2``.
    """
    x = np.asarray(pose, dtype=float)
    v = np.asarray(v_mps, dtype=float)
    w = np.asarray(w_radps, dtype=float)
    dt = np.asarray(dt_s, dtype=float)
    a = 0.5 * w * dt
    s, ds = _sinc_and_derivative(a)
    d = v * dt * s
    dd_dw = v * dt * ds * 0.5 * dt
    h = x[..., 2] + a
    ch, sh = np.cos(h), np.sin(h)
    shape = np.broadcast_shapes(x.shape[:-1], np.shape(h))
    F = np.zeros(shape + (3, 2))
    F[..., 0, 0] = dt * s * ch
    F[..., 1, 0] = dt * s * sh
    F[..., 0, 1] = dd_dw * ch - d * sh * 0.5 * dt
    F[..., 1, 1] = dd_dw * sh + d * ch * 0.5 * dt
    F[..., 2, 1] = dt
    return F


def unicycle_increment(v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike,
                       motion_cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Compose ``K`` unicycle steps exactly into one body-frame increment with its covariance.

    Starting at the origin, step ``i`` applies ``(v_i, w_i)`` for ``dt_i`` (:func:`unicycle_f`),
    each with independent control noise ``motion_cov`` (``(2, 2)``, the (v, w) covariance of one
    step). The Jacobian of the remaining motion with respect to the pose after step ``i`` is the
    shear ``G_i = [[1, 0, -(y_K - y_i)], [0, 1, x_K - x_i], [0, 0, 1]]`` (products of the
    :func:`unicycle_F_x` shears add up), so::

        cov = sum_i G_i F_u,i motion_cov F_u,i^T G_i^T

    which equals the covariance of ``K`` sequential EKF predictions started with zero covariance.

    Args:
        v_mps, w_radps, dt_s: ``(K,)`` controls [m/s], [rad/s] and durations [s].
        motion_cov: ``(2, 2)`` per-step (v, w) covariance [m^2/s^2, rad^2/s^2, m rad/s^2].

    Returns:
        ``delta`` ``(3,)`` the end pose in the start frame and ``cov`` ``(3, 3)`` its covariance.
    """
    Q = np.asarray(motion_cov, dtype=float)
    if _finite_scalars(v_mps, w_radps, dt_s):
        return _unicycle_step(float(v_mps), float(w_radps), float(dt_s), Q)  # type: ignore[arg-type]
    short = _short_finite(v_mps, w_radps, dt_s)
    if short is not None:
        vs, ws, ts = short
        if len(vs) == 1:
            return _unicycle_step(vs[0], ws[0], ts[0], Q)
        return _unicycle_steps(vs, ws, ts, Q)
    v = np.atleast_1d(np.asarray(v_mps, dtype=float))
    w = np.atleast_1d(np.asarray(w_radps, dtype=float))
    dt = np.atleast_1d(np.asarray(dt_s, dtype=float))
    v, w, dt = np.broadcast_arrays(v, w, dt)
    K = v.shape[0]
    if K == 0:
        return np.zeros(3), np.zeros((3, 3))
    a = 0.5 * w * dt
    s, _ = _sinc_and_derivative(a)
    d = v * dt * s
    heading_after = np.cumsum(w * dt)
    heading_before = heading_after - w * dt
    h = heading_before + a
    xs = np.cumsum(d * np.cos(h))
    ys = np.cumsum(d * np.sin(h))
    pre = np.zeros((K, 3))
    pre[:, 2] = heading_before
    Fu = unicycle_F_u(pre, v, w, dt)  # (K, 3, 2) in the start frame
    G = np.zeros((K, 3, 3))
    G[:, 0, 0] = G[:, 1, 1] = G[:, 2, 2] = 1.0
    G[:, 0, 2] = -(ys[-1] - ys)
    G[:, 1, 2] = xs[-1] - xs
    B = G @ Fu
    cov = np.einsum("kij,jl,kml->im", B, Q, B)
    delta = np.array([xs[-1], ys[-1], float(wrap_angle(heading_after[-1]))])
    return delta, 0.5 * (cov + cov.T)


#: up to this many odometry steps are composed in scalar arithmetic (NumPy's per-call cost
#: dominates short arrays: 130-150 us for the vectorised path, ~4 us a step for the scalar one)
_SCALAR_STEPS = 24


def _short_finite(v: object, w: object, dt: object
                  ) -> tuple[list[float], list[float], list[float]] | None:
    """The float ``(K,)`` arrays ``v``, ``w``, ``dt`` as Python floats when they are short
    (``1 <= K <= _SCALAR_STEPS``), of one length and finite; else None."""
    out: list[list[float]] = []
    for x in (v, w, dt):
        if not (isinstance(x, np.ndarray) and x.ndim == 1 and x.dtype.kind == "f"
                and 1 <= x.shape[0] <= _SCALAR_STEPS):
            return None
        lst = x.tolist()
        # (a NaN or an infinity makes the sum non-finite; so may an overflow, which then
        # takes the vectorised path, harmlessly)
        if (out and len(lst) != len(out[0])) or not math.isfinite(math.fsum(lst)):
            return None
        out.append(lst)
    return out[0], out[1], out[2]


def _unicycle_steps(v: list[float], w: list[float], dt: list[float], Q: FloatArray
                    ) -> tuple[FloatArray, FloatArray]:
    """:func:`unicycle_increment` of ``K`` finite steps in scalar arithmetic: the same formulas
    (the chord of each arc, ``F_u`` at the heading before the step, the shear of the motion
    that remains), step by step."""
    q00, q01, q10, q11 = float(Q[0, 0]), float(Q[0, 1]), float(Q[1, 0]), float(Q[1, 1])
    rows = []
    heading = x = y = 0.0
    for vi, wi, ti in zip(v, w, dt, strict=True):
        a = 0.5 * wi * ti
        s, ds = _sinc(a)
        d = vi * ti * s
        dd_dw = vi * ti * ds * 0.5 * ti
        hh = heading + a
        ch, sh = math.cos(hh), math.sin(hh)
        x += d * ch
        y += d * sh
        heading += wi * ti
        # F_u rows (x, y) by columns (v, w) in the start frame; its heading row is (0, dt)
        rows.append((ti * s * ch, dd_dw * ch - d * sh * 0.5 * ti,
                     ti * s * sh, dd_dw * sh + d * ch * 0.5 * ti, ti, x, y))
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    for f00, f01, f10, f11, f21, xi, yi in rows:
        # A = G F_u with the shear G of the remaining motion
        a00, a01 = f00, f01 - (y - yi) * f21
        a10, a11 = f10, f11 + (x - xi) * f21
        e00, e01 = a00 * q00 + a01 * q10, a00 * q01 + a01 * q11
        e10, e11 = a10 * q00 + a11 * q10, a10 * q01 + a11 * q11
        e20, e21 = f21 * q10, f21 * q11
        c00 += e00 * a00 + e01 * a01
        c01 += 0.5 * ((e00 * a10 + e01 * a11) + (e10 * a00 + e11 * a01))
        c02 += 0.5 * (e01 * f21 + e20 * a00 + e21 * a01)
        c11 += e10 * a10 + e11 * a11
        c12 += 0.5 * (e11 * f21 + e20 * a10 + e21 * a11)
        c22 += e21 * f21
    cov = np.array([[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]])
    delta = np.array([x, y, wrap_angle_scalar(heading)])
    return delta, cov


def _sinc(a: float) -> tuple[float, float]:
    """``sin(a) / a`` and its derivative in ``a`` (series below 1e-4)."""
    if abs(a) < 1e-4:
        return 1.0 - a * a / 6.0, -a / 3.0 + a**3 / 30.0
    return math.sin(a) / a, (a * math.cos(a) - math.sin(a)) / (a * a)


def _finite_scalars(*xs: object) -> bool:
    """True when every ``x`` is a finite Python (or NumPy) float or int."""
    return all(isinstance(x, float | int) and math.isfinite(x) for x in xs)


def _unicycle_step(v: float, w: float, dt: float, Q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`unicycle_increment` of one step, in scalar arithmetic (a single odometry step
    per scan is common; NumPy's per-call cost would dominate it). Same formulas: the shear
    ``G`` of the remaining motion is the identity and the heading before the step is 0."""
    a = 0.5 * w * dt
    s, ds = _sinc(a)
    d = v * dt * s
    dd_dw = v * dt * ds * 0.5 * dt
    ch, sh = math.cos(a), math.sin(a)
    # F_u rows (x, y, phi) by columns (v, w)
    f00, f01 = dt * s * ch, dd_dw * ch - d * sh * 0.5 * dt
    f10, f11 = dt * s * sh, dd_dw * sh + d * ch * 0.5 * dt
    f21 = dt
    q00, q01, q10, q11 = float(Q[0, 0]), float(Q[0, 1]), float(Q[1, 0]), float(Q[1, 1])
    # rows of F_u Q
    b00, b01 = f00 * q00 + f01 * q10, f00 * q01 + f01 * q11
    b10, b11 = f10 * q00 + f11 * q10, f10 * q01 + f11 * q11
    b20, b21 = f21 * q10, f21 * q11
    c00 = b00 * f00 + b01 * f01
    c11 = b10 * f10 + b11 * f11
    c22 = b21 * f21
    c01 = 0.5 * ((b00 * f10 + b01 * f11) + (b10 * f00 + b11 * f01))
    c02 = 0.5 * (b01 * f21 + b20 * f00 + b21 * f01)
    c12 = 0.5 * (b11 * f21 + b20 * f10 + b21 * f11)
    cov = np.array([[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]])
    theta = w * dt
    delta = np.array([d * ch, d * sh, wrap_angle_scalar(theta)])
    return delta, cov


# ---------------------------------------------------------------------- a sensor off the point
def offset_step(v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike, ahead_m: float,
                left_m: float) -> tuple[FloatArray, FloatArray]:
    """One step's motion of a sensor ``ahead_m`` ahead of and ``left_m`` to the left of the
    reference point: its displacement ``u (..., 3)`` in the frame of its pose before the step
    and the Jacobian ``B (..., 3, 2)`` of ``u`` by ``(v, w)`` (module docstring: the arc's chord
    plus ``(R(t) - I) (a, b)``, ``t = w dt``)."""
    v = np.asarray(v_mps, dtype=float)
    w = np.asarray(w_radps, dtype=float)
    dt = np.asarray(dt_s, dtype=float)
    a, b = float(ahead_m), float(left_m)
    half = 0.5 * w * dt
    s, ds = _sinc_and_derivative(half)
    d = v * dt * s
    dd_dw = v * dt * ds * 0.5 * dt
    ch, sh = np.cos(half), np.sin(half)
    t = w * dt
    ct, st = np.cos(t), np.sin(t)
    cm1 = -2.0 * sh * sh  # cos(t) - 1 without the cancellation
    shape = np.broadcast_shapes(v.shape, w.shape, dt.shape)
    u = np.empty(shape + (3,))
    u[..., 0] = d * ch + a * cm1 - b * st
    u[..., 1] = d * sh + a * st + b * cm1
    u[..., 2] = t
    B = np.zeros(shape + (3, 2))
    B[..., 0, 0] = dt * s * ch
    B[..., 1, 0] = dt * s * sh
    B[..., 0, 1] = dd_dw * ch - d * sh * 0.5 * dt - dt * (a * st + b * ct)
    B[..., 1, 1] = dd_dw * sh + d * ch * 0.5 * dt + dt * (a * ct - b * st)
    B[..., 2, 1] = dt
    return u, B


def offset_increment(delta: ArrayLike, cov: ArrayLike, ahead_m: float, left_m: float
                     ) -> tuple[FloatArray, FloatArray]:
    """The reference point's increment ``delta (3,)`` with covariance ``cov (3, 3)`` (as
    :func:`unicycle_increment` gives them) as the sensor's: the conjugate by the offset pose
    ``(a, b, 0)`` and its covariance through the conjugate's Jacobian (module docstring)."""
    x, y, t = (float(c) for c in np.asarray(delta, dtype=float))
    a, b = float(ahead_m), float(left_m)
    ct, st = math.cos(t), math.sin(t)
    cm1 = -2.0 * math.sin(0.5 * t) ** 2
    out = np.array([x + a * cm1 - b * st, y + a * st + b * cm1, t])
    J = np.eye(3)
    J[0, 2] = -(a * st + b * ct)
    J[1, 2] = a * ct - b * st
    C = J @ np.asarray(cov, dtype=float) @ J.T
    return out, 0.5 * (C + C.T)


def _offset(name: str, value: object, bound: float) -> float:
    """A sensor offset checked: a finite number within ``[-bound, bound]`` [m]."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"unicycle model: {name} must be a finite number, got {value!r}")
    if abs(value) > bound:
        raise InputError(f"unicycle model: {name} must be in [-{bound}, {bound}] m, got {value}")
    return float(value)


class UnicycleModel:
    """The unicycle model as a :class:`~mrslam.motion.base.MotionModel`: controls
    ``(v [m/s], w [rad/s])`` of the robot's reference point.

    Args:
        sensor_ahead_m: ``a``, the range-bearing sensor ahead of the reference point, in
            ``[-20, 20]`` m.
        sensor_left_m: ``b``, the sensor to the left of it, in ``[-5, 5]`` m. With either
            nonzero the pose is the sensor's (module docstring); both zero (the default): the
            reference point's, the functions of this module unchanged.
    """

    name = "unicycle"

    def __init__(self, sensor_ahead_m: float = 0.0, sensor_left_m: float = 0.0) -> None:
        self.sensor_ahead_m = _offset("sensor_ahead_m", sensor_ahead_m, SENSOR_AHEAD_BOUND_M)
        self.sensor_left_m = _offset("sensor_left_m", sensor_left_m, SENSOR_LEFT_BOUND_M)

    @property
    def offset(self) -> bool:
        """True when the sensor is off the reference point (the pose is then the sensor's)."""
        return self.sensor_ahead_m != 0.0 or self.sensor_left_m != 0.0

    def _step(self, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike
              ) -> tuple[FloatArray, FloatArray]:
        return offset_step(v_mps, w_radps, dt_s, self.sensor_ahead_m, self.sensor_left_m)

    def f(self, pose: ArrayLike, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike
          ) -> FloatArray:
        """:func:`unicycle_f`; with an offset the sensor's pose after the step."""
        if not self.offset:
            return unicycle_f(pose, v_mps, w_radps, dt_s)
        return body_step_f(np.asarray(pose, dtype=float), self._step(v_mps, w_radps, dt_s)[0])

    def F_x(self, pose: ArrayLike, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike
            ) -> FloatArray:
        """:func:`unicycle_F_x`; with an offset the identity plus the heading column
        ``(-(y' - y), x' - x, 1)`` of the sensor's step."""
        if not self.offset:
            return unicycle_F_x(pose, v_mps, w_radps, dt_s)
        return body_step_F_x(np.asarray(pose, dtype=float),
                             self._step(v_mps, w_radps, dt_s)[0])

    def F_u(self, pose: ArrayLike, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike
            ) -> FloatArray:
        """:func:`unicycle_F_u`; with an offset the body-frame ``B`` of :func:`offset_step`
        with its position rows rotated by the heading."""
        if not self.offset:
            return unicycle_F_u(pose, v_mps, w_radps, dt_s)
        return body_step_F_u(np.asarray(pose, dtype=float),
                             self._step(v_mps, w_radps, dt_s)[1])

    def increment(self, v_mps: ArrayLike, w_radps: ArrayLike, dt_s: ArrayLike,
                  motion_cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """:func:`unicycle_increment`; with an offset its conjugate, the sensor's increment
        (:func:`offset_increment`)."""
        delta, cov = unicycle_increment(v_mps, w_radps, dt_s, motion_cov)
        if not self.offset:
            return delta, cov
        return offset_increment(delta, cov, self.sensor_ahead_m, self.sensor_left_m)

    def __repr__(self) -> str:
        if not self.offset:
            return "UnicycleModel()"
        return (f"UnicycleModel(sensor_ahead_m={self.sensor_ahead_m}, "
                f"sensor_left_m={self.sensor_left_m})")
