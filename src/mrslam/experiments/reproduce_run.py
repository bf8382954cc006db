"""One reproduction run: its world (the controlled-overlap landmarks), its resolved scenario and
its record (every method's transform and merged-map error at every rendezvous, the global map)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from mrslam import __version__
from mrslam.arrays import FloatArray
from mrslam.config import ScenarioConfig, SignatureConfig
from mrslam.errors import InputError
from mrslam.experiments.records import RUN_SCHEMA
from mrslam.experiments.reproduce_specs import SIGNATURES, OverlapLayout, RunSpec
from mrslam.geometry import transform_error
from mrslam.io.scenario import config_from_mapping, deep_update, load_config, load_scenario
from mrslam.merge import MapMerger
from mrslam.sim.scenario import Scenario, build_scenario, rng_for

# ------------------------------------------------------------------------------------ worlds


def _box_points(rng: np.random.Generator, n: int, box: tuple[float, float, float, float],
                min_sep: float) -> FloatArray:
    """``n`` points uniform in ``box`` at least ``min_sep`` apart (rejection sampling)."""
    x0, x1, y0, y1 = box
    pts = np.zeros((0, 2))
    tries = 0
    while pts.shape[0] < n:
        tries += 1
        if tries > 1000 * max(n, 1):
            raise InputError(f"cannot place {n} landmarks {min_sep} m apart in box {box}")
        p = rng.uniform((x0, y0), (x1, y1))
        if pts.shape[0] == 0 or np.min(np.hypot(*(pts - p).T)) >= min_sep:
            pts = np.vstack([pts, p])
    return pts


def overlap_world(n_shared: int, rng: np.random.Generator, signature: SignatureConfig,
                  layout: OverlapLayout | None = None) -> tuple[FloatArray, list[str]]:
    """The controlled-overlap world: landmarks ``(N, 4)`` columns x, y, z, width [m] and the
    group of each (``leader_only``, ``follower_only``, ``shared``).

    ``n_shared`` landmarks lie in the meeting box both robots see; the others lie where only one
    robot's sensor reaches (see ``configs/reproduce/two_robot_overlap.toml``).
    """
    lay = layout or OverlapLayout()
    groups = [("leader_only", lay.n_leader_only, lay.leader_box),
              ("follower_only", lay.n_follower_only, lay.follower_box),
              ("shared", int(n_shared), lay.shared_box)]
    xy = np.vstack([_box_points(rng, n, box, lay.min_separation_m) for _, n, box in groups])
    names = [g for g, n, _ in groups for _ in range(n)]
    n = xy.shape[0]
    z = rng.uniform(signature.z_min_m, signature.z_max_m, n)
    width = rng.uniform(signature.width_min_m, signature.width_max_m, n)
    return np.column_stack([xy, z, width]), names


def spec_scenario(spec: RunSpec) -> tuple[Scenario, FloatArray | None, list[str] | None]:
    """The resolved scenario of a run, with the generated landmarks (controlled overlap)."""
    # the paper's estimator, Fig. 3's choice below the overlap threshold and the fit's own
    # transform covariance, whatever the scenario file's defaults (the missions' files set the
    # smoother, `team.low_overlap` and `team.transform_covariance` for `make run`)
    overrides: dict[str, Any] = {"seed": spec.seed, "filter": {"estimator": "fastslam"},
                                 "team": {"low_overlap": "inter_robot",
                                          "transform_covariance": "relative"}}
    if spec.noise_m is not None:
        sensor = spec.noise_sensor or "both"
        if sensor in ("landmark", "both"):
            overrides["sensor"] = {"sigma_range_m": spec.noise_m}
        if sensor in ("inter_robot", "both"):
            overrides["inter_robot"] = {"sigma_range_m": spec.noise_m}
    if spec.signature is not None:
        overrides["signature"] = spec.signature
    if spec.refine is not None:
        overrides["alignment"] = {"refine": spec.refine}
    if spec.map_method is not None:
        # Table I compares the combinations themselves, eq. 15's covariance included
        overrides["map"] = {"method": spec.map_method, "handoff_covariance": "combination"}
    if spec.overlap is None:
        return load_scenario(spec.config, overrides), None, None
    data = load_config(spec.config).model_dump()
    deep_update(data, overrides)
    cfg: ScenarioConfig = config_from_mapping(data, source=spec.config)
    table, groups = overlap_world(spec.overlap, rng_for(spec.seed, "reproduce.world"),
                                  cfg.world.signature, spec.layout)
    return build_scenario(cfg, table), table, groups


# ------------------------------------------------------------------------------ one run


def _method_entry(result: Any, rec: Any, T: Any, success: bool, reason: str,
                  cov: Any = None) -> dict[str, Any]:
    """One method's transform at one rendezvous, its error and the merged map's landmark error.

    A failed method falls back to the identity (no alignment): its error is then ``|T_true|``,
    i.e. 100 % relative error, as the paper's Table II reports for data association on disjoint
    maps. Every method is merged the same way (no transform-uncertainty inflation unless the
    selector's covariance is given).
    """
    from mrslam.team.mission import merge_config

    T_used = np.asarray(T, dtype=float) if success else np.zeros(3)
    cfg = result.scenario.config
    merger = MapMerger(rec.leader_map, merge_config(cfg.team, cfg.filter.association == "known"))
    if len(rec.message.map):
        gm = merger.update_follower(rec.message.map, T_used, cov if success else None)
    else:
        gm = merger.global_map
    err = result.global_map_error(gm)
    return {
        "success": bool(success),
        "reason": reason,
        "T": T_used.tolist(),
        "error_abs": transform_error(T_used, rec.T_true).tolist(),
        "landmark_rmse_m": err.get("landmark_rmse_m"),
        "landmark_rmse_x_m": err.get("landmark_rmse_x_m"),
        "landmark_rmse_y_m": err.get("landmark_rmse_y_m"),
        "global_landmarks": err.get("landmarks"),
        "duplicates": err.get("duplicates"),
    }


def _by_signature(result: Any, rec: Any, methods: Mapping[str, Any]) -> dict[str, Any]:
    """The overlap Fig. 3 counts under each signature and what the paper's selector then picks
    (data association when the count reaches ``thr`` and RANSAC succeeds, else the inter-robot
    observation, as :func:`mrslam.align.select.align_maps` falls back)."""
    from mrslam.align import OverlapConfig, choose_method, count_overlap

    team = result.scenario.config.team
    out: dict[str, Any] = {}
    for sig in SIGNATURES:
        cfg = OverlapConfig(signature_threshold_m=team.overlap_signature_threshold_m,
                            components=sig)
        n = (count_overlap(rec.leader_map, rec.message.map, cfg)
             if len(rec.leader_map) and len(rec.message.map) else 0)
        decision = choose_method(n, team.overlap_threshold)
        method = decision
        if decision == "data_association" and not methods["data_association"]["success"]:
            method = "inter_robot"
        out[sig] = {"overlap": int(n), "decision": decision, "method": method}
    return out


def _other_refinement(result: Any, rec: Any) -> dict[str, Any]:
    """Data association with the Gauss-Newton refinement switched the other way."""
    from mrslam.align import ransac_align
    from mrslam.team.mission import selection_config

    cfg = selection_config(result.scenario.config).ransac
    other = cfg.model_copy(update={"refine": not cfg.refine})
    if len(rec.leader_map) == 0 or len(rec.message.map) == 0:
        return _method_entry(result, rec, None, False, "an empty map")
    res = ransac_align(rec.leader_map, rec.message.map, other)
    return _method_entry(result, rec, res.T, bool(res.success), str(res.reason))


def _pose_error(result: Any, rec: Any) -> list[float]:
    """``(|dx|, |dy|, |dtheta|)`` of the follower's sent pose against its true pose (its own
    frame): the pose that belongs to the map it sends (Table I)."""
    true = result.sim.robots[rec.follower_id].true_pose_local
    return transform_error(np.asarray(rec.message.pose), true[min(rec.step, len(true) - 1)]
                           ).tolist()


def _map_implied(rec: Any, T_da: Any, da_success: bool) -> dict[str, Any] | None:
    """The transform the two maps themselves imply: the SE(2) least-squares fit of the
    follower's estimated landmarks onto the leader's at the landmarks both mapped (true ids,
    known association). Its error against the truth is what each robot's own map drift leaves
    to any alignment from landmarks; data association's distance to it is the method's own
    error. None when fewer than two landmarks are shared."""
    from mrslam.scoring.metrics import umeyama_se2

    lm, fm = rec.leader_map, rec.message.map
    shared, il, jf = np.intersect1d(lm.ids, fm.ids, return_indices=True)
    if shared.size < 2:
        return None
    T_map = umeyama_se2(fm.means[jf], lm.means[il])
    out: dict[str, Any] = {"shared": int(shared.size), "T": T_map.tolist(),
                           "error_abs": transform_error(T_map, rec.T_true).tolist()}
    if da_success:
        out["da_vs_map_abs"] = transform_error(np.asarray(T_da, float), T_map).tolist()
    return out


def _rendezvous_entry(result: Any, rec: Any) -> dict[str, Any]:
    methods: dict[str, Any] = {}
    for name in ("data_association", "inter_robot", "fused"):
        alt = rec.alternatives.get(name, {"success": False, "reason": "not available"})
        methods[name] = _method_entry(result, rec, alt.get("T"), bool(alt.get("success")),
                                      str(alt.get("reason", "")))
    methods["selector"] = _method_entry(result, rec, rec.T, bool(rec.success), rec.reason,
                                        rec.cov if rec.success else None)
    refine = bool(result.scenario.config.alignment.refine)
    methods["data_association_refined" if not refine else "data_association_unrefined"] = (
        _other_refinement(result, rec))
    methods["data_association_refined" if refine else "data_association_unrefined"] = (
        methods["data_association"])
    return {
        "index": rec.index,
        "time_s": rec.time_s,
        "follower_id": rec.follower_id,
        "overlap": rec.overlap,
        "overlap_true": rec.overlap_true,
        "signature": result.scenario.config.signature,
        "refine": refine,
        "by_signature": _by_signature(result, rec, methods),
        "pose_follower": np.asarray(rec.message.pose).tolist(),
        "pose_follower_error": _pose_error(result, rec),
        "decision": rec.decision,
        "method": rec.method,
        "reason": rec.reason,
        "success": bool(rec.success),
        "T": np.asarray(rec.T).tolist(),
        "T_true": np.asarray(rec.T_true).tolist(),
        # the leader's own acceptance of the selector's transform for its global map and the
        # robot-robot measurement gate's account (beyond the paper; "" without a measurement)
        "accepted": bool(rec.accepted),
        "check": str(rec.check),
        "robot_gate": str(rec.robot_gate),
        "map_implied": _map_implied(rec, methods["data_association"]["T"],
                                    methods["data_association"]["success"]),
        "leader_map_landmarks": rec.leader_map_size,
        "follower_map_landmarks": rec.follower_map_size,
        "methods": methods,
    }


def _global_map_entry(result: Any, every: int = 20) -> dict[str, Any]:
    """The final global map, the true landmarks and the paths, for the report's figure."""
    gm = result.global_map
    leader = result.leader_id
    paths: dict[str, Any] = {}
    true_paths: dict[str, Any] = {}
    for rid in sorted(result.runners):
        est = result.estimated_path_in_leader_frame(rid)
        if est is not None:
            paths[str(rid)] = np.asarray(est)[::every].tolist()
        true_paths[str(rid)] = np.asarray(result.true_path_in_leader_frame(rid))[::every].tolist()
    return {
        "leader_id": leader,
        "means_m": gm.map.means.tolist(),
        "covs_m2": gm.map.covs.tolist(),
        "kinds": list(gm.kinds()),
        "sources": [{str(k): int(v) for k, v in s.items()} for s in gm.sources],
        "true_landmarks_m": result.sim.landmarks_in_frame(leader).tolist(),
        "paths_m": paths,
        "true_paths_m": true_paths,
        "robots": sorted(int(r) for r in result.runners),
        "error": result.global_map_error(),
    }


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run one experiment run and return its record (deterministic given the spec, except the
    ``timing`` entry)."""
    from mrslam.team import run_mission

    t0 = time.perf_counter()
    scenario, table, groups = spec_scenario(spec)
    result = run_mission(scenario)
    record: dict[str, Any] = {
        "schema": RUN_SCHEMA,
        "run_id": spec.run_id,
        "status": "ok",
        "spec": spec.to_dict(),
        "seed": spec.seed,
        "package": {"name": "mrslam", "version": __version__},
        "config": scenario.config.model_dump(mode="json"),
        "landmarks": None if table is None else {
            "columns": ["x_m", "y_m", "z_m", "width_m"], "rows": table.tolist(),
            "groups": groups},
        "result": {
            "rendezvous": [_rendezvous_entry(result, rec) for rec in result.rendezvous],
        },
    }
    if spec.overlap is None:
        record["result"]["global_map"] = _global_map_entry(result)
    record["timing"] = {"wall_s": time.perf_counter() - t0}
    return record
