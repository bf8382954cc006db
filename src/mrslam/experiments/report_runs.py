"""The report's input: a sweep folder's valid run records, selected by experiment and
parameters, and the numbers of one method at one rendezvous read from them."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrslam.arrays import FloatArray
from mrslam.experiments.report_stats import relative_error


def load_runs(out_dir: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The sweep manifest (``sweep.json``, empty if absent) and every valid run record (this
    schema, digest matching), by run id; edited or stale files are left out (as missing)."""
    from mrslam.experiments.records import valid_record

    out_dir = Path(out_dir)
    mpath = out_dir / "sweep.json"
    manifest = json.loads(mpath.read_text()) if mpath.is_file() else {}
    records = []
    for p in sorted((out_dir / "runs").glob("*.json")):
        try:
            rec = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if valid_record(rec) and "spec" in rec:
            records.append(rec)
    wanted = manifest.get("runs")
    if wanted is not None:
        keep = set(wanted)
        records = [r for r in records if r.get("run_id") in keep]
    return manifest, records


@dataclass(frozen=True)
class Runs:
    """Successful run records of a sweep with selection helpers."""

    records: tuple[dict[str, Any], ...]

    def select(self, experiment: str, **params: Any) -> list[dict[str, Any]]:
        """Ok records of ``experiment`` whose spec matches ``params``, by seed."""
        out = [r for r in self.records if r.get("status") == "ok"
               and r["spec"]["experiment"] == experiment
               and all(_same(_spec_value(r, k), v) for k, v in params.items())]
        return sorted(out, key=lambda r: r["seed"])

    def values(self, experiment: str, key: str, **params: Any) -> list[Any]:
        """Distinct values of spec ``key`` among ``experiment``'s ok records, sorted."""
        return sorted({_spec_value(r, key) for r in self.select(experiment, **params)})


def _spec_value(rec: Mapping[str, Any], key: str) -> Any:
    if key == "noise_sensor":
        return _noise_sensor(rec)
    return rec["spec"].get(key)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return a is not None and b is not None and math.isclose(float(a), float(b))
    return bool(a == b)


def _first_rv(rec: Mapping[str, Any]) -> dict[str, Any] | None:
    rvs = rec["result"]["rendezvous"]
    return rvs[0] if rvs else None


def _metric(rv: Mapping[str, Any] | None, method: str, what: str) -> float:
    """One number of one method at one rendezvous (NaN if there was no rendezvous).

    An absolute error (``dx`` ... ``landmark``) of a method that was unavailable or failed is
    NaN: such runs are counted as unavailable (:func:`_available`), never scored as the
    identity. Only the relative errors (Table II) keep the paper's convention of the identity
    (100 %) for a failed alignment.
    """
    if rv is None:
        return math.nan
    m = rv["methods"][method]
    e = m["error_abs"]
    if what == "failed":
        return 0.0 if m["success"] else 1.0
    if not m["success"] and not what.startswith("rel_"):
        return math.nan
    if what == "dx":
        return float(e[0])
    if what == "dy":
        return float(e[1])
    if what == "dtheta":
        return float(e[2])
    if what == "translation":
        return float(math.hypot(e[0], e[1]))
    if what in ("rel_dx", "rel_dy", "rel_dtheta"):
        return float(relative_error(e, rv["T_true"])[("rel_dx", "rel_dy", "rel_dtheta")
                                                     .index(what)])
    if what == "landmark_x":
        return _num(m.get("landmark_rmse_x_m"))
    if what == "landmark_y":
        return _num(m.get("landmark_rmse_y_m"))
    if what == "landmark":
        return _num(m.get("landmark_rmse_m"))
    raise KeyError(what)


def _sig_metric(rv: Mapping[str, Any] | None, signature: str, what: str) -> float:
    """Under one signature: the counted overlap, whether the selector picks data association
    (1/0) or its translation error."""
    if rv is None or "by_signature" not in rv:
        return math.nan
    b = rv["by_signature"][signature]
    if what == "overlap":
        return float(b["overlap"])
    if what == "picks_da":
        return 1.0 if b["decision"] == "data_association" else 0.0
    if what == "translation":
        return _metric(rv, b["method"], "translation")
    raise KeyError(what)


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


def _col(records: Iterable[Mapping[str, Any]], method: str, what: str) -> list[float]:
    return [_metric(_first_rv(r), method, what) for r in records]


def _available(records: Iterable[Mapping[str, Any]], method: str) -> tuple[int, int]:
    """``(available, runs)``: in how many of the runs (with a rendezvous) ``method`` gave a
    transform."""
    rvs = [rv for rv in (_first_rv(r) for r in records) if rv is not None]
    return sum(bool(rv["methods"][method]["success"]) for rv in rvs), len(rvs)


def _sig_col(records: Iterable[Mapping[str, Any]], signature: str, what: str) -> list[float]:
    return [_sig_metric(_first_rv(r), signature, what) for r in records]


def _matrix(runs: Runs, experiment: str, key: str, xs: Sequence[Any], method: str, what: str,
            **params: Any) -> FloatArray:
    """``(seeds, len(xs))`` of one metric, rows paired by seed, NaN where a run is missing."""
    cells = [{r["seed"]: _metric(_first_rv(r), method, what)
              for r in runs.select(experiment, **{key: x}, **params)} for x in xs]
    seeds = sorted({s for c in cells for s in c})
    return np.array([[c.get(s, math.nan) for c in cells] for s in seeds], dtype=float
                    ).reshape(len(seeds), len(xs))


def _noise_sensor(rec: Mapping[str, Any]) -> str:
    return str(rec["spec"].get("noise_sensor") or "both")


def _tentative(runs: Runs, experiment: str, n: int) -> str:
    """``"tentative (n runs): "`` when a cell holds fewer runs than the full report's."""
    from mrslam.experiments.reproduce_specs import default_runs

    if n >= default_runs(False)[experiment]:
        return ""
    return f"tentative ({n} run{'s' if n != 1 else ''}): "
