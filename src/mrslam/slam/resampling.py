"""Resampling: pure functions, weights in, indices out (as filterpy's)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.errors import InputError


def normalise_log_weights(log_w: ArrayLike) -> NDArray[np.float64]:
    """Normalised weights ``(M,)`` from log-weights, computed without underflow."""
    lw = np.asarray(log_w, dtype=float)
    if lw.ndim != 1 or lw.size == 0:
        raise InputError(f"log-weights must be a non-empty 1-d array, got shape {lw.shape}")
    mx = np.max(lw)
    if not np.isfinite(mx):
        raise InputError("log-weights: no finite weight (every particle has zero weight)")
    w = np.exp(lw - mx)
    return np.asarray(w / w.sum())


def effective_sample_size(weights: ArrayLike) -> float:
    """``N_eff = 1 / sum(w^2)`` for normalised weights."""
    w = np.asarray(weights, dtype=float)
    return float(1.0 / np.sum(w * w))


def systematic_resample(weights: ArrayLike, rng: np.random.Generator) -> NDArray[np.intp]:
    """Systematic resampling: one uniform offset, ``M`` evenly spaced pointers.

    Args:
        weights: ``(M,)`` non-negative weights (normalised or not).
        rng: the generator that draws the single offset.

    Returns:
        ``(M,)`` ancestor indices in ``[0, M)``, non-decreasing.
    """
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise InputError(f"weights must be a non-empty 1-d array, got shape {w.shape}")
    if np.any(~np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise InputError("weights must be finite, non-negative and not all zero")
    M = w.size
    cumulative = np.cumsum(w / w.sum())
    cumulative[-1] = 1.0
    positions = (rng.random() + np.arange(M)) / M
    return np.searchsorted(cumulative, positions, side="right").clip(0, M - 1)
