"""Argument checks shared by the alignment and merging code.

Every check raises :class:`~mrslam.errors.InputError` with the argument's name and the problem, so
that bad input never surfaces as an obscure error from deep inside NumPy.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.maps.landmark_map import LandmarkMap


def check_map(value: object, name: str) -> LandmarkMap:
    """``value`` itself if it is a :class:`LandmarkMap` (which validates its own arrays)."""
    if not isinstance(value, LandmarkMap):
        raise InputError(f"{name}: expected a LandmarkMap, got {type(value).__name__}")
    return value


def check_vector(value: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    """A finite float array of exactly ``shape`` (a copy, read-only)."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: not numeric ({exc})") from None
    if arr.shape != shape:
        raise InputError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains NaN or infinite values")
    arr.setflags(write=False)
    return arr


def check_covariance(
    value: ArrayLike, dim: int, name: str, *, definite: bool = False
) -> FloatArray:
    """A finite, symmetric, positive semi-definite (or definite) ``(dim, dim)`` matrix.

    A zero matrix (an exactly known quantity) passes unless ``definite`` is set.
    """
    arr = check_vector(value, (dim, dim), name)
    scale = 1.0 + float(np.max(np.abs(arr)))
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-9 * scale):
        raise InputError(f"{name}: covariance is not symmetric")
    eig = np.linalg.eigvalsh(0.5 * (arr + arr.T))
    if definite and eig[0] <= 0.0:
        raise InputError(
            f"{name}: covariance is not positive definite (min eigenvalue {eig[0]:.3g})"
        )
    if eig[0] < -1e-9 * scale:
        raise InputError(
            f"{name}: covariance is not positive semi-definite (min eigenvalue {eig[0]:.3g})"
        )
    return arr


def check_positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    """A finite float ``> 0`` (or ``>= 0`` with ``allow_zero``)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InputError(f"{name}: must be finite and {bound}, got {value!r}")
    return v


def check_int(value: int, name: str, *, minimum: int) -> int:
    """An ``int`` (not bool) ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InputError(f"{name}: expected an int, got {type(value).__name__}")
    if int(value) < minimum:
        raise InputError(f"{name}: must be >= {minimum}, got {value}")
    return int(value)

