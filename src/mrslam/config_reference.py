"""The configuration reference (``docs/config.md``) and JSON Schema, generated from the models.

Nothing here is typed by hand: field names, types, defaults and bounds come from the pydantic
models in :mod:`mrslam.config` (their JSON Schema), units from the field-name suffixes the
project uses (``_m``, ``_deg``, ``_s``, ...), descriptions from the models' docstrings and the
``#:`` comments above fields. ``make docs`` writes the reference; ``mrslam config schema``
prints the schema; a test checks the committed reference is up to date.
"""

from __future__ import annotations

import inspect
import json
import re
import types
import typing
from typing import Any

from pydantic import BaseModel

from mrslam.config import MissionFileConfig, ScenarioConfig

#: field-name suffix -> unit (longest suffix first)
UNITS: tuple[tuple[str, str], ...] = (
    ("_deg_s", "deg/s"), ("_radps", "rad/s"), ("_mps", "m/s"), ("_m2", "m²"), ("_deg", "deg"),
    ("_rad", "rad"), ("_m", "m"), ("_s", "s"),
)


def scenario_schema(real_data: bool = False) -> dict[str, Any]:
    """The JSON Schema of a scenario file (:class:`mrslam.config.ScenarioConfig`), or with
    ``real_data`` of a real-data mission file (:class:`mrslam.config.MissionFileConfig`)."""
    schema = (MissionFileConfig if real_data else ScenarioConfig).model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema


def unit_of(name: str) -> str:
    for suffix, unit in UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def _field_comments(cls: type[BaseModel]) -> dict[str, str]:
    """``#:`` comments directly above each field in the class body."""
    try:
        src = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    out: dict[str, str] = {}
    pending: list[str] = []
    for line in src.splitlines():
        s = line.strip()
        if s.startswith("#:"):
            pending.append(s[2:].strip())
            continue
        m = re.match(r"(\w+)\s*:", s)
        if m and pending:
            out[m.group(1)] = " ".join(pending)
        pending = []
    return out


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """Config models inside a field's annotation (``X``, ``X | None``, ``tuple[X, ...]``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    found: list[type[BaseModel]] = []
    for arg in typing.get_args(annotation):
        found += _models_in(arg)
    return found


def _is_list(annotation: Any) -> bool:
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return any(_is_list(a) for a in typing.get_args(annotation))
    return origin is tuple and bool(_models_in(annotation))


def _type_text(prop: dict[str, Any], defs: dict[str, Any]) -> str:
    if "$ref" in prop:
        return "table"
    if "enum" in prop:
        return " | ".join(f'`"{v}"`' if isinstance(v, str) else f"`{v}`" for v in prop["enum"])
    if "const" in prop:
        return f"`{prop['const']!r}`"
    if "anyOf" in prop:
        parts = [_type_text(p, defs) for p in prop["anyOf"]]
        return " or ".join(dict.fromkeys(p for p in parts if p))
    t = prop.get("type")
    if t == "array":
        if "prefixItems" in prop:
            inner = ", ".join(_type_text(p, defs) for p in prop["prefixItems"])
            return f"[{inner}]"
        items = prop.get("items", {})
        return f"list of {_type_text(items, defs)}" if items else "list"
    return {"number": "float", "integer": "int", "string": "string", "boolean": "bool",
            "null": "none"}.get(str(t), str(t or ""))


def _bounds_text(prop: dict[str, Any]) -> str:
    parts: list[str] = []
    for sub in [prop, *prop.get("anyOf", []), *prop.get("prefixItems", []),
                prop.get("items", {})]:
        for key, sym in (("minimum", "≥"), ("exclusiveMinimum", ">"), ("maximum", "≤"),
                         ("exclusiveMaximum", "<")):
            if key in sub:
                parts.append(f"{sym} {sub[key]}")
        for key, text in (("minItems", "at least {} items"), ("maxItems", "at most {} items"),
                          ("minLength", "at least {} characters")):
            if key in sub and sub is prop and "prefixItems" not in prop:
                parts.append(text.format(sub[key]))
    return ", ".join(dict.fromkeys(parts))


def _default_text(field: Any) -> str:
    if field.is_required():
        return "required"
    d = field.default
    if isinstance(d, BaseModel):
        return "(table defaults)"
    if d is None:
        return "none"
    if isinstance(d, str):
        return f'`"{d}"`'
    if isinstance(d, bool):
        return f"`{str(d).lower()}`"
    if isinstance(d, tuple):
        return f"`{json.dumps(list(d))}`"
    return f"`{d}`"


def _escape(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def config_reference() -> str:
    """``docs/config.md``: every field of a scenario file and of a real-data mission file, with
    its type, unit, default and bounds."""
    lines = [
        "# Configuration reference",
        "",
        "Generated from the config models in `src/mrslam/config.py` by `make docs` "
        "(`mrslam.config_reference`); do not edit by hand. `mrslam config schema` prints the "
        "same information as a JSON Schema (`--real-data` for a mission file).",
        "",
        "A file is TOML; every table below is optional unless a field in it is "
        "required, and unknown fields are errors. Units follow the field names: `_m` metres, "
        "`_deg` degrees (exposed in radians as `_rad` properties), `_s` seconds, `_mps` metres "
        "per second. Numbers must be finite (no NaN or infinity). Relative file names are "
        "looked up next to the file, then in `MRSLAM_DATA`.",
        "",
        "`mrslam run FILE` runs either kind: a file whose `[source]` has `kind = \"mrclam\"` or "
        "`\"csv\"` is a real-data mission file (second part), any other a simulated scenario.",
        "",
        "# Part 1: simulated scenario files",
        "",
    ]
    lines += _model_reference(ScenarioConfig)
    lines += ["# Part 2: real-data mission files (`configs/mrclam6.toml`)", ""]
    lines += _model_reference(MissionFileConfig)
    return "\n".join(lines).rstrip("\n") + "\n"


def _model_reference(root: type[BaseModel]) -> list[str]:
    """The tables of one file kind: its top level, then every nested table."""
    schema = root.model_json_schema()
    defs: dict[str, Any] = schema.get("$defs", {})
    lines: list[str] = []
    seen: dict[type[BaseModel], str] = {root: ""}
    queue: list[tuple[str, type[BaseModel], bool]] = [("", root, False)]
    while queue:
        path, cls, is_list = queue.pop(0)
        props = (schema if cls is root else defs.get(cls.__name__, {})
                 ).get("properties", {})
        title = "top level" if not path else (f"[[{path}]]" if is_list else f"[{path}]")
        lines += [f"## {title}", ""]
        doc = inspect.cleandoc(cls.__doc__ or "")
        if doc:
            lines += [doc, ""]
        lines += ["| field | type | unit | default | bounds | description |",
                  "|---|---|---|---|---|---|"]
        comments = _field_comments(cls)
        nested: list[tuple[str, type[BaseModel], bool]] = []
        for name, field in cls.model_fields.items():
            prop = props.get(name, {})
            sub = _models_in(field.annotation)
            if sub and sub[0] not in seen:
                child = f"{path}.{name}" if path else name
                seen[sub[0]] = child
                nested.append((child, sub[0], _is_list(field.annotation)))
            desc = field.description or comments.get(name, "")
            if sub:
                target = seen[sub[0]]
                many = _is_list(field.annotation)
                link = f"[[{target}]]" if many else f"[{target}]"
                desc = (desc + " " if desc else "") + f"see {link}"
                type_text = "list of tables" if many else "table"
                bounds = _bounds_text(prop) if many else ""
            else:
                type_text = _type_text(prop, defs)
                bounds = _bounds_text(prop)
            lines.append(f"| `{name}` | {_escape(type_text)} | {unit_of(name)} | "
                         f"{_escape(_default_text(field))} | {_escape(bounds)} | "
                         f"{_escape(desc)} |")
        lines.append("")
        queue = nested + queue
    return lines
