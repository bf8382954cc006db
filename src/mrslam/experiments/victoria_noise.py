"""The Victoria Park car's noise worked out from the data, and its dead reckoning against GPS.

Run ``PYTHONPATH=src python -m mrslam.experiments.victoria_noise [FOLDER]`` (default
``$MRSLAM_DATA/victoria_park``); it prints the figures ``docs/victoria_park.md`` quotes.

The numerical functions take arrays (and the :class:`~mrslam.motion.ackermann.AckermannModel`);
only :func:`main` reads the folder.

- :func:`control_jitter`: the speed's and steering's sample-to-sample noise, the robust spread
  (1.4826 MAD) of their residual about a local quadratic fit (Savitzky-Golay, 9 samples) while
  moving: what the sensors add, a lower bound for the process noise.
- :func:`control_biases`: the speed scale (:func:`speed_scale`: the median ratio of GPS to
  dead-reckoned distance over 10 and 20 s windows) and the constant steering offset that
  minimises the whole drive's dead-reckoning RMSE against the GPS (after the SE(2) fit).
- :func:`control_noise_ekf` (the figures to use): the per-sample white control noise
  ``(sigma_v, sigma_G)`` and the GPS's noise by maximum likelihood of the GPS innovations of an
  EKF driven by the (bias-corrected) controls, with fixes at least 2 s apart.
- :func:`control_noise_from_gps` (a cross-check): over windows of 5-40 s between two good
  fixes, the along-track error ``|g_b - g_a| - |dr_b - dr_a|`` and the heading error (the GPS
  course change minus the dead reckoning's, at straight ends so course = heading) have
  variances linear in ``(sigma_v^2, sigma_G^2)`` with coefficients the model's own increment
  covariance (:func:`~mrslam.motion.ackermann.ackermann_increment` for unit noise), plus a
  constant per kind (the GPS's noise); non-negative least squares over every window (errors
  beyond 5 MADs dropped) gives the four numbers, and the errors' RMS per window length.
- :func:`measurement_noise`: range, bearing and diameter noise from the same tree in
  consecutive scans (at most 0.3 s apart): scan ``a``'s detections moved into scan ``b``'s
  laser frame with the dead-reckoned increment, matched mutually nearest within a gate, the
  differences' robust spread divided by ``sqrt(2)``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mrslam.arrays import FloatArray
from mrslam.errors import InputError
from mrslam.geometry import wrap_angle
from mrslam.motion.ackermann import AckermannModel, ackermann_increment, ackermann_path
from mrslam.scoring.gps import GpsTruth


def _mad_std(x: FloatArray) -> float:
    x = np.asarray(x, dtype=float)
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else float("nan")


def control_jitter(t_s: FloatArray, speed_mps: FloatArray, steer_rad: FloatArray,
                   window: int = 9) -> tuple[float, float]:
    """``(sigma_v [m/s], sigma_G [rad])``: the robust spread of each control about a local
    quadratic fit over ``window`` samples (module docstring)."""
    from scipy.signal import savgol_filter

    del t_s  # uniform 40 Hz: the filter works on samples
    rv = speed_mps - savgol_filter(speed_mps, window, 2)
    rg = steer_rad - savgol_filter(steer_rad, window, 2)
    moving = np.abs(speed_mps) > 0.5
    return _mad_std(rv[moving]), _mad_std(rg[moving])


@dataclass(frozen=True)
class ControlNoise:
    """:func:`control_noise_from_gps`'s result (per 40 Hz sample; GPS terms per fix pair)."""

    sigma_v_mps: float
    sigma_G_rad: float
    gps_along_m: float
    gps_course_rad: float
    speed_scale: float
    steer_offset_rad: float
    n_along: int
    n_heading: int
    #: sigma_v if the speed alone explained the along-track errors' growth (an upper bound)
    sigma_v_upper_mps: float
    #: window length [s] -> (RMS along-track error [m], RMS heading error [rad]) of the kept
    by_window: dict[float, tuple[float, float]]


def _course(t: FloatArray, xy: FloatArray, at: FloatArray, half_s: float
            ) -> tuple[FloatArray, FloatArray]:
    """Direction of travel [rad] at times ``at`` from positions over ``+-half_s``, and the
    distance covered [m]."""
    a = np.column_stack([np.interp(at - half_s, t, xy[:, 0]), np.interp(at - half_s, t, xy[:, 1])])
    b = np.column_stack([np.interp(at + half_s, t, xy[:, 0]), np.interp(at + half_s, t, xy[:, 1])])
    d = b - a
    return np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1])


def control_noise_from_gps(model: AckermannModel, inputs: FloatArray, gps: GpsTruth,
                           windows_s: tuple[float, ...] = (5.0, 10.0, 20.0, 40.0),
                           step_s: float = 2.0) -> ControlNoise:
    """Per-sample control noise from the dead reckoning's drift against the GPS (module
    docstring)."""
    from scipy.optimize import nnls

    t = inputs[:, 0]
    dt = np.diff(t)
    path = ackermann_path(model, inputs[:-1, 1], inputs[:-1, 2], dt)
    ok = gps.valid
    gt, gxy = gps.t_s[ok], gps.xy[ok]
    # a fix is usable as a window end if its neighbours are good fixes 1 s either side
    rows_a: list[tuple[float, float, float]] = []  # (unit var v, unit var G, error) along
    rows_h: list[tuple[float, float, float, float]] = []  # (.., .., error, dtheta/dG0)
    ratios: list[float] = []
    win_a: list[float] = []
    win_h: list[float] = []
    for W in windows_s:
        for ta in np.arange(t[0] + 2.0, t[-1] - W - 2.0, step_s):
            tb = ta + W
            ia, ib = np.searchsorted(gt, [ta, tb])
            if ia >= gt.size or ib >= gt.size or abs(gt[ia] - ta) > 0.2 or abs(gt[ib] - tb) > 0.2:
                continue
            near_a = gt[(gt >= ta - 1.2) & (gt <= ta + 1.2)]
            near_b = gt[(gt >= tb - 1.2) & (gt <= tb + 1.2)]
            if near_a.size < 9 or near_b.size < 9:
                continue  # a GPS gap at an end: no course there
            ta, tb = float(gt[ia]), float(gt[ib])
            lo, hi = np.searchsorted(t, [ta, tb])
            if hi - lo < 10:
                continue
            v, G, d = inputs[lo:hi, 1], inputs[lo:hi, 2], dt[lo:hi]
            delta, Sv = ackermann_increment(model, v, G, d, np.diag([1.0, 0.0]))
            _, SG = ackermann_increment(model, v, G, d, np.diag([0.0, 1.0]))
            dist_dr = float(math.hypot(delta[0], delta[1]))
            if dist_dr < 5.0:
                continue
            u = delta[:2] / dist_dr
            dist_g = float(np.hypot(*(gxy[ib] - gxy[ia])))
            rows_a.append((float(u @ Sv[:2, :2] @ u), float(u @ SG[:2, :2] @ u), dist_g - dist_dr))
            win_a.append(W)
            ratios.append(dist_g / dist_dr)
            # heading: at straight, moving ends only (course = heading for every point)
            ends = np.array([ta, tb])
            steer_ends = np.interp(ends, t, inputs[:, 2])
            cg, sg = _course(gt, gxy, ends, 1.0)
            cd, sd = _course(t, path[:, :2], ends, 1.0)
            if np.any(np.abs(steer_ends) > 0.03) or np.any(sg < 3.0) or np.any(sd < 3.0):
                continue
            e = float(wrap_angle((cg[1] - cg[0]) - (cd[1] - cd[0])))
            # d(heading change)/d(constant steering offset): the sum of the yaw-rate slopes
            _, _, _, _, _, dw_dG = model._rates(v, G)
            rows_h.append((float(Sv[2, 2]), float(SG[2, 2]), e, float(np.sum(d * dw_dG))))
            win_h.append(W)
    A = np.array(rows_a)
    H = np.array(rows_h)
    a_keep = np.abs(A[:, 2] - np.median(A[:, 2])) <= 5 * _mad_std(A[:, 2])
    h_keep = np.abs(H[:, 2] - np.median(H[:, 2])) <= 5 * _mad_std(H[:, 2])
    A, H = A[a_keep], H[h_keep]
    wa, wh = np.array(win_a)[a_keep], np.array(win_h)[h_keep]
    by_window = {W: (float(np.sqrt(np.mean(A[wa == W, 2] ** 2))),
                     float(np.sqrt(np.mean(H[wh == W, 2] ** 2))) if np.any(wh == W) else math.nan)
                 for W in windows_s}
    # rows: e^2 = var_v * sv2 + var_G * sG2 + c_kind; unknowns (sv2, sG2, c_along, c_head)
    M = np.zeros((A.shape[0] + H.shape[0], 4))
    M[:A.shape[0], :2] = A[:, :2]
    M[:A.shape[0], 2] = 1.0
    M[A.shape[0]:, :2] = H[:, :2]
    M[A.shape[0]:, 3] = 1.0
    y = np.concatenate([A[:, 2] ** 2, H[:, 2] ** 2])
    # each kind weighted by its typical size, so that metres and radians count alike
    w = np.concatenate([np.full(A.shape[0], 1.0 / np.mean(A[:, 2] ** 2)),
                        np.full(H.shape[0], 1.0 / np.mean(H[:, 2] ** 2))])
    sol, _ = nnls(M * w[:, None], y * w)
    offset = float(np.sum(H[:, 2] * H[:, 3]) / np.sum(H[:, 3] ** 2))
    upper, _ = nnls(np.column_stack([A[:, 0], np.ones(A.shape[0])]), A[:, 2] ** 2)
    return ControlNoise(math.sqrt(sol[0]), math.sqrt(sol[1]), math.sqrt(sol[2] / 2.0),
                        math.sqrt(sol[3] / 2.0), float(np.median(ratios)), offset,
                        int(A.shape[0]), int(H.shape[0]), math.sqrt(upper[0]), by_window)


@dataclass(frozen=True)
class EkfNoise:
    """:func:`control_noise_ekf`'s result: the maximum-likelihood noise and biases."""

    sigma_v_mps: float
    sigma_G_rad: float
    sigma_gps_m: float
    speed_scale: float
    steer_offset_rad: float
    mean_nis: float
    n_fixes: int
    n_gated: int


def _intervals(inputs: FloatArray, times: FloatArray) -> list[tuple[int, int, FloatArray]]:
    """For consecutive ``times``: the input samples held within each interval and their
    durations clipped to it (sample ``k`` held over ``[t_k, t_{k+1})``)."""
    t = inputs[:, 0]
    end = np.append(t[1:], t[-1])
    out = []
    for ta, tb in itertools.pairwise(times.tolist()):
        lo = max(int(np.searchsorted(t, ta, side="right")) - 1, 0)
        hi = int(np.searchsorted(t, tb, side="left"))
        d = np.minimum(end[lo:hi], tb) - np.maximum(t[lo:hi], ta)
        out.append((lo, hi, np.maximum(d, 0.0)))
    return out


class _GpsEkf:
    """An EKF of the laser's pose in the GPS frame, predicted with the car's increments and
    updated with the GPS fixes; :meth:`nll` is the negative log likelihood of the innovations
    for given noise (the increments' covariances are linear in the control variances, so they
    are computed once per bias)."""

    #: innovations beyond chi-square(2) at 99.9 % are not used (and count at that value)
    GATE = 13.8

    def __init__(self, model: AckermannModel, inputs: FloatArray, gps: GpsTruth,
                 heading0: float, fix_spacing_s: float) -> None:
        self.model, self.inputs, self.heading0 = model, inputs, heading0
        ok = np.flatnonzero(gps.valid & (gps.t_s > inputs[0, 0]) & (gps.t_s < inputs[-1, 0]))
        keep, last = [], -math.inf
        for i in ok.tolist():  # fixes at least fix_spacing_s apart: the GPS's error is slow
            if gps.t_s[i] - last >= fix_spacing_s:
                keep.append(i)
                last = float(gps.t_s[i])
        self.t, self.z = gps.t_s[keep], gps.xy[keep]
        self.iv = _intervals(inputs, self.t)
        self._bias: tuple[float, float] | None = None

    def _increments(self, scale: float, offset: float) -> None:
        if self._bias == (scale, offset):
            return
        rows = []
        for lo, hi, d in self.iv:
            v = self.inputs[lo:hi, 1] * scale
            G = self.inputs[lo:hi, 2] + offset
            delta, Sv = ackermann_increment(self.model, v, G, d, np.diag([1.0, 0.0]))
            _, SG = ackermann_increment(self.model, v, G, d, np.diag([0.0, 1.0]))
            rows.append((delta, Sv, SG))
        self.delta = np.array([r[0] for r in rows])
        self.Sv = np.array([r[1] for r in rows])
        self.SG = np.array([r[2] for r in rows])
        self._bias = (scale, offset)

    def nll(self, sv: float, sg: float, sgps: float, scale: float = 1.0, offset: float = 0.0
            ) -> tuple[float, float, int]:
        """``(negative log likelihood, mean NIS of the used fixes, fixes gated out)``."""
        self._increments(scale, offset)
        x = np.array([self.z[0, 0], self.z[0, 1], self.heading0])
        P = np.diag([sgps**2, sgps**2, 0.05**2])
        R = np.eye(2) * sgps**2
        total, nis_sum, used, gated = 0.0, 0.0, 0, 0
        for i in range(self.delta.shape[0]):
            d = self.delta[i]
            c, s = math.cos(x[2]), math.sin(x[2])
            dx, dy = c * d[0] - s * d[1], s * d[0] + c * d[1]
            J1 = np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])
            J2 = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            S = sv * sv * self.Sv[i] + sg * sg * self.SG[i]
            x = np.array([x[0] + dx, x[1] + dy, x[2] + d[2]])
            P = J1 @ P @ J1.T + J2 @ S @ J2.T
            nu = self.z[i + 1] - x[:2]
            Sin = P[:2, :2] + R
            Sinv = np.linalg.inv(Sin)
            m = float(nu @ Sinv @ nu)
            logdet = math.log(float(np.linalg.det(Sin)))
            if m > self.GATE:
                total += 0.5 * (self.GATE + logdet)
                gated += 1
                continue
            total += 0.5 * (m + logdet)
            nis_sum += m
            used += 1
            K = P[:, :2] @ Sinv
            x = x + K @ nu
            P = (np.eye(3) - K[:, :2] @ np.eye(2, 3)) @ P
            P = 0.5 * (P + P.T)
        return total, nis_sum / max(used, 1), gated


def speed_scale(model: AckermannModel, inputs: FloatArray, gps: GpsTruth,
                windows_s: tuple[float, ...] = (10.0, 20.0), step_s: float = 2.0) -> float:
    """The median, over windows between two good fixes (each within 0.2 s of the window's
    ends) with at least 10 m driven, of the GPS's distance over the dead reckoning's: the
    speed's scale error, read directly (the heading does not enter a distance)."""
    t = inputs[:, 0]
    path = ackermann_path(model, inputs[:-1, 1], inputs[:-1, 2], np.diff(t))
    gt, gxy = gps.t_s[gps.valid], gps.xy[gps.valid]
    ratios = []
    for W in windows_s:
        ta = np.arange(t[0], t[-1] - W, step_s)
        ia = np.clip(np.searchsorted(gt, ta), 0, gt.size - 1)
        ib = np.clip(np.searchsorted(gt, ta + W), 0, gt.size - 1)
        ok = (np.abs(gt[ia] - ta) <= 0.2) & (np.abs(gt[ib] - ta - W) <= 0.2)
        ia, ib = ia[ok], ib[ok]
        pa = np.column_stack([np.interp(gt[ia], t, path[:, 0]), np.interp(gt[ia], t, path[:, 1])])
        pb = np.column_stack([np.interp(gt[ib], t, path[:, 0]), np.interp(gt[ib], t, path[:, 1])])
        d_dr = np.hypot(*(pb - pa).T)
        d_g = np.hypot(*(gxy[ib] - gxy[ia]).T)
        moving = d_dr > 10.0
        ratios.append(d_g[moving] / d_dr[moving])
    return float(np.median(np.concatenate(ratios)))


def control_biases(model: AckermannModel, inputs: FloatArray, gps: GpsTruth
                   ) -> tuple[float, float, float, float]:
    """``(speed scale, steering offset [rad], RMSE before [m], RMSE after [m])``: the scale
    from :func:`speed_scale`, then the constant steering offset that minimises the whole
    drive's dead-reckoning RMSE against the GPS after the SE(2) fit (a 26-minute integration
    is very sensitive to it; the scale is not fitted so, as it would trade distance for the
    heading's drift)."""
    from scipy.optimize import minimize_scalar

    t = inputs[:, 0]
    dt = np.diff(t)
    scale = speed_scale(model, inputs, gps)

    def rmse(offset: float, sc: float = scale) -> float:
        path = ackermann_path(model, inputs[:-1, 1] * sc, inputs[:-1, 2] + offset, dt)
        return gps.fit(t, path[:, :2]).rmse_m

    res = minimize_scalar(rmse, bounds=(-0.02, 0.02), method="bounded",
                          options={"xatol": 1e-6})
    return scale, float(res.x), rmse(0.0, 1.0), float(res.fun)


def control_noise_ekf(model: AckermannModel, inputs: FloatArray, gps: GpsTruth,
                      speed_scale: float = 1.0, steer_offset_rad: float = 0.0,
                      fix_spacing_s: float = 2.0) -> EkfNoise:
    """Maximum-likelihood control noise ``(sigma_v, sigma_G)`` per 40 Hz sample and the GPS's
    noise, for controls corrected by ``speed_scale`` and ``steer_offset_rad``
    (:func:`control_biases`): the negative log likelihood of the GPS innovations of an EKF
    (:class:`_GpsEkf`; the initial heading from the SE(2) fit of the first 60 s of dead
    reckoning onto the GPS) minimised by Nelder-Mead over the noise's logs. Fixes are used
    ``fix_spacing_s`` apart at the least: at 5 Hz the GPS's error is far from white, and the
    likelihood of every fix would take the GPS for exact and the controls for wild."""
    from scipy.optimize import minimize

    t = inputs[:, 0]
    path = ackermann_path(model, inputs[:-1, 1] * speed_scale, inputs[:-1, 2] + steer_offset_rad,
                          np.diff(t))
    first = t <= t[0] + 60.0
    fit = gps.fit(t[first], path[first, :2])
    ekf = _GpsEkf(model, inputs, gps, float(path[0, 2] + fit.T_gps_est[2]), fix_spacing_s)
    bias = (speed_scale, steer_offset_rad)

    def cost(p: FloatArray) -> float:
        return ekf.nll(math.exp(p[0]), math.exp(p[1]), math.exp(p[2]), *bias)[0]

    p0 = np.log([0.5, 0.05, 0.5])
    res = minimize(cost, p0, method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 0.05, "maxiter": 300,
                            "initial_simplex": p0 + np.vstack([np.zeros(3),
                                                               np.diag([0.7, 0.7, 0.5])])})
    sv, sg, sgps = (math.exp(float(x)) for x in res.x)
    _, nis, gated = ekf.nll(sv, sg, sgps, *bias)
    return EkfNoise(sv, sg, sgps, speed_scale, steer_offset_rad, nis, int(ekf.delta.shape[0]),
                    gated)


@dataclass(frozen=True)
class MeasurementNoise:
    """:func:`measurement_noise`'s result."""

    sigma_range_m: float
    sigma_bearing_rad: float
    sigma_diameter_m: float
    n_pairs: int
    n_scan_pairs: int


def measurement_noise(model: AckermannModel, inputs: FloatArray, detections: FloatArray,
                      gate_m: float = 1.0, max_dt_s: float = 0.3) -> MeasurementNoise:
    """Range, bearing and diameter noise from consecutive scans (module docstring);
    ``detections`` ``(M, 4)`` time, range, bearing (laser frame), diameter."""
    from scipy.spatial import cKDTree

    t = inputs[:, 0]
    path = ackermann_path(model, inputs[:-1, 1], inputs[:-1, 2], np.diff(t))
    ts, first = np.unique(detections[:, 0], return_index=True)
    bounds = np.append(first, detections.shape[0])
    # the laser's pose at each scan time, interpolated between inputs
    px = np.interp(ts, t, path[:, 0])
    py = np.interp(ts, t, path[:, 1])
    ph = np.interp(ts, t, path[:, 2])
    dr, db, dd = [], [], []
    n_scan_pairs = 0
    for k in range(ts.size - 1):
        if ts[k + 1] - ts[k] > max_dt_s:
            continue
        a = detections[bounds[k]:bounds[k + 1]]
        b = detections[bounds[k + 1]:bounds[k + 2]]
        # scan a's trees in the world (dead-reckoning frame), then in scan b's laser frame
        wa = np.column_stack([px[k] + a[:, 1] * np.cos(ph[k] + a[:, 2]),
                              py[k] + a[:, 1] * np.sin(ph[k] + a[:, 2])])
        c, s = math.cos(ph[k + 1]), math.sin(ph[k + 1])
        rel = wa - [px[k + 1], py[k + 1]]
        la = np.column_stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]])
        lb = np.column_stack([b[:, 1] * np.cos(b[:, 2]), b[:, 1] * np.sin(b[:, 2])])
        dist_ab, j = cKDTree(lb).query(la)
        _, i_back = cKDTree(la).query(lb)
        mutual = (dist_ab <= gate_m) & (i_back[j] == np.arange(la.shape[0]))
        if not mutual.any():
            continue
        n_scan_pairs += 1
        ia = np.flatnonzero(mutual)
        jb = j[mutual]
        dr.append(b[jb, 1] - np.hypot(la[ia, 0], la[ia, 1]))
        db.append(wrap_angle(b[jb, 2] - np.arctan2(la[ia, 1], la[ia, 0])))
        dd.append(b[jb, 3] - a[ia, 3])
    r, be, di = np.concatenate(dr), np.concatenate(db), np.concatenate(dd)
    k2 = math.sqrt(2.0)
    return MeasurementNoise(_mad_std(r) / k2, _mad_std(be) / k2, _mad_std(di) / k2, int(r.size),
                            n_scan_pairs)


def dead_reckoning_errors(model: AckermannModel, inputs: FloatArray, gps: GpsTruth,
                          window_s: float = 60.0) -> tuple[float, float]:
    """``(whole drive, median over windows)``: the dead reckoning's RMSE [m] against the GPS
    after an SE(2) fit, of the whole drive and of each ``window_s`` window (each fitted on its
    own: the geometry's test without the drift of 26 minutes)."""
    t = inputs[:, 0]
    path = ackermann_path(model, inputs[:-1, 1], inputs[:-1, 2], np.diff(t))
    whole = gps.fit(t, path[:, :2]).rmse_m
    per = []
    for t0 in np.arange(t[0], t[-1] - window_s, window_s):
        k = (t >= t0) & (t <= t0 + window_s)
        try:
            f = gps.fit(t[k], path[k, :2])
        except InputError:  # a window without enough fixes
            continue
        if f.n_fixes >= 0.5 * window_s / 0.2:
            per.append(f.rmse_m)
    return whole, float(np.median(per))


def main(argv: list[str] | None = None) -> int:
    """Print the noise figures and the dead-reckoning check for a folder."""
    from mrslam.io.victoria_park import load_victoria_park

    p = argparse.ArgumentParser(prog="python -m mrslam.experiments.victoria_noise")
    p.add_argument("folder", nargs="?", default=str(Path(os.environ.get(
        "MRSLAM_DATA", "../shared/data")) / "victoria_park"))
    args = p.parse_args(argv)
    vp = load_victoria_park(Path(args.folder))
    assert vp.gps is not None
    car = AckermannModel()
    sv, sg = control_jitter(vp.inputs[:, 0], vp.inputs[:, 1], vp.inputs[:, 2])
    print(f"control jitter (Savitzky-Golay residual, moving): sigma_v = {sv:.4f} m/s, "
          f"sigma_G = {sg:.5f} rad")
    cn = control_noise_from_gps(car, vp.inputs, vp.gps)
    print(f"control noise per 40 Hz sample from GPS drift ({cn.n_along} along-track, "
          f"{cn.n_heading} heading windows): sigma_v = {cn.sigma_v_mps:.3f} m/s, sigma_G = "
          f"{cn.sigma_G_rad:.4f} rad; GPS along-track {cn.gps_along_m:.3f} m, course "
          f"{cn.gps_course_rad:.4f} rad per fix; speed scale {cn.speed_scale:.4f}, steering "
          f"offset {cn.steer_offset_rad:+.5f} rad")
    print(f"  sigma_v if speed noise alone explained the along-track growth: "
          f"{cn.sigma_v_upper_mps:.3f} m/s (an upper bound)")
    for W, (ea, eh) in cn.by_window.items():
        print(f"  {W:g} s windows: RMS along-track error {ea:.3f} m, heading error {eh:.4f} rad")
    scale, offset, before, after = control_biases(car, vp.inputs, vp.gps)
    print(f"control biases: speed scale {scale:.4f} (median GPS / dead-reckoned distance), "
          f"steering offset {offset:+.5f} rad (minimising the whole drive's dead-reckoning RMSE "
          f"vs GPS: {before:.1f} m -> {after:.1f} m)")
    ek = control_noise_ekf(car, vp.inputs, vp.gps, scale, offset)
    dt = float(np.median(np.diff(vp.inputs[:, 0])))
    print(f"control noise per 40 Hz sample, maximum likelihood of an EKF's GPS innovations "
          f"({ek.n_fixes} fixes >= 2 s apart, {ek.n_gated} gated out): sigma_v = "
          f"{ek.sigma_v_mps:.3f} m/s, sigma_G = {ek.sigma_G_rad:.4f} rad (densities "
          f"sigma^2 dt: {ek.sigma_v_mps ** 2 * dt:.4f} m^2/s, {ek.sigma_G_rad ** 2 * dt:.5f} "
          f"rad^2 s); GPS {ek.sigma_gps_m:.3f} m; mean NIS {ek.mean_nis:.2f} (2 if "
          "consistent)")
    mn = measurement_noise(car, vp.inputs, vp.detections)
    print(f"measurement noise ({mn.n_pairs} pairs in {mn.n_scan_pairs} consecutive scans): "
          f"sigma_range = {mn.sigma_range_m:.4f} m, sigma_bearing = {mn.sigma_bearing_rad:.5f} "
          f"rad, sigma_diameter = {mn.sigma_diameter_m:.4f} m")
    print(f"GPS: {vp.gps.t_s.size} fixes, {vp.gps.n_jumps} jumps, {vp.gps.gaps_s.shape[0]} "
          f"gaps > {vp.gps.gap_s:g} s (longest {vp.gps.longest_gap_s:.1f} s)")
    variants = [("as in the README (L 2.83, H 0.76, a 3.78, b 0.50)", car),
                ("a = 0.95 (info.txt)", AckermannModel(laser_ahead_m=0.95)),
                ("H = 0 (speed taken at the axle centre)", AckermannModel(encoder_offset_m=0.0)),
                ("a = b = 0 (the rear axle's pose)",
                 AckermannModel(laser_ahead_m=0.0, laser_left_m=0.0))]
    for name, m in variants:
        whole, med = dead_reckoning_errors(m, vp.inputs, vp.gps)
        print(f"dead reckoning vs GPS, {name}: whole drive {whole:.1f} m, median of 60 s "
              f"windows {med:.2f} m")
    fixed = vp.inputs.copy()
    fixed[:, 1] *= scale
    fixed[:, 2] += offset
    whole, med = dead_reckoning_errors(car, fixed, vp.gps)
    print(f"dead reckoning vs GPS, biases corrected: whole drive "
          f"{whole:.1f} m, median of 60 s windows {med:.2f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
