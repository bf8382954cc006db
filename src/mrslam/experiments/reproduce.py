"""The paper's experiments (sections V and VI) as independent, seeded, recorded runs.

Experiments (names for ``mrslam reproduce``):

- ``map_combination`` (Table I): the controlled-overlap scenario at ``table1_overlap`` shared
  landmarks, with each robot's single map taken as the maximum-weight particle's, the paper's
  weighted combination (eq. 14-15) or the moment-matched mixture.
- ``overlap`` (Tables II, III, the overlap figure and the crossing point): the same scenario with
  ``K`` shared landmarks for every ``K`` of ``overlaps``.
- ``noise`` (Fig. 2a-c): ``noise_overlap`` shared landmarks, the range noise of the landmark
  sensor only (2a), of the inter-robot sensor only (2b) or of both (2c) swept over ``noises_m``,
  bearing noise fixed.
- ``two_robots`` / ``four_robots`` (sections VI.A, VI.B): the missions of
  ``configs/two_robots.toml`` and ``configs/four_robots.toml``.

Every run uses the design's ``signature`` (the paper's: width alone) and ``refine`` (the paper's:
no Gauss-Newton refinement of RANSAC's winner); each rendezvous also records the overlap counted
under both signatures, what Fig. 3's selector picks under each, and data association with the
refinement switched the other way, so the report compares them on the same maps.

The controlled-overlap scenario (``configs/reproduce/two_robot_overlap.toml``): robot 1 drives
east along ``y = 0``, robot 2 south along ``x = 100``; they meet once near ``(93, 7)``.
:func:`overlap_world` places landmarks only robot 1 can see, landmarks only robot 2 can see and
``K`` landmarks in the meeting box both see before the rendezvous, so ``K`` is the overlap; the
true overlap of the two maps is recorded per run.

Each run is a :class:`RunSpec` (experiment, parameters, seed) and :func:`run_one` turns it into a
JSON-able record: the spec, the resolved config, the generated landmarks, the package version and
the results. :func:`run_sweep` runs specs on any :class:`concurrent.futures.Executor`, writes one
``runs/<run_id>.json`` per run as it finishes, skips runs already written (resume) and records a
run that raises with its error instead of stopping.
"""

from __future__ import annotations

import logging
import os
import re
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed, wait
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from mrslam import __version__
from mrslam.config import ScenarioConfig, SignatureConfig
from mrslam.errors import InputError, MrSlamError, NetworkError
from mrslam.experiments.records import RUN_SCHEMA, record_digest, valid_record
from mrslam.geometry import transform_error
from mrslam.io.results import write_json
from mrslam.io.scenario import config_from_mapping, deep_update, load_config, load_scenario
from mrslam.merge import MapMerger
from mrslam.sim.scenario import Scenario, build_scenario, rng_for

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

REPO_CONFIGS = Path(__file__).resolve().parents[3] / "configs"
#: the experiments, in report order
EXPERIMENTS: tuple[str, ...] = ("map_combination", "overlap", "noise", "two_robots",
                                "four_robots")
#: the alignment estimates every run evaluates
METHODS: tuple[str, ...] = ("data_association", "inter_robot", "selector", "fused")
MAP_METHODS: tuple[str, ...] = ("max_weight", "weighted", "moment_matched")
#: which sensor's range noise the ``noise`` experiment sweeps (Fig. 2a, 2b, 2c)
NOISE_SENSORS: tuple[str, ...] = ("landmark", "inter_robot", "both")
SIGNATURES: tuple[Literal["width", "width_z"], ...] = ("width", "width_z")
SWEEP_SCHEMA = "mrslam.reproduce.sweep/2"


@dataclass(frozen=True)
class OverlapLayout:
    """Where :func:`overlap_world` puts landmarks (metres, world frame = robot 1's frame).

    Attributes:
        leader_box: ``(xmin, xmax, ymin, ymax)`` of the landmarks only robot 1 sees.
        follower_box: the same for robot 2.
        shared_box: the meeting box both robots see before they meet.
        n_leader_only: landmarks in ``leader_box``.
        n_follower_only: landmarks in ``follower_box``.
        min_separation_m: minimum distance between landmarks of one box.
    """

    leader_box: tuple[float, float, float, float] = (2.0, 62.0, -10.0, 10.0)
    follower_box: tuple[float, float, float, float] = (90.0, 110.0, 38.0, 98.0)
    shared_box: tuple[float, float, float, float] = (91.0, 112.0, -10.0, 10.0)
    n_leader_only: int = 20
    n_follower_only: int = 20
    min_separation_m: float = 1.5


@dataclass(frozen=True)
class Design:
    """The experiment grids (defaults: the full report).

    Attributes:
        base_config: the controlled-overlap base scenario (TOML).
        layout: its landmark layout.
        overlaps: shared landmark counts of the ``overlap`` experiment (0 to 40).
        table1_overlap: shared landmarks of the ``map_combination`` experiment.
        table2_overlaps: (very little, large) overlap of Table II.
        table3_overlaps: the two overlaps of Table III.
        noise_overlap: shared landmarks of the ``noise`` experiment.
        noises_m: range noise values [m] of Fig. 2 (0.01 to 10, log-spaced).
        noise_sensors: the sensors whose range noise is swept (Fig. 2a, 2b, 2c).
        map_methods: the single-map choices of Table I.
        signature: the overlap signature of every run (``"width"``: the paper's).
        refine: Gauss-Newton refinement of RANSAC's winner in every run (False: the paper's).
        missions: experiment name -> mission scenario file.
    """

    base_config: str = str(REPO_CONFIGS / "reproduce" / "two_robot_overlap.toml")
    layout: OverlapLayout = field(default_factory=OverlapLayout)
    overlaps: tuple[int, ...] = (0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 26, 30, 33, 36, 40)
    table1_overlap: int = 22
    table2_overlaps: tuple[int, int] = (2, 33)
    table3_overlaps: tuple[int, int] = (22, 33)
    noise_overlap: int = 22
    noises_m: tuple[float, ...] = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)
    noise_sensors: tuple[str, ...] = NOISE_SENSORS
    map_methods: tuple[str, ...] = MAP_METHODS
    signature: str = "width"
    refine: bool = False
    missions: Mapping[str, str] = field(default_factory=lambda: {
        "two_robots": str(REPO_CONFIGS / "two_robots.toml"),
        "four_robots": str(REPO_CONFIGS / "four_robots.toml")})

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["missions"] = dict(self.missions)
        return d


@dataclass(frozen=True)
class RunSpec:
    """One run: an experiment, its parameters and the seed (everything a run depends on).

    Attributes:
        experiment: one of :data:`EXPERIMENTS`.
        seed: the scenario seed (world, simulation and filter streams derive from it).
        config: the scenario file.
        overlap: shared landmarks (controlled-overlap experiments), else None.
        noise_m: range noise [m] of the ``noise_sensor``, None for the file's value.
        noise_sensor: ``landmark``, ``inter_robot`` or ``both`` (with ``noise_m``).
        map_method: the single-map choice, None for the file's.
        layout: the landmark layout (controlled-overlap experiments), else None.
        signature: the overlap signature, None for the file's.
        refine: RANSAC's Gauss-Newton refinement, None for the file's.
    """

    experiment: str
    seed: int
    config: str
    overlap: int | None = None
    noise_m: float | None = None
    map_method: str | None = None
    layout: OverlapLayout | None = None
    noise_sensor: str | None = None
    signature: str | None = None
    refine: bool | None = None

    @property
    def run_id(self) -> str:
        """A file-name-safe identifier, unique within a sweep."""
        parts = [self.experiment]
        if self.map_method is not None:
            parts.append(self.map_method)
        if self.overlap is not None:
            parts.append(f"K{self.overlap:02d}")
        if self.noise_m is not None:
            parts.append(f"{self.noise_sensor or 'both'}{self.noise_m:g}m")
        parts.append(f"s{self.seed:03d}")
        return "-".join(parts)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunSpec:
        lay = d.get("layout")
        layout = None
        if lay is not None:
            fields: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                                      for k, v in lay.items()}
            layout = OverlapLayout(**fields)
        return cls(experiment=str(d["experiment"]), seed=int(d["seed"]), config=str(d["config"]),
                   overlap=d.get("overlap"), noise_m=d.get("noise_m"),
                   map_method=d.get("map_method"), layout=layout,
                   noise_sensor=d.get("noise_sensor"), signature=d.get("signature"),
                   refine=d.get("refine"))


def check_experiments(names: Sequence[str]) -> tuple[str, ...]:
    """The requested experiments in report order (all when empty); unknown names raise."""
    bad = [n for n in names if n not in EXPERIMENTS]
    if bad:
        raise InputError(f"unknown experiment {bad[0]!r} (choose from {', '.join(EXPERIMENTS)})")
    return tuple(e for e in EXPERIMENTS if not names or e in names)


def default_runs(quick: bool) -> dict[str, int]:
    """Runs per grid cell: the full report, or ``--quick``'s fewer runs."""
    if quick:
        return {"map_combination": 10, "overlap": 10, "noise": 8, "two_robots": 2,
                "four_robots": 2}
    return {"map_combination": 50, "overlap": 50, "noise": 30, "two_robots": 10,
            "four_robots": 10}


def plan_runs(experiments: Sequence[str] = (), runs: int | None = None, quick: bool = False,
              design: Design | None = None) -> list[RunSpec]:
    """Every run of the requested experiments.

    Args:
        experiments: names from :data:`EXPERIMENTS` (empty: all).
        runs: runs per grid cell (seeds ``1..runs``); None: :func:`default_runs`.
        quick: use the quick defaults when ``runs`` is None.
        design: the grids (default :class:`Design`).
    """
    names = check_experiments(experiments)
    if runs is not None and runs < 1:
        raise InputError(f"--runs must be >= 1, got {runs}")
    design = design or Design()
    per = default_runs(quick) if runs is None else dict.fromkeys(EXPERIMENTS, runs)
    check_design(design)
    base, lay = design.base_config, design.layout
    common: dict[str, Any] = {"signature": design.signature, "refine": bool(design.refine)}
    specs: list[RunSpec] = []
    for name in names:
        seeds = range(1, per[name] + 1)
        if name == "map_combination":
            specs += [RunSpec(name, s, base, overlap=design.table1_overlap, map_method=m,
                              layout=lay, **common) for m in design.map_methods for s in seeds]
        elif name == "overlap":
            specs += [RunSpec(name, s, base, overlap=k, layout=lay, **common)
                      for k in design.overlaps for s in seeds]
        elif name == "noise":
            specs += [RunSpec(name, s, base, overlap=design.noise_overlap, noise_m=float(n),
                              noise_sensor=sensor, layout=lay, **common)
                      for sensor in design.noise_sensors for n in design.noises_m
                      for s in seeds]
        else:
            specs += [RunSpec(name, s, design.missions[name], **common) for s in seeds]
    return specs


def check_design(design: Design) -> None:
    """The design's choices are known ones (one line naming the field otherwise)."""
    if design.signature not in SIGNATURES:
        raise InputError(f"Design.signature: expected one of {', '.join(SIGNATURES)}, got "
                         f"{design.signature!r}")
    if not isinstance(design.refine, bool):
        raise InputError(f"Design.refine: expected true or false, got {design.refine!r}")
    bad = [s for s in design.noise_sensors if s not in NOISE_SENSORS]
    if bad:
        raise InputError(f"Design.noise_sensors: unknown sensor {bad[0]!r} (choose from "
                         f"{', '.join(NOISE_SENSORS)})")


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


# ---------------------------------------------------------------------------- the sweep

Task = Callable[[RunSpec], dict[str, Any]]


def error_record(spec: RunSpec, exc: BaseException, tb: str = "") -> dict[str, Any]:
    """The record of a run that raised (the sweep goes on)."""
    return {
        "schema": RUN_SCHEMA,
        "run_id": spec.run_id,
        "status": "error",
        "spec": spec.to_dict(),
        "seed": spec.seed,
        "package": {"name": "mrslam", "version": __version__},
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": tb,
    }


def guarded(task: Task, spec: RunSpec) -> dict[str, Any]:
    """``task(spec)``, or the error record if it raises (runs on the worker)."""
    try:
        return task(spec)
    except Exception as exc:
        return error_record(spec, exc, traceback.format_exc())


def run_path(out_dir: Path, spec: RunSpec) -> Path:
    return Path(out_dir) / "runs" / f"{spec.run_id}.json"


def write_record(path: Path, rec: dict[str, Any]) -> None:
    """Write a run record atomically with its digest."""
    write_json(path, {**rec, "digest": record_digest(rec)})


def load_record(path: Path) -> dict[str, Any] | None:
    """A run file, or None when it is missing, unreadable, of an older schema or edited (its
    digest does not match): such a run is recomputed. A torn write cannot happen."""
    import json

    try:
        rec = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    if not valid_record(rec):
        log.warning("run file %s is edited or of an older schema: it will be recomputed", path)
        return None
    return rec if isinstance(rec, dict) else None


def is_done(rec: dict[str, Any] | None, spec: RunSpec, retry_failed: bool = True) -> bool:
    """Whether a stored record already answers ``spec`` (same spec; ok, or failed and failures
    are not retried)."""
    if rec is None or rec.get("spec") != _jsonable_spec(spec):
        return False
    return rec.get("status") == "ok" or not retry_failed


def _jsonable_spec(spec: RunSpec) -> Any:
    import json

    return json.loads(json.dumps(spec.to_dict()))


@dataclass
class SweepSummary:
    """What a sweep did: runs planned, reused from an earlier sweep, computed and failed."""

    planned: int = 0
    reused: int = 0
    computed: int = 0
    failed: int = 0
    failed_ids: list[str] = field(default_factory=list)
    wall_s: float = 0.0


def write_manifest(out_dir: Path, specs: Sequence[RunSpec], design: Design | None,
                   command: str = "") -> list[str]:
    """``sweep.json``: the design, the run ids of the report, the package version and the
    commands. A folder's earlier runs stay in the report (a partial or ``--quick`` run merges
    into a fuller report, never replaces it): run ids of the previous manifest whose files are
    valid records are kept after the new plan. Returns the run ids."""
    import json

    out_dir = Path(out_dir)
    path = out_dir / "sweep.json"
    new = [s.run_id for s in specs]
    kept: list[str] = []
    commands: list[str] = []
    try:
        old = json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, ValueError):
        old = {}
    if isinstance(old, dict) and old.get("schema") == SWEEP_SCHEMA:
        seen = set(new)
        for rid in old.get("runs", []):
            if isinstance(rid, str) and rid not in seen and re.fullmatch(r"[\w.\-]+", rid):
                if load_record(out_dir / "runs" / f"{rid}.json") is not None:
                    kept.append(rid)
                    seen.add(rid)
        commands = [c for c in old.get("commands", []) if isinstance(c, str)]
    if command and command not in commands:
        commands.append(command)
    runs = new + kept
    experiments = {s.experiment for s in specs} | {rid.split("-")[0] for rid in kept}
    write_json(path, {
        "schema": SWEEP_SCHEMA,
        "package": {"name": "mrslam", "version": __version__},
        "command": command,
        "commands": commands,
        "design": (design or Design()).to_dict(),
        "experiments": sorted(experiments & set(EXPERIMENTS), key=EXPERIMENTS.index),
        "runs": runs,
    })
    return runs


def run_sweep(specs: Sequence[RunSpec], out_dir: Path, executor: Executor,
              task: Task = run_one, *, retry_failed: bool = True,
              on_done: Callable[[dict[str, Any], SweepSummary], None] | None = None
              ) -> SweepSummary:
    """Run every spec not already recorded in ``out_dir/runs`` and record each as it finishes.

    Args:
        specs: the runs (run ids must be unique).
        out_dir: the result folder; records go to ``runs/<run_id>.json`` (atomic writes).
        executor: any :class:`concurrent.futures.Executor` (process pool, Dask, threads).
        task: the run function (picklable for process executors).
        retry_failed: recompute runs recorded as failed.
        on_done: called after each run is recorded (progress bars).

    Returns:
        The :class:`SweepSummary`. A run that raises, on the worker or in transit, is recorded
        with ``status: error`` and its message; the others go on.
    """
    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        raise InputError("run ids must be unique within a sweep")
    t0 = time.perf_counter()
    summary = SweepSummary(planned=len(specs))
    todo: list[RunSpec] = []
    for s in specs:
        if is_done(load_record(run_path(out_dir, s)), s, retry_failed):
            summary.reused += 1
        else:
            todo.append(s)
    log.info("sweep: %d runs, %d already recorded, %d to run", len(specs), summary.reused,
             len(todo))
    futures: dict[Future[dict[str, Any]], RunSpec] = {}
    recorded: set[Future[dict[str, Any]]] = set()

    def record(fut: Future[dict[str, Any]]) -> None:
        spec = futures[fut]
        recorded.add(fut)
        try:
            rec = fut.result()
        except Exception as exc:  # the worker died or the result could not be transferred
            rec = error_record(spec, exc, traceback.format_exc())
        write_record(run_path(out_dir, spec), rec)
        summary.computed += 1
        if rec.get("status") != "ok":
            summary.failed += 1
            summary.failed_ids.append(spec.run_id)
            log.warning("run %s failed: %s", spec.run_id, rec.get("error"))
        if on_done is not None:
            on_done(rec, summary)

    try:
        with stop_on_signals():
            for s in todo:
                futures[executor.submit(guarded, task, s)] = s
            for fut in as_completed(futures):
                record(fut)
    except SweepInterrupted:
        _stop_executor(executor, futures, recorded, record)
        summary.wall_s = time.perf_counter() - t0
        raise SweepInterrupted(f"interrupted: {summary.computed} runs computed and recorded, "
                               f"{summary.reused} reused; run the same command again to "
                               "resume", summary) from None
    summary.wall_s = time.perf_counter() - t0
    return summary


class SweepInterrupted(MrSlamError):
    """SIGINT or SIGTERM stopped a sweep; every finished run is recorded."""

    def __init__(self, message: str = "interrupted", summary: SweepSummary | None = None
                 ) -> None:
        super().__init__(message)
        self.summary = summary


@contextmanager
def stop_on_signals() -> Iterator[None]:
    """Turn SIGINT and SIGTERM into :class:`SweepInterrupted` in the main thread (elsewhere a
    no-op); the previous handlers come back on exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        raise SweepInterrupted(f"interrupted by {signal.Signals(signum).name}")

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def _stop_executor(executor: Executor, futures: Mapping[Future[dict[str, Any]], RunSpec],
                   recorded: set[Future[dict[str, Any]]],
                   record: Callable[[Future[dict[str, Any]]], None],
                   grace_s: float = 5.0) -> None:
    """Cancel the queued runs, record those that finish within ``grace_s`` and terminate the
    workers of a local process pool that are still busy (no orphan process is left)."""
    with _ignoring_signals():
        for fut in futures:
            fut.cancel()
        running = [f for f in futures if not f.cancelled() and f not in recorded]
        done, _ = wait(running, timeout=grace_s)
        for fut in done:
            if fut not in recorded and not fut.cancelled() and fut.exception() is None:
                record(fut)
        if isinstance(executor, ProcessPoolExecutor):
            procs = list((executor._processes or {}).values())
            for p in procs:
                if p.is_alive():
                    p.terminate()
            executor.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.join(timeout=grace_s)
                if p.is_alive():
                    p.kill()
                    p.join(timeout=grace_s)
        else:
            executor.shutdown(wait=False, cancel_futures=True)


@contextmanager
def _ignoring_signals() -> Iterator[None]:
    """A repeated SIGINT/SIGTERM while a sweep shuts down does not cut the clean-up short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT,
                                                                     signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def _worker_init() -> None:
    """Pool workers leave SIGINT to the parent (which stops them) and die on SIGTERM."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


SCHEDULER_RE = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):(\d{1,5})$")


def check_scheduler(address: str) -> str:
    """A Dask scheduler address ``tcp://HOST:PORT`` (or ``tls://``); anything else raises."""
    m = SCHEDULER_RE.match(address.strip())
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise InputError(f"bad scheduler address {address!r} (expected tcp://HOST:PORT)")
    return address.strip()


@contextmanager
def open_executor(workers: int | None = None, scheduler: str | None = None,
                  timeout_s: float = 10.0) -> Iterator[Executor]:
    """A local process pool (``workers`` processes, default the number of cores), or the
    executor of a Dask cluster when ``scheduler`` is given (needs the ``dist`` extra)."""
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    if scheduler is None:
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                                 initializer=_worker_init) as pool:
            yield pool
        return
    address = check_scheduler(scheduler)
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler needs the 'distributed' package: "
                         "pip install 'mrslam[dist]'") from None
    try:
        client = Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        raise NetworkError(f"cannot connect to the Dask scheduler at {address} ({exc})"
                           ) from None
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()


@dataclass(frozen=True)
class ReproduceResult:
    """A finished ``reproduce``: the folder, the sweep summary and the report files."""

    out_dir: Path
    summary: SweepSummary
    report_md: Path
    report_html: Path
    figures: tuple[Path, ...]


def reproduce(out_dir: Path, experiments: Sequence[str] = (), runs: int | None = None,
              quick: bool = False, executor: Executor | None = None, workers: int | None = None,
              scheduler: str | None = None, design: Design | None = None, command: str = "",
              on_start: Callable[[int, int], None] | None = None,
              on_done: Callable[[dict[str, Any], SweepSummary], None] | None = None
              ) -> ReproduceResult:
    """Plan, run (resuming) and report the paper's experiments into ``out_dir``.

    ``on_start(total, already_done)`` is called once the plan is known. ``executor`` wins over
    ``workers``/``scheduler`` (see :func:`open_executor`). The report covers the folder's
    earlier valid runs too (:func:`write_manifest`). SIGINT or SIGTERM raise
    :class:`SweepInterrupted` after the workers have stopped; the report is then not rewritten.
    """
    from mrslam.experiments.report import write_report

    design = design or Design()
    specs = plan_runs(experiments, runs, quick, design)
    if scheduler is not None:
        check_scheduler(scheduler)
    out_dir = Path(out_dir)
    write_manifest(out_dir, specs, design, command)
    if on_start is not None:
        done = sum(is_done(load_record(run_path(out_dir, s)), s) for s in specs)
        on_start(len(specs), done)
    if executor is not None:
        summary = run_sweep(specs, out_dir, executor, on_done=on_done)
    else:
        with open_executor(workers, scheduler) as ex:
            summary = run_sweep(specs, out_dir, ex, on_done=on_done)
    md, html, figs = write_report(out_dir)
    return ReproduceResult(out_dir, summary, md, html, tuple(figs))
