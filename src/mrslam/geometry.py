"""SE(2) geometry in one convention (NOTES.md).

A pose or transform is ``(x, y, theta)``. ``T_a_b`` maps a point expressed in frame ``b`` into
frame ``a``: ``p_a = R(theta) p_b + d``. Composition: ``T_a_c = compose(T_a_b, T_b_c)``.
All functions accept a single pose ``(3,)`` or a batch ``(..., 3)``; points are ``(..., 2)`` and
covariances ``(..., 2, 2)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray


def wrap_angle(angle_rad: ArrayLike) -> FloatArray:
    """Wrap angles to ``[-pi, pi)`` (a scalar in gives a 0-d array out)."""
    a = np.asarray(angle_rad, dtype=float)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def wrap_angle_scalar(angle_rad: float) -> float:
    """One angle [rad] wrapped to ``[-pi, pi)`` (``pi`` itself only by rounding, just below
    ``-pi``): :func:`wrap_angle`'s arithmetic on a float, without building an array
    (bit-identical to it)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


_INV_2PI = 1.0 / (2.0 * math.pi)


def wrap_angle_fast(angle_rad: FloatArray) -> FloatArray:
    """Angles into ``[-pi, pi]`` up to rounding, ten times faster than :func:`wrap_angle`
    (NumPy's float remainder is slow): for innovations and angle differences on FastSLAM's
    hot path, where the result only feeds further arithmetic. Not bit-identical to
    :func:`wrap_angle`: ``pi`` may stay ``pi`` and an angle outside ``(-pi, pi)`` can come out
    differently rounded; an angle already in ``(-pi, pi)`` is returned exactly. Use
    :func:`wrap_angle` for stored headings. (The compiled kernels of
    :mod:`mrslam.slam._kernels` have their own scalar copy.)"""
    return angle_rad - (2.0 * math.pi) * np.rint(angle_rad * _INV_2PI)


def rot(theta_rad: ArrayLike) -> FloatArray:
    """Rotation matrices ``R(theta)`` of shape ``(..., 2, 2)``."""
    t = np.asarray(theta_rad, dtype=float)
    c, s = np.cos(t), np.sin(t)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def compose(T_a_b: ArrayLike, T_b_c: ArrayLike) -> FloatArray:
    """``T_a_c = T_a_b (+) T_b_c`` (broadcasts over leading axes)."""
    ab = np.asarray(T_a_b, dtype=float)
    bc = np.asarray(T_b_c, dtype=float)
    c, s = np.cos(ab[..., 2]), np.sin(ab[..., 2])
    x = ab[..., 0] + c * bc[..., 0] - s * bc[..., 1]
    y = ab[..., 1] + s * bc[..., 0] + c * bc[..., 1]
    th = wrap_angle(ab[..., 2] + bc[..., 2])
    return np.stack([x, y, th], -1)


def inverse(T_a_b: ArrayLike) -> FloatArray:
    """``T_b_a``, the inverse transform."""
    ab = np.asarray(T_a_b, dtype=float)
    c, s = np.cos(ab[..., 2]), np.sin(ab[..., 2])
    x = -(c * ab[..., 0] + s * ab[..., 1])
    y = -(-s * ab[..., 0] + c * ab[..., 1])
    return np.stack([x, y, wrap_angle(-ab[..., 2])], -1)


def between(T_w_a: ArrayLike, T_w_b: ArrayLike) -> FloatArray:
    """``T_a_b = inverse(T_w_a) (+) T_w_b``: pose ``b`` seen from ``a``."""
    return compose(inverse(T_w_a), T_w_b)


def transform_points(T_a_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Map points ``(..., 2)`` from frame ``b`` into frame ``a`` (eq. 10).

    ``T_a_b`` is one transform ``(3,)`` or a batch ``(..., 3)`` broadcast against the points.
    """
    t = np.asarray(T_a_b, dtype=float)
    p = np.asarray(points_b, dtype=float)
    R = rot(t[..., 2])
    return (R @ p[..., None])[..., 0] + t[..., :2]


def transform_covariances(T_a_b: ArrayLike, covs_b: ArrayLike) -> FloatArray:
    """Rotate 2x2 covariances from frame ``b`` into frame ``a``: ``R Sigma R^T``.

    This is eq. 11 corrected (NOTES.md): the printed ``T^T Sigma T`` rotates the wrong way.
    """
    t = np.asarray(T_a_b, dtype=float)
    R = rot(t[..., 2])
    C = np.asarray(covs_b, dtype=float)
    return R @ C @ np.swapaxes(R, -1, -2)


def as_matrix(T: ArrayLike) -> FloatArray:
    """Homogeneous 3x3 matrix of a transform ``(x, y, theta)`` (eq. 1)."""
    t = np.asarray(T, dtype=float)
    c, s = np.cos(t[2]), np.sin(t[2])
    return np.array([[c, -s, t[0]], [s, c, t[1]], [0.0, 0.0, 1.0]])


def transform_error(T_est: ArrayLike, T_true: ArrayLike) -> FloatArray:
    """Absolute error ``(|dx|, |dy|, |dtheta|)`` between two transforms, as the paper's tables."""
    e = np.asarray(T_est, dtype=float) - np.asarray(T_true, dtype=float)
    e[..., 2] = wrap_angle(e[..., 2])
    return np.abs(e)
