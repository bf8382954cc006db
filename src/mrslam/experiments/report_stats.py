"""The report's estimators: relative transform error, crossing point, paired bootstrap
comparisons and NaN-aware medians and quartiles (definitions in :mod:`mrslam.experiments.report`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import FloatArray


def relative_error(error_abs: ArrayLike, T_true: ArrayLike) -> FloatArray:
    """Relative transform error ``|T_est,k - T_true,k| / |T_true,k|`` per component (Table II).

    Args:
        error_abs: ``(..., 3)`` absolute errors ``(|dx|, |dy|, |dtheta|)``.
        T_true: ``(..., 3)`` the true transform; components with ``|T_true,k| < 1e-12`` give NaN.

    Returns:
        ``(..., 3)`` fractions (1.0 = 100 %).
    """
    e = np.abs(np.asarray(error_abs, dtype=float))
    t = np.abs(np.asarray(T_true, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(t > 1e-12, e / np.where(t > 1e-12, t, 1.0), np.nan)


def crossing_point(x: ArrayLike, err_a: ArrayLike, err_b: ArrayLike
                   ) -> tuple[float | None, str]:
    """Where curve ``a`` stops being worse (higher) than curve ``b``.

    Args:
        x: ``(n,)`` increasing abscissae (e.g. shared landmarks).
        err_a: ``(n,)`` or ``(runs, n)`` errors of method a (medians over runs are taken; NaN
            entries are ignored).
        err_b: the same for method b.

    Returns:
        ``(x_cross, status)``: ``"crossed"`` with ``x_cross`` linearly interpolated at the first
        sign change of ``median(b) - median(a)`` from negative to non-negative; ``"a_never_worse"``
        (``x_cross = x[0]``) when a is at least as good from the start; ``"b_always_better"``
        (a never catches up) or ``"undefined"`` (no data) with ``x_cross = None``.
    """
    xs = np.asarray(x, dtype=float)
    a = np.asarray(err_a, dtype=float)
    b = np.asarray(err_b, dtype=float)
    if a.ndim == 2:
        a = _nanmedian(a, axis=0)
    if b.ndim == 2:
        b = _nanmedian(b, axis=0)
    d = b - a
    ok = np.isfinite(d)
    xs, d = xs[ok], d[ok]
    if d.size == 0:
        return None, "undefined"
    up = np.nonzero(d >= 0)[0]
    if up.size == 0:
        return None, "b_always_better"
    i = int(up[0])
    if i == 0:
        return float(xs[0]), "a_never_worse"
    x0, x1, d0, d1 = xs[i - 1], xs[i], d[i - 1], d[i]  # d0 < 0 <= d1
    return float(x0 + (x1 - x0) * (-d0) / (d1 - d0)), "crossed"


def bootstrap_crossing(x: ArrayLike, err_a: ArrayLike, err_b: ArrayLike,
                       n_boot: int = 1000, seed: int = 0) -> dict[str, Any]:
    """The crossing point and its spread: runs (rows of ``(runs, n)`` matrices, paired between
    a and b) resampled with replacement ``n_boot`` times.

    Returns:
        ``estimate``/``status`` (all runs), ``median`` and ``low``/``high`` (5th/95th percentile)
        of the bootstrap crossings, ``crossed_fraction`` of resamples with a crossing.
    """
    a = np.asarray(err_a, dtype=float)
    b = np.asarray(err_b, dtype=float)
    est, status = crossing_point(x, a, b)
    rng = np.random.default_rng(seed)
    vals: list[float] = []
    n = a.shape[0]
    for _ in range(n_boot):
        idx = rng.integers(0, n, n)
        c, _ = crossing_point(x, a[idx], b[idx])
        if c is not None:
            vals.append(c)
    v = np.asarray(vals)
    return {
        "estimate": est, "status": status, "n_boot": n_boot,
        "crossed_fraction": float(v.size / n_boot),
        "median": float(np.median(v)) if v.size else None,
        "low": float(np.percentile(v, 5)) if v.size else None,
        "high": float(np.percentile(v, 95)) if v.size else None,
    }


def paired_difference(a: ArrayLike, b: ArrayLike, n_boot: int = 2000, seed: int = 0
                      ) -> dict[str, float | int]:
    """Median of the paired differences ``b - a`` with a bootstrap 95 % interval, and the
    fraction of pairs where a is lower."""
    aa = np.asarray(a, dtype=float)
    bb = np.asarray(b, dtype=float)
    ok = np.isfinite(aa) & np.isfinite(bb)
    d = (bb - aa)[ok]
    if d.size == 0:
        return {"n": 0, "median": math.nan, "low": math.nan, "high": math.nan,
                "a_better": math.nan}
    rng = np.random.default_rng(seed)
    boots = np.median(d[rng.integers(0, d.size, (n_boot, d.size))], axis=1)
    return {"n": int(d.size), "median": float(np.median(d)),
            "low": float(np.percentile(boots, 2.5)), "high": float(np.percentile(boots, 97.5)),
            "a_better": float(np.mean(d > 0))}


def _nanmedian(a: FloatArray, axis: int | None = None) -> Any:
    """Median ignoring NaN, NaN (without a warning) where everything is NaN."""
    a = np.asarray(a, dtype=float)
    if axis is None:
        f = a[np.isfinite(a)]
        return float(np.median(f)) if f.size else math.nan
    out = np.full(a.shape[1 - axis], np.nan)
    for j in range(out.size):
        col = a[:, j] if axis == 0 else a[j, :]
        col = col[np.isfinite(col)]
        if col.size:
            out[j] = np.median(col)
    return out


def _quantiles(v: Sequence[float]) -> tuple[float, float, float]:
    a = np.asarray([x for x in v if x is not None and np.isfinite(x)], dtype=float)
    if a.size == 0:
        return math.nan, math.nan, math.nan
    q = np.percentile(a, [25, 50, 75])
    return float(q[0]), float(q[1]), float(q[2])
