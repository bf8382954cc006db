"""Loading scenario files (TOML) into validated configs and resolved scenarios."""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from mrslam.config import MissionFileConfig, ScenarioConfig
from mrslam.errors import ConfigError, DataError, InputError
from mrslam.io.tables import read_landmarks_csv, read_route_csv
from mrslam.settings import data_dir
from mrslam.sim.scenario import Scenario, build_scenario


def _loc(loc: tuple[Any, ...], data: Mapping[str, Any]) -> str:
    """A dotted field path, with robot list indices shown as ``robots[i]``."""
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts[-1 if parts else 0:] = [f"{parts[-1]}[{item}]"] if parts else [f"[{item}]"]
        else:
            parts.append(str(item))
    return ".".join(parts)


def config_from_mapping(data: Mapping[str, Any], source: str = "<config>") -> ScenarioConfig:
    """Validate a mapping as a :class:`ScenarioConfig`; errors name the source and the field."""
    return _validated(ScenarioConfig, data, source)


def _validated(model: Any, data: Mapping[str, Any], source: str) -> Any:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        locs = [tuple(e["loc"]) for e in errors]
        # an error on a container whose items failed is a consequence: report the items
        errors = [e for e, loc in zip(errors, locs, strict=True)
                  if not any(len(o) > len(loc) and o[:len(loc)] == loc for o in locs)]
        problems = [_problem(err, data) for err in errors]
        field, msg = problems[0]
        # every problem on the one line, the first naming the field as ConfigError does
        msg += "".join(f"; field '{f}': {m}" if f else f"; {m}" for f, m in problems[1:])
        raise ConfigError(msg, source=source, field=field) from None


def _problem(err: Any, data: Mapping[str, Any]) -> tuple[str | None, str]:
    """The field path and the message of one pydantic error."""
    field = _loc(tuple(err["loc"]), data) or None
    msg = str(err["msg"])
    inner = err.get("ctx", {}).get("error")
    if isinstance(inner, InputError):
        # a model that checks its own construction (RealDataConfig) names the field first
        name, sep, rest = str(inner).partition(": ")
        if sep and re.fullmatch(r"[\w.\[\]]+", name):
            field, msg = (f"{field}.{name}" if field else name), rest
        else:
            msg = str(inner)
    if err["type"] == "extra_forbidden":
        msg = "unknown field"
    elif err["type"] == "missing":
        msg = "missing required field"
    return field, msg


def load_config(path: str | Path) -> ScenarioConfig:
    """Read and validate a scenario TOML file."""
    return config_from_mapping(read_toml(path), source=str(path))


def source_kind(path: str | Path) -> str | None:
    """A real-data mission file's source kind (its ``[source]`` ``kind``, not the simulator);
    ``None`` for a simulated scenario."""
    source = read_toml(path).get("source")
    if not isinstance(source, Mapping) or source.get("kind", "sim") == "sim":
        return None
    return str(source.get("kind"))


def is_mission_file(path: str | Path) -> bool:
    """Whether a TOML file is a real-data mission file (a ``[source]`` that is not the
    simulator) rather than a simulated scenario."""
    return source_kind(path) is not None


def load_mission_file(path: str | Path) -> tuple[MissionFileConfig, Path]:
    """Read and validate a real-data mission file; returns it and its source folder, resolved
    relative to the file or in the data folder (``MRSLAM_DATA``).

    Raises:
        ConfigError: unreadable, not TOML, a bad field, or the source folder not found.
    """
    from mrslam.slam.estimator import check_estimator

    p = Path(path)
    cfg: MissionFileConfig = _validated(MissionFileConfig, read_toml(p), str(p))
    try:
        check_estimator(cfg.mission.estimator, "mission.estimator")
    except InputError as exc:
        field, _, msg = str(exc).partition(": ")
        raise ConfigError(msg, source=str(p), field=field) from None
    name = Path(str(cfg.source.path)).expanduser()
    candidates = [name] if name.is_absolute() else [p.parent / name, data_dir() / name]
    for c in candidates:
        if c.is_dir():
            return cfg, c
    tried = ", ".join(str(c) for c in candidates)
    raise ConfigError(f"folder '{name}' not found (looked in: {tried}; set MRSLAM_DATA to the "
                      "data folder)", source=str(p), field="source.path")


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file's table; errors name the file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read scenario file ({exc.strerror or exc})",
                          source=str(p)) from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"not valid TOML ({exc})", source=str(p)) from None
    return data


def resolve_data_path(name: str, base: Path | None, source: str, field: str) -> Path:
    """A data file named in a scenario: absolute, relative to the scenario, or in MRSLAM_DATA."""
    p = Path(name).expanduser()
    candidates = [p] if p.is_absolute() else [
        *([base / p] if base is not None else []), data_dir() / p]
    for c in candidates:
        if c.is_file():
            return c
    tried = ", ".join(str(c) for c in candidates)
    raise ConfigError(f"file '{name}' not found (looked in: {tried}; set MRSLAM_DATA to the data "
                      "folder)", source=source, field=field)


def scenario_from_config(config: ScenarioConfig, base: Path | None = None,
                         source: str = "<config>") -> Scenario:
    """Load the files a config names and build the scenario."""
    from mrslam.slam.estimator import check_estimator

    try:
        check_estimator(config.filter.estimator)
    except InputError as exc:
        field, _, msg = str(exc).partition(": ")
        raise ConfigError(msg, source=source, field=field) from None
    table = None
    if config.world.landmarks_csv is not None:
        lp = resolve_data_path(config.world.landmarks_csv, base, source, "world.landmarks_csv")
        try:
            table = read_landmarks_csv(lp)
        except DataError as exc:
            raise ConfigError(str(exc), source=source, field="world.landmarks_csv") from None
    routes: dict[int, Any] = {}
    for i, r in enumerate(config.robots):
        if r.route_csv is not None:
            field = f"robots[{i}].route_csv"
            rp = resolve_data_path(r.route_csv, base, source, field)
            try:
                routes[r.id] = read_route_csv(rp)
            except DataError as exc:
                raise ConfigError(str(exc), source=source, field=field) from None
    return build_scenario(config, table, routes)


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read, validate and resolve a scenario file, optionally with top-level overrides."""
    p = Path(path)
    cfg = load_config(p)
    if overrides:
        data = cfg.model_dump()
        deep_update(data, overrides)
        cfg = config_from_mapping(data, source=str(p))
    return scenario_from_config(cfg, base=p.parent, source=str(p))


def deep_update(target: dict[str, Any], updates: Mapping[str, Any]) -> None:
    """Merge nested ``updates`` into ``target`` in place (config overrides)."""
    for k, v in updates.items():
        if isinstance(v, Mapping) and isinstance(target.get(k), dict):
            deep_update(target[k], v)
        else:
            target[k] = v
