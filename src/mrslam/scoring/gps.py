"""GPS as trajectory-only truth (Victoria Park): the fixes with their faults flagged, matched in
time to an estimate, and the SE(2) fit of an estimate onto them.

A fix is flagged a **jump** when it lies more than ``jump_m`` from the last fix not flagged and
farther than the vehicle can cover in between (``max_speed_mps`` times the time between them):
no physical motion explains it. Comparing with the last good fix flags a spike and not the fix
that returns from it; a lasting step in the GPS's offset is flagged only until the time since
the last good fix makes it reachable (about a second for a 5 m step: the GPS's error from then
on is its error, not ours to hide). A **gap** is an interval longer than ``gap_s`` without a
fix.
Matching (:meth:`GpsTruth.match`) uses the fixes that are not jumps, inside the estimate's
time span, with the estimate linearly interpolated at the fix's time and only where an estimate
sample lies within ``max_dt_s`` of it (no extrapolation across the estimate's own gaps).

This module is numerical (NumPy, :mod:`mrslam.geometry`, :mod:`mrslam.scoring.metrics`); the
reader of the files is :func:`mrslam.io.victoria_park.read_gps`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mrslam.arrays import BoolArray, FloatArray, IntArray
from mrslam.errors import InputError
from mrslam.geometry import compose, inverse, transform_error, transform_points
from mrslam.scoring.metrics import umeyama_se2


@dataclass(frozen=True, eq=False)
class GpsTruth:
    """GPS fixes of one robot on its own clock (see the module docstring).

    Attributes:
        t_s: ``(G,)`` fix times [s], strictly increasing.
        xy: ``(G, 2)`` fix positions [m] (the GPS frame).
        jump: ``(G,)`` True for a fix flagged as a jump (never used for scoring).
        gaps_s: ``(n, 2)`` the start and end [s] of each interval longer than ``gap_s``
            without a fix.
        jump_m, max_speed_mps, gap_s: the thresholds the flags were set with.
        source: where the fixes came from (messages).
    """

    t_s: FloatArray
    xy: FloatArray
    jump: BoolArray
    gaps_s: FloatArray
    jump_m: float = 5.0
    max_speed_mps: float = 8.0
    gap_s: float = 1.0
    source: str = "gps"

    @classmethod
    def from_fixes(cls, t_s: ArrayLike, xy: ArrayLike, *, jump_m: float = 5.0,
                   max_speed_mps: float = 8.0, gap_s: float = 1.0, source: str = "gps"
                   ) -> GpsTruth:
        """Flag the faults of fixes ``t_s (G,)``, ``xy (G, 2)``."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        if t.shape[0] != p.shape[0]:
            raise InputError(f"{source}: {t.shape[0]} fix times for {p.shape[0]} positions")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise InputError(f"{source}: fixes contain NaN or infinite values")
        if t.size > 1 and np.any(np.diff(t) <= 0):
            raise InputError(f"{source}: fix times must be strictly increasing")
        for name, v in (("jump_m", jump_m), ("max_speed_mps", max_speed_mps), ("gap_s", gap_s)):
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{source}: {name} must be > 0, got {v}")
        dt = np.diff(t)
        jump = np.zeros(t.size, bool)
        last = 0  # the last fix not flagged
        for i in range(1, t.size):
            d = math.hypot(p[i, 0] - p[last, 0], p[i, 1] - p[last, 1])
            if d > jump_m and d > max_speed_mps * (t[i] - t[last]):
                jump[i] = True
            else:
                last = i
        g = np.flatnonzero(dt > gap_s)
        gaps = np.column_stack([t[g], t[g + 1]]) if g.size else np.zeros((0, 2))
        return cls(t, p, jump, gaps, float(jump_m), float(max_speed_mps), float(gap_s), source)

    @property
    def valid(self) -> BoolArray:
        """``(G,)`` the fixes used for scoring (not jumps)."""
        return ~self.jump

    @property
    def n_jumps(self) -> int:
        return int(self.jump.sum())

    @property
    def longest_gap_s(self) -> float:
        return float(np.max(self.gaps_s[:, 1] - self.gaps_s[:, 0])) if self.gaps_s.size else 0.0

    def window(self, t0_s: float, t1_s: float, shift_s: float = 0.0) -> GpsTruth:
        """The fixes in ``[t0_s, t1_s]`` with times minus ``shift_s`` (a segment of the drive
        on its own clock); flags kept as they were on the whole track."""
        k = (self.t_s >= t0_s) & (self.t_s <= t1_s)
        g = (self.gaps_s[:, 1] > t0_s) & (self.gaps_s[:, 0] < t1_s)
        return GpsTruth(self.t_s[k] - shift_s, self.xy[k], self.jump[k],
                        self.gaps_s[g] - shift_s, self.jump_m, self.max_speed_mps, self.gap_s,
                        self.source)

    def match(self, t_s: ArrayLike, xy: ArrayLike, max_dt_s: float = 0.5
              ) -> tuple[IntArray, FloatArray]:
        """The valid fixes an estimate can be scored at and the estimate there.

        Args:
            t_s: ``(N,)`` the estimate's times [s] (this truth's clock), non-decreasing.
            xy: ``(N, 2)`` (or ``(N, >=2)``) its positions [m].
            max_dt_s: a fix is used only if an estimate sample lies within this of it.

        Returns:
            ``idx`` ``(M,)`` the fixes used and ``est`` ``(M, 2)`` the estimate linearly
            interpolated at their times.
        """
        t = np.asarray(t_s, dtype=float).reshape(-1)
        p = np.asarray(xy, dtype=float)
        if p.ndim != 2 or p.shape[0] != t.shape[0] or p.shape[1] < 2:
            raise InputError(f"{self.source}: match needs t_s (N,) and xy (N, 2), got "
                             f"{t.shape} and {p.shape}")
        if t.size < 2:
            return np.zeros(0, np.int64), np.zeros((0, 2))
        if np.any(np.diff(t) < 0):
            raise InputError(f"{self.source}: the estimate's times must be non-decreasing")
        inside = self.valid & (self.t_s >= t[0]) & (self.t_s <= t[-1])
        idx = np.flatnonzero(inside)
        pos = np.clip(np.searchsorted(t, self.t_s[idx]), 1, t.size - 1)
        near = np.minimum(np.abs(t[pos] - self.t_s[idx]), np.abs(t[pos - 1] - self.t_s[idx]))
        idx = idx[near <= max_dt_s]
        tq = self.t_s[idx]
        est = np.column_stack([np.interp(tq, t, p[:, 0]), np.interp(tq, t, p[:, 1])])
        return idx.astype(np.int64), est

    def fit(self, t_s: ArrayLike, xy: ArrayLike, max_dt_s: float = 0.5) -> GpsFit:
        """An estimate's position error against the GPS after the least-squares SE(2) fit of
        the estimate onto the matched fixes (:meth:`match`, :func:`umeyama_se2`)."""
        idx, est = self.match(t_s, xy, max_dt_s)
        if idx.size < 3:
            raise InputError(f"{self.source}: only {idx.size} GPS fixes match the estimate in "
                             "time; an SE(2) fit needs at least 3")
        T = umeyama_se2(est, self.xy[idx])
        err = np.hypot(*(transform_points(T, est) - self.xy[idx]).T)
        return GpsFit(float(np.sqrt(np.mean(err * err))), T, self.t_s[idx], err)


@dataclass(frozen=True, eq=False)
class GpsFit:
    """:meth:`GpsTruth.fit`'s result.

    Attributes:
        rmse_m: RMS position error [m] after the fit.
        T_gps_est: ``(3,)`` the fitted transform from the estimate's frame into the GPS frame.
        t_s: ``(M,)`` the times of the fixes used.
        errors_m: ``(M,)`` the position error at each.
    """

    rmse_m: float
    T_gps_est: FloatArray
    t_s: FloatArray
    errors_m: FloatArray

    @property
    def n_fixes(self) -> int:
        return int(self.t_s.size)


def gps_referenced_poses(gps: GpsTruth, t_s: ArrayLike, pose: ArrayLike, window_s: float = 30.0,
                         min_fixes: int = 20, min_extent_m: float = 10.0) -> FloatArray:
    """Poses ``(N, 3)`` of a drift-prone trajectory (dead reckoning) put into the GPS frame
    window by window: windows of ``window_s`` centred every ``window_s / 2``; each with at
    least ``min_fixes`` matched fixes spread over ``min_extent_m`` gets the SE(2) fit of the
    trajectory onto them; a pose takes the fit of the nearest such window centre (NaN when
    there is none within ``window_s``). The result carries the GPS's absolute position and
    the trajectory's local shape and heading."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    P = np.asarray(pose, dtype=float)
    if P.shape != (t.size, 3):
        raise InputError(f"gps_referenced_poses: pose must be (N, 3) for N={t.size} times, got "
                         f"{P.shape}")
    if not window_s > 0:
        raise InputError(f"gps_referenced_poses: window_s must be > 0, got {window_s}")
    out = np.full((t.size, 3), np.nan)
    if t.size < 2:
        return out
    idx, est = gps.match(t, P[:, :2])
    centres = np.arange(t[0], t[-1] + 0.5 * window_s, 0.5 * window_s)
    fits: list[tuple[float, FloatArray]] = []
    for c in centres:
        k = np.abs(gps.t_s[idx] - c) <= 0.5 * window_s
        if k.sum() < min_fixes:
            continue
        g = gps.xy[idx[k]]
        if float(np.max(np.hypot(*(g - g.mean(axis=0)).T))) * 2.0 < min_extent_m:
            continue
        fits.append((float(c), umeyama_se2(est[k], g)))
    if not fits:
        return out
    fc = np.array([c for c, _ in fits])
    j = np.clip(np.searchsorted(fc, t), 1, max(fc.size - 1, 1)) if fc.size > 1 else np.zeros(
        t.size, np.int64)
    if fc.size > 1:
        j = np.where(np.abs(fc[j - 1] - t) <= np.abs(fc[j] - t), j - 1, j)
    ok = np.abs(fc[j] - t) <= window_s
    Ts = np.stack([T for _, T in fits])[j]
    c, s = np.cos(Ts[:, 2]), np.sin(Ts[:, 2])
    x = Ts[:, 0] + c * P[:, 0] - s * P[:, 1]
    y = Ts[:, 1] + s * P[:, 0] + c * P[:, 1]
    out[ok] = np.column_stack([x, y, P[:, 2] + Ts[:, 2]])[ok]
    return out


def implied_transform(T_gps_leader: ArrayLike, T_gps_follower: ArrayLike) -> FloatArray:
    """The transform from a follower's frame into the leader's that two robots' GPS fits imply
    (:attr:`GpsFit.T_gps_est` of each): ``T_gps_leader^-1 T_gps_follower`` ``(3,)``."""
    a = np.asarray(T_gps_leader, dtype=float).reshape(-1)
    b = np.asarray(T_gps_follower, dtype=float).reshape(-1)
    if a.shape != (3,) or b.shape != (3,) or not (np.all(np.isfinite(a))
                                                  and np.all(np.isfinite(b))):
        raise InputError(f"implied_transform: two finite (3,) transforms needed, got {a.shape} "
                         f"and {b.shape}")
    return compose(inverse(a), b)


def transform_offset(T: ArrayLike, T_ref: ArrayLike) -> tuple[float, float]:
    """How far ``T`` is from ``T_ref``: ``(|d - d_ref| [m], |theta - theta_ref| [deg])`` with
    the angle wrapped (the issue's "m, deg from GPS" of a merge transform)."""
    a = np.asarray(T, dtype=float).reshape(-1)
    b = np.asarray(T_ref, dtype=float).reshape(-1)
    if a.shape != (3,) or b.shape != (3,):
        raise InputError(f"transform_offset: (3,) transforms needed, got {a.shape} and "
                         f"{b.shape}")
    e = transform_error(a, b)
    return float(math.hypot(e[0], e[1])), float(math.degrees(e[2]))


__all__ = ["GpsFit", "GpsTruth", "gps_referenced_poses", "implied_transform",
           "transform_offset"]
