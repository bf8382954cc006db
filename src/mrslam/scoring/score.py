"""Scoring apart from running: ``score(run, truth)`` measures a mission's result
(:class:`~mrslam.team.result.MissionRun`) against the truth its source has
(:class:`~mrslam.scoring.truth.SourceTruth`) and says what that truth cannot score.

With the true landmarks: every map's aligned RMSE and NEES (after the SE(2) fit,
:func:`~mrslam.scoring.metrics.aligned_errors`) and the global map's duplicates; with the robots'
true poses also the trajectory errors (ATE after the SE(2) fit, RMSE in the robot's own frame,
the same for dead reckoning), the maps' errors in the robots' frames and each transform's error
against the true start poses and against the transform the maps imply (each robot's map fitted
to the true landmarks). What cannot be scored is a sentence in the report, never a NaN.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from mrslam.arrays import FloatArray, IntArray
from mrslam.errors import InputError
from mrslam.geometry import compose, inverse, transform_error
from mrslam.maps import LandmarkMap
from mrslam.merge import GlobalMap
from mrslam.scoring.gps import GpsFit, GpsTruth
from mrslam.scoring.metrics import (
    absolute_trajectory_error,
    mapped_twice,
    score_map,
    umeyama_se2,
)
from mrslam.scoring.truth import TRUTH_GAP_S, SourceTruth

if TYPE_CHECKING:
    from mrslam.team.result import MissionRun, RobotTrack


def map_error(truth: SourceTruth, m: LandmarkMap, robot_id: int,
              subjects: IntArray | None = None) -> dict[str, float | int]:
    """Landmark errors [m] of a map in robot ``robot_id``'s frame (``subjects``: each
    landmark's true id, by default its id): after an SE(2) fit always, in the robot's frame
    when its true start pose is known."""
    tid_s = truth.true_ids(robot_id, m.ids) if subjects is None else subjects
    out: dict[str, float | int] = {"landmarks": len(m),
                                   **truth.aligned_map_score(m.means, m.fit_covs, tid_s)}
    in_frame = truth.landmarks_in_frame(robot_id)
    if in_frame is None or len(m) == 0:
        return out
    ids, xy = in_frame
    lut = np.full(int(max(ids.max(), tid_s.max())) + 1, -1, np.int64)
    lut[ids] = np.arange(ids.size)
    tid = np.where(tid_s >= 0, lut[np.maximum(tid_s, 0)], -1)  # -1: a measurement unlabelled
    known = tid >= 0
    if not known.any():
        return out
    s = score_map(m.subset(known), tid[known], xy, tid[known])
    return {**out, **s.metrics(), "landmark_rmse_x_m": s.rmse_x_m,
            "landmark_rmse_y_m": s.rmse_y_m}


def implied_transform(truth: SourceTruth, leader_map: LandmarkMap, follower_map: LandmarkMap
                      ) -> FloatArray | None:
    """``T_leader_follower`` implied by fitting each robot's map to the true landmarks
    (:func:`~mrslam.scoring.metrics.umeyama_se2`): what an alignment of the two maps should
    recover, unlike the true start poses, which also measure early heading drift."""
    fits = []
    ids, xy = truth.landmark_ids, truth.landmark_xy
    for m in (leader_map, follower_map):
        if ids.size == 0 or len(m) < 2:
            return None
        subjects = truth.true_ids(m.robot_id, m.ids)
        if np.unique(subjects).size < subjects.size:
            return None  # a true landmark mapped twice: no one-to-one fit
        common, i_m, i_t = np.intersect1d(subjects, ids, return_indices=True)
        if common.size < 2:
            return None
        fits.append(umeyama_se2(m.means[i_m], xy[i_t]))
    return compose(inverse(fits[0]), fits[1])


def global_true_ids(truth: SourceTruth, gm: GlobalMap) -> IntArray:
    """The true landmark behind each global landmark (from its first source)."""
    out = np.full(len(gm), -1, np.int64)
    for i, src in enumerate(gm.sources):
        rid, local = next(iter(sorted(src.items())))
        out[i] = truth.true_ids(rid, np.array([local]))[0]
    return out


def global_map_error(run: MissionRun, truth: SourceTruth, gm: GlobalMap | None = None
                     ) -> dict[str, object]:
    """A global map (default: the run's final one) against the true landmarks: duplicates (two
    entries of one true landmark), which robots it holds, aligned RMSE and NEES, and the RMSE
    in the leader's frame when the leader's true start pose is known."""
    gm = run.global_map if gm is None else gm
    tids = global_true_ids(truth, gm)
    kinds = gm.kinds()
    out: dict[str, object] = {
        "leader_only": kinds.count("leader_only"),
        "follower_only": kinds.count("follower_only"), "fused": kinds.count("fused"),
        "robots_merged": list(gm.robots)}
    labelled = any(np.any(v >= 0) for v in truth.measurement_ids.values())
    if run.ids_are_labels or labelled:  # two entries of one known landmark
        out["duplicates"] = int(np.sum(tids >= 0) - np.unique(tids[tids >= 0]).size)
    sigma_w = run.settings.get("sigma_diameter_m")
    if not run.ids_are_labels and isinstance(sigma_w, int | float) and sigma_w > 0:
        # no truth needed: entries that look like one landmark mapped twice (widths within
        # 3 sigma of their difference)
        out["mapped_twice"] = mapped_twice(gm.map, 3.0 * math.sqrt(2.0) * float(sigma_w))
    out.update(map_error(truth, gm.map, run.leader_id, tids))
    if (note := truth.map_note()) is not None:
        out["map_score"] = note
    return out


def _rmse_xy(d: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def robot_metrics(run: MissionRun, truth: SourceTruth, robot_id: int) -> dict[str, object]:
    """One robot's figures: counts, and its trajectory and map errors where the truth has
    them."""
    tr = run.robots[robot_id]
    out: dict[str, object] = {"scans": tr.n_scans, "instants": int(tr.times_s.size),
                              "resamples": tr.n_resamples, "wall_s": tr.wall_s,
                              "duration_s": float(tr.times_s[-1] - tr.times_s[0])}
    out.update(trajectory_metrics(truth, robot_id, tr))
    gps = truth.gps.get(robot_id)
    if gps is not None:
        out.update(gps_metrics(gps, tr))
    out["map"] = map_error(truth, tr.map, robot_id)
    return out


def trajectory_metrics(truth: SourceTruth, robot_id: int, tr: RobotTrack) -> dict[str, object]:
    """A robot's trajectory errors on the instants its true poses cover (interpolated; the
    rest, a late start, an early end, gaps, reported by :meth:`SourceTruth.coverage`):
    ``ate_rmse_m`` after an SE(2) fit, and the errors in the robot's own frame where its true
    pose at its time origin is known (``own_frame`` says why not otherwise). Nothing is
    reported that was not computed: a robot whose truth covers fewer than two instants gets
    ``trajectory`` saying so."""
    cover = truth.coverage(robot_id, tr.times_s)
    if not cover:
        return {}
    out: dict[str, object] = {}
    true = truth.poses_in_frame(robot_id, tr.times_s)
    own = true is not None
    if true is None:
        true = truth.poses_world_at(robot_id, tr.times_s)
    assert true is not None
    ok = np.all(np.isfinite(true), axis=1)
    if ok.sum() < 2:
        out["trajectory"] = ("not scored: its true poses cover "
                             f"{int(ok.sum())} of its {ok.size} instants")
        return {**out, **cover}
    ate, T = absolute_trajectory_error(tr.est_pose, true)
    out.update({"ate_rmse_m": ate, "ate_alignment": T.tolist()})
    if tr.odo_pose is not None:
        out["odometry_ate_rmse_m"] = absolute_trajectory_error(tr.odo_pose, true)[0]
    if own:
        out["rmse_own_frame_m"] = _rmse_xy(tr.est_pose[ok, :2] - true[ok, :2])
        if tr.odo_pose is not None:
            out["odometry_rmse_own_frame_m"] = _rmse_xy(tr.odo_pose[ok, :2] - true[ok, :2])
    out["groundtruth_coverage"] = cover["groundtruth_coverage"]
    if own:
        out["pose_rmse_m"] = out["rmse_own_frame_m"]
    else:
        out["own_frame"] = ("not scored: the true poses start after the robot's first "
                            "odometry row, its frame's origin (ate_rmse_m needs no origin)")
    out.update({k: v for k, v in cover.items() if k != "groundtruth_coverage"})
    return out


def trajectory_note(truth: SourceTruth, robots: dict[str, dict[str, object]]) -> str:
    """``metrics.json``'s ``trajectory_error``: :meth:`SourceTruth.trajectory_note`, and for
    every robot whose truth does not cover its whole run, what was scored ("robot 1: scored
    98.7% of the trajectory; truth starts 0.023 s late")."""
    note = truth.trajectory_note()
    parts = []
    for r, m in robots.items():
        if "groundtruth_coverage" not in m:
            continue
        if "ate_rmse_m" not in m:
            parts.append(f"robot {r}: {m.get('trajectory')}")
            continue
        cov = m["groundtruth_coverage"]
        assert isinstance(cov, float)
        bits = [f"scored {100 * cov:.1f}% of the trajectory"] if cov < 1.0 else []
        late, early = m.get("groundtruth_starts_late_s"), m.get("groundtruth_ends_early_s")
        if isinstance(late, float):
            bits.append(f"truth starts {late:.3f} s late")
        if isinstance(early, float):
            bits.append(f"truth ends {early:.3f} s early")
        gaps = m.get("groundtruth_gaps_s")
        if isinstance(gaps, list):
            bits.append(f"{len(gaps)} gap(s) in the truth over {TRUTH_GAP_S:g} s")
        if bits:
            parts.append(f"robot {r}: " + "; ".join(bits))
    if not parts:
        return note
    if note.startswith("computed per robot"):
        have = [r for r, m in robots.items() if "ate_rmse_m" in m]
        note = ("computed per robot (ate_rmse_m)" if len(have) == len(robots) else
                f"computed for robot(s) {', '.join(have) or 'none'} (ate_rmse_m)")
    return note + "; " + "; ".join(parts)


def robot_gps_fits(run: MissionRun) -> dict[int, GpsFit]:
    """Each robot's SE(2) fit onto its own GPS fixes (:meth:`~mrslam.scoring.gps.GpsTruth.fit`,
    what ``gps_rmse_m`` scores), by id; robots without GPS, or with fewer than 3 fixes matching
    their estimate in time, left out."""
    gps = {} if run.truth is None else run.truth.gps
    out = {}
    for r, tr in run.robots.items():
        if r in gps:
            try:
                out[r] = gps[r].fit(tr.times_s, tr.est_pose[:, :2])
            except InputError:
                continue
    return out


def gps_metrics(gps: GpsTruth, tr: RobotTrack) -> dict[str, object]:
    """A robot's positions against its GPS fixes after the SE(2) fit
    (:meth:`~mrslam.scoring.gps.GpsTruth.fit`), and its dead reckoning's the same way."""
    try:
        fit = gps.fit(tr.times_s, tr.est_pose[:, :2])
    except InputError as exc:
        return {"gps": f"not scored: {exc}"}
    out: dict[str, object] = {"gps_rmse_m": fit.rmse_m, "gps_fixes_used": int(fit.t_s.size),
                              "gps_max_error_m": float(np.max(fit.errors_m))}
    if tr.odo_pose is not None:
        out["odometry_gps_rmse_m"] = gps.fit(tr.times_s, tr.odo_pose[:, :2]).rmse_m
    return out


def transform_metrics(run: MissionRun, truth: SourceTruth) -> dict[str, dict[str, object]]:
    """Each accepted transform with its error against the true start poses and against the
    transform the final maps imply (None where the truth cannot say, or the run lacks the
    follower's final map: a networked leader's)."""
    out: dict[str, dict[str, object]] = {}
    lead = run.robots[run.leader_id].map
    for r, T in run.transforms.items():
        Tt = truth.T_true(run.leader_id, r)
        Ti = None if r not in run.robots else implied_transform(truth, lead, run.robots[r].map)
        out[str(r)] = {"T": T.tolist(),
                       "T_true": None if Tt is None else Tt.tolist(),
                       "error_abs": None if Tt is None else transform_error(T, Tt).tolist(),
                       "T_implied": None if Ti is None else Ti.tolist(),
                       "error_implied_abs": None if Ti is None
                       else transform_error(T, Ti).tolist()}
    return out


def score(run: MissionRun, truth: SourceTruth | None) -> dict[str, object]:
    """The mission's report (``metrics.json``): counts, the global map, every robot and every
    transform, each scored as far as ``truth`` allows; ``trajectory_error`` and
    ``global_map.map_score`` say what it cannot score."""
    if truth is None:
        truth = SourceTruth.empty(run.source, tuple(run.robots), run.t0_s)
    refused = sum(1 for e in run.arrivals if e.success and not e.accepted)
    robots = {str(r): robot_metrics(run, truth, r) for r in run.robots}
    return {
        "name": run.name,
        "dataset": str(truth.path),
        "estimator": run.estimator,
        "seed": run.seed,
        "strategy": run.strategy,
        "leader_id": run.leader_id,
        "robots_run": list(run.robots),
        "recorded_s": run.recorded_s,
        "wall_s": run.wall_s,
        "speedup": run.recorded_s / run.wall_s if run.wall_s > 0 else float("nan"),
        "unknown_barcodes_dropped": truth.n_unknown_barcodes,
        "encounters": sum(1 for e in run.arrivals if e.kind == "encounter"),
        "map_messages": len(run.arrivals),
        "transforms_refused": refused,
        "global_map": global_map_error(run, truth),
        "trajectory_error": trajectory_note(truth, robots),
        "robots": robots,
        "transforms": transform_metrics(run, truth),
    }


__all__ = ["global_map_error", "global_true_ids", "implied_transform", "map_error",
           "robot_metrics", "score", "trajectory_metrics", "trajectory_note",
           "transform_metrics"]
