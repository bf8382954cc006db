"""The reproduction's grids and runs: the experiment names, the controlled-overlap layout, the
design (the grids of every experiment), one run's spec and the plan of a sweep."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from mrslam.errors import InputError

REPO_CONFIGS = Path(__file__).resolve().parents[3] / "configs"
#: the experiments, in report order
EXPERIMENTS: tuple[str, ...] = ("map_combination", "overlap", "noise", "two_robots",
                                "four_robots", "map_drift")
#: the alignment estimates every run evaluates
METHODS: tuple[str, ...] = ("data_association", "inter_robot", "selector", "fused")
MAP_METHODS: tuple[str, ...] = ("max_weight", "weighted", "moment_matched")
#: which sensor's range noise the ``noise`` experiment sweeps (Fig. 2a, 2b, 2c)
NOISE_SENSORS: tuple[str, ...] = ("landmark", "inter_robot", "both")
SIGNATURES: tuple[Literal["width", "width_z"], ...] = ("width", "width_z")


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
                "four_robots": 2, "map_drift": 10}
    return {"map_combination": 50, "overlap": 50, "noise": 30, "two_robots": 10,
            "four_robots": 10, "map_drift": 50}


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
        elif name == "map_drift":
            # Table III's overlaps again, each run also recording the map-implied transform
            # (the explanation of the data-association gap to the paper)
            specs += [RunSpec(name, s, base, overlap=k, layout=lay, **common)
                      for k in design.table3_overlaps for s in seeds]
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
