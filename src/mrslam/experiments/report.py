"""The reproduction report: the paper's Tables I-III, Fig. 2, sections VI.A/VI.B and its claims,
our numbers beside the paper's, rebuilt from a sweep folder's ``runs/*.json`` alone.

Definitions (also printed in the report):

- transform error: ``(|dx|, |dy|, |dtheta|)`` of the estimate against the true ``T_1_2``
  (:func:`mrslam.geometry.transform_error`); translation error ``sqrt(dx^2 + dy^2)``.
- a failed alignment is replaced by the identity (no alignment), so its error is ``|T_true|``.
- relative error (Table II): ``|T_est,k - T_true,k| / |T_true,k|`` per component ``k`` (the
  angle difference wrapped to ``(-pi, pi]``); a failed alignment therefore scores 100 %.
- landmark RMS (Table III): RMS over the merged map's landmarks of the x (y) difference to the
  true landmark, in robot 1's frame, after merging robot 2's map with that method's transform.
- statistics over runs: medians, interquartile ranges; paired bootstrap over runs (seeded) for
  comparisons and for the crossing point.

:func:`write_report` writes ``report.md``, ``report.html`` (one self-contained page, figures
embedded as base64 PNG) and the figures as PNG files beside them.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrslam.io.results import atomic_write_bytes, save_figure

FloatArray = NDArray[np.float64]

LABELS = {"data_association": "data association", "inter_robot": "inter-robot observation",
          "selector": "selector (Fig. 3)", "fused": "fused estimate",
          "data_association_unrefined": "data association, refinement off (the paper's)",
          "data_association_refined": "data association, refinement on (beyond the paper)"}
#: Fig. 2's readings: sensor whose range noise is swept -> (heading, description)
NOISE_READINGS: dict[str, tuple[str, str]] = {
    "landmark": ("Fig. 2a", "landmark-sensor range noise only"),
    "inter_robot": ("Fig. 2b", "inter-robot-sensor range noise only"),
    "both": ("Fig. 2c", "both sensors' range noise"),
}
MAP_POSES = {"max_weight": "the maximum-weight particle's pose",
             "weighted": "the weighted mean pose (eq. 14-15 applied to the pose)",
             "moment_matched": "the weighted mean pose, mixture covariance"}
MAP_LABELS = {"max_weight": "maximum weight", "weighted": "combination (eq. 14-15)",
              "moment_matched": "moment-matched combination"}

#: NOTES.md, "Reported figures"
PAPER_TABLE1: dict[tuple[str, str], tuple[float, float, float]] = {
    ("inter_robot", "max_weight"): (4.7347, 5.6185, 0.1096),
    ("inter_robot", "weighted"): (4.015, 4.9955, 0.1105),
    ("data_association", "max_weight"): (0.3309, 0.4887, 0.0),
    ("data_association", "weighted"): (0.3938, 0.3386, 0.0),
}
PAPER_TABLE2: dict[tuple[str, str], tuple[float, float, float]] = {
    ("data_association", "little"): (100.0, 100.0, 100.0),
    ("data_association", "large"): (7.303, 0.76, 0.0),
    ("inter_robot", "little"): (0.953, 4.492, 0.39),
    ("inter_robot", "large"): (7.58, 3.3403, 1.84),
}
PAPER_TABLE3: dict[tuple[str, str], tuple[float, float]] = {
    ("data_association", "dx"): (0.5635, 0.0202),
    ("data_association", "dy"): (0.1698, 0.0497),
    ("data_association", "landmark_x"): (0.36515, 0.0500),
    ("data_association", "landmark_y"): (0.15465, 0.0662),
    ("inter_robot", "dx"): (8.0398, 8.2956),
    ("inter_robot", "dy"): (0.97155, 0.8102),
    ("inter_robot", "landmark_x"): (2.83225, 2.81375),
    ("inter_robot", "landmark_y"): (1.74885, 1.50365),
}
PAPER_MISSIONS: dict[str, list[dict[str, Any]]] = {
    "two_robots": [
        {"follower": 2, "overlap": 2, "method": "inter_robot",
         "T": (39.0889, -39.4249, -0.0013)},
        {"follower": 2, "overlap": 13, "method": "data_association",
         "T": (41.1119, -39.2071, 0.0)},
    ],
    "four_robots": [
        {"follower": 2, "overlap": 14, "method": "data_association", "T": None},
        {"follower": 3, "overlap": 5, "method": "inter_robot", "T": (36.8141, 41.6536, 0.1100)},
        {"follower": 4, "overlap": 19, "method": "data_association",
         "T": (40.7603, -40.4778, 0.0)},
    ],
}
PAPER_THRESHOLD = 10


# -------------------------------------------------------------------------- the numerics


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


# ---------------------------------------------------------------------------- the records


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
    """One number of one method at one rendezvous (NaN if there was no rendezvous)."""
    if rv is None:
        return math.nan
    m = rv["methods"][method]
    e = m["error_abs"]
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
    if what == "failed":
        return 0.0 if m["success"] else 1.0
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


# ---------------------------------------------------------------------------- formatting


def _f(v: float, digits: int = 3) -> str:
    if v is None or not np.isfinite(v):
        return "–"
    if v != 0 and abs(v) < 10 ** -digits:
        return f"{v:.1e}"
    return f"{v:.{digits}f}"


def _med_iqr(v: Sequence[float], digits: int = 3) -> str:
    lo, med, hi = _quantiles(v)
    if not np.isfinite(med):
        return "–"
    return f"{_f(med, digits)} ({_f(lo, digits)}–{_f(hi, digits)})"


def _pct(v: float) -> str:
    return "–" if not np.isfinite(v) else f"{100 * v:.3g} %"


def _T(t: Sequence[float] | None) -> str:
    if t is None:
        return "not printed"
    return f"({t[0]:.4g}, {t[1]:.4g}, {t[2]:.4g})"


Block = tuple[Any, ...]


class Document:
    """A report as blocks, rendered to Markdown and to HTML."""

    def __init__(self) -> None:
        self.blocks: list[Block] = []

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: Sequence[str]) -> None:
        self.blocks.append(("ul", list(items)))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
        self.blocks.append(("table", list(header), [list(r) for r in rows]))

    def fig(self, name: str, caption: str) -> None:
        self.blocks.append(("fig", name, caption))

    def markdown(self) -> str:
        out: list[str] = []
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                out.append("#" * b[1] + " " + b[2])
            elif kind == "p":
                out.append(b[1])
            elif kind == "ul":
                out.append("\n".join(f"- {it}" for it in b[1]))
            elif kind == "table":
                header, rows = b[1], b[2]
                lines = ["| " + " | ".join(_md_cell(c) for c in header) + " |",
                         "|" + "|".join("---" for _ in header) + "|"]
                lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
                out.append("\n".join(lines))
            elif kind == "fig":
                out.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*")
        return "\n\n".join(out) + "\n"

    def html(self, images: Mapping[str, bytes], title: str) -> str:
        body: list[str] = []
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                body.append(f"<h{b[1]}>{_inline(b[2])}</h{b[1]}>")
            elif kind == "p":
                body.append(f"<p>{_inline(b[1])}</p>")
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{_inline(it)}</li>" for it in b[1])
                            + "</ul>")
            elif kind == "table":
                head = "".join(f"<th>{_inline(c)}</th>" for c in b[1])
                rows = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>"
                               for r in b[2])
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody>"
                            "</table>")
            elif kind == "fig":
                data = base64.b64encode(images[b[1]]).decode("ascii")
                body.append(f'<figure><img alt="{html.escape(b[2])}" '
                            f'src="data:image/png;base64,{data}"><figcaption>'
                            f"{_inline(b[2])}</figcaption></figure>")
        css = ("body{font-family:Georgia,serif;max-width:1000px;margin:2em auto;padding:0 1em;"
               "color:#222;line-height:1.45}table{border-collapse:collapse;margin:1em 0;"
               "font-size:0.9em}th,td{border:1px solid #ccc;padding:0.25em 0.5em;"
               "text-align:left}th{background:#f3f3f3}img{max-width:100%}figure{margin:1em 0}"
               "figcaption{font-style:italic;font-size:0.9em}code{background:#f5f5f5;"
               "padding:0 0.2em}")
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(title)}</title><style>{css}</style></head><body>\n"
                + "\n".join(body) + "\n</body></html>\n")


def _md_cell(c: str) -> str:
    return str(c).replace("|", "\\|").replace("\n", " ")


def _inline(text: str) -> str:
    t = html.escape(str(text), quote=False)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    t = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", t)
    return re.sub(r"(?<![*\w])\*([^*]+)\*(?![*\w])", r"<em>\1</em>", t)


# ------------------------------------------------------------------------------- figures


@dataclass(frozen=True)
class _MapArrays:
    means: FloatArray
    covs: FloatArray


@dataclass(frozen=True)
class StoredGlobalMap:
    """A global map read back from a run record (what the global-map figure needs)."""

    leader_id: int
    map: _MapArrays
    sources: tuple[dict[int, int], ...]
    stored_kinds: tuple[str, ...]

    def kinds(self) -> tuple[str, ...]:
        return self.stored_kinds

    def __len__(self) -> int:
        return len(self.stored_kinds)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> StoredGlobalMap:
        n = len(d["kinds"])
        return cls(leader_id=int(d["leader_id"]),
                   map=_MapArrays(np.asarray(d["means_m"], float).reshape(n, 2),
                                  np.asarray(d["covs_m2"], float).reshape(n, 2, 2)),
                   sources=tuple({int(k): int(v) for k, v in s.items()} for s in d["sources"]),
                   stored_kinds=tuple(d["kinds"]))


def _method_color(method: str) -> str:
    from mrslam.viz.style import COLORS, robot_color

    return {"data_association": robot_color(0), "inter_robot": robot_color(1),
            "selector": robot_color(2), "fused": str(COLORS["fused"])}[method]


def _band_plot(ax: Any, x: FloatArray, m: FloatArray, method: str, lw: float = 1.2) -> None:
    """Median line and IQR band of a ``(runs, len(x))`` matrix (the selector dashed)."""
    lo = np.array([_quantiles(list(m[:, j]))[0] for j in range(m.shape[1])])
    med = np.array([_quantiles(list(m[:, j]))[1] for j in range(m.shape[1])])
    hi = np.array([_quantiles(list(m[:, j]))[2] for j in range(m.shape[1])])
    c = _method_color(method)
    ax.plot(x, med, color=c, lw=lw, marker="o", ms=2.5, ls="--" if method == "selector" else "-",
            label=f"{LABELS[method]} (median)")
    ax.fill_between(x, lo, hi, color=c, alpha=0.18, lw=0)


def _noise_sensor(rec: Mapping[str, Any]) -> str:
    return str(rec["spec"].get("noise_sensor") or "both")


def noise_figure(runs: Runs, sensor: str = "both") -> Any:
    """Fig. 2a/b/c: translation and rotation error against the range noise of ``sensor``
    (log axes, IQR bands)."""
    import matplotlib.pyplot as plt

    from mrslam.viz.style import legend_below, style

    heading, what_noise = NOISE_READINGS[sensor]
    noises = runs.values("noise", "noise_m", noise_sensor=sensor)
    x = np.asarray(noises, dtype=float)
    with style():
        fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.4))
        for ax, what, ylabel in ((axes[0], "translation", "translation error [m]"),
                                 (axes[1], "dtheta", "rotation error |dθ| [rad]")):
            for method in ("data_association", "inter_robot", "selector", "fused"):
                _band_plot(ax, x, _matrix(runs, "noise", "noise_m", noises, method, what,
                                          noise_sensor=sensor), method)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel(f"range noise σ [m], {what_noise}")
            ax.set_ylabel(ylabel)
        legend_below(fig, axes[0], ncol=4)  # below the panels: never over the data
        n = len(runs.select("noise", noise_m=noises[0], noise_sensor=sensor)) if noises else 0
        fig.suptitle(f"{heading}: transform error against {what_noise} ({n} runs per value, "
                     "median and IQR)", fontsize=10)
        fig.tight_layout()
    return fig


def overlap_figure(runs: Runs, cliff: Mapping[str, Any] | None,
                   table3_overlaps: Sequence[int]) -> Any:
    """Table III's errors against the number of shared landmarks (median, IQR), with the paper's
    values and the K from which data association is significantly better at every K."""
    import matplotlib.pyplot as plt

    from mrslam.viz.style import legend_below, style

    ks = runs.values("overlap", "overlap")
    x = np.asarray(ks, dtype=float)
    panels = (("dx", "|dx| [m]"), ("dy", "|dy| [m]"), ("landmark_x", "landmark x RMS [m]"),
              ("landmark_y", "landmark y RMS [m]"))
    with style():
        fig, axes = plt.subplots(2, 2, figsize=(8.0, 6.0), sharex=True)
        for ax, (what, ylabel) in zip(axes.ravel(), panels, strict=True):
            for method in ("data_association", "inter_robot", "selector"):
                _band_plot(ax, x, _matrix(runs, "overlap", "overlap", ks, method, what), method,
                           lw=1.2 if method != "selector" else 0.8)
            for method, marker in (("data_association", "s"), ("inter_robot", "D")):
                pv = PAPER_TABLE3[(method, what)]
                ax.scatter(list(table3_overlaps), pv, marker=marker, s=30, facecolors="none",
                           edgecolors=_method_color(method), lw=1.0, zorder=4,
                           label=f"paper, {LABELS[method]}")
            ax.axvline(PAPER_THRESHOLD, color="0.5", lw=0.7, ls="--")
            if cliff and cliff.get("better_from") is not None:
                ax.axvline(cliff["better_from"], color="0.2", lw=0.9, ls=":")
            ax.set_yscale("log")
            ax.set_ylabel(ylabel)
        for ax in axes[1]:
            ax.set_xlabel("shared landmarks K")
        legend_below(fig, axes[0, 0], ncol=3)  # below the panels: never over the data
        fig.suptitle("Errors against overlap (dashed: the paper's thr = 10; dotted: data "
                     "association significantly better from here on)", fontsize=10)
        fig.tight_layout()
    return fig


def mission_figure(rec: Mapping[str, Any], title: str) -> Any:
    """The final global map of a mission run (:func:`mrslam.viz.figures.global_map_figure`)."""
    from mrslam.viz.figures import global_map_figure

    g = rec["result"]["global_map"]
    gm = StoredGlobalMap.from_dict(g)
    paths = {int(k): np.asarray(v, float) for k, v in g["paths_m"].items()}
    true_paths = {int(k): np.asarray(v, float) for k, v in g["true_paths_m"].items()}
    return global_map_figure(gm, np.asarray(g["true_landmarks_m"], float), paths, true_paths,
                             title=title, robots=list(g["robots"]))


# ------------------------------------------------------------------------------- sections


def _verdict(cmp: Mapping[str, float | int], better: str, worse: str) -> str:
    """``confirmed`` when the 95 % interval of ``worse - better`` lies above zero."""
    if cmp["n"] == 0:
        return "not tested (no runs)"
    if cmp["low"] > 0:
        return "confirmed"
    if cmp["high"] < 0:
        return f"contradicted ({LABELS[worse]} is better)"
    return "not confirmed (no significant difference)"


def _cmp_text(cmp: Mapping[str, float | int], a: str, b: str, unit: str = "m") -> str:
    if cmp["n"] == 0:
        return "no runs"
    return (f"median paired difference ({LABELS[b]} − {LABELS[a]}) {_f(float(cmp['median']))}"
            f" {unit}, 95 % bootstrap interval [{_f(float(cmp['low']))}, "
            f"{_f(float(cmp['high']))}], {LABELS[a]} lower in {100 * cmp['a_better']:.0f} % "
            f"of {cmp['n']} paired runs")


def _pool(runs: Runs, experiment: str, key: str, values: Sequence[Any], method: str,
          what: str) -> list[float]:
    out: list[float] = []
    for v in values:
        out += _col(runs.select(experiment, **{key: v}), method, what)
    return out


def _table1(doc: Document, runs: Runs, design: Mapping[str, Any]) -> None:
    doc.h(2, "Table I: transform error with the maximum-weight and the combined map")
    k = design.get("table1_overlap", 22)
    doc.p(f"Controlled-overlap scenario with K = {k} shared landmarks. Each robot sends the map "
          "of the row and the pose that belongs to it: with the maximum-weight map the "
          "maximum-weight particle's pose, with a combination the combined (weighted mean) "
          "pose; the inter-robot rows therefore differ through the pose, the data association "
          "rows through the map. Our numbers: median (interquartile range) over runs of the "
          "absolute transform error and of the follower's sent pose error; the paper's: one "
          "value per cell. The moment-matched combination (NOTES.md, eq. 15 corrected) is "
          "beyond the paper.")
    rows = []
    for method in ("inter_robot", "data_association"):
        for mm in ("max_weight", "weighted", "moment_matched"):
            recs = runs.select("map_combination", map_method=mm)
            if not recs:
                continue
            paper = PAPER_TABLE1.get((method, mm))
            fails = int(np.nansum(_col(recs, method, "failed")))
            pose_err = [math.hypot(*rv["pose_follower_error"][:2]) for rv in
                        (_first_rv(r) for r in recs) if rv is not None]
            rows.append([LABELS[method], MAP_LABELS[mm], MAP_POSES[mm],
                         _med_iqr(_col(recs, method, "dx")), _med_iqr(_col(recs, method, "dy")),
                         _med_iqr(_col(recs, method, "dtheta"), 4),
                         _med_iqr(pose_err),
                         "–" if paper is None else
                         f"[{paper[0]:g} m, {paper[1]:g} m, {paper[2]:g} rad]",
                         f"{len(recs)} ({fails} failed)"])
    doc.table(["method", "single map", "pose sent", "ours |dx| [m]", "ours |dy| [m]",
               "ours |dθ| [rad]", "follower pose error [m]", "paper [dx dy θ]", "runs"], rows)
    ir = {mm: _col(runs.select("map_combination", map_method=mm), "inter_robot", "translation")
          for mm in ("max_weight", "weighted")}
    if all(ir.values()):
        doc.p("Inter-robot rows, maximum weight vs combination (paired by seed): "
              + _cmp_text(paired_difference(ir["weighted"], ir["max_weight"], seed=7),
                          "inter_robot", "inter_robot").replace(
                  f"({LABELS['inter_robot']} − {LABELS['inter_robot']})",
                  "(maximum weight − combination)").replace(
                  f"{LABELS['inter_robot']} lower", "combination lower") + ".")


#: Tables II and III: data association with the refinement off (the paper's) and on, and IR
TABLE_METHODS = ("data_association_unrefined", "data_association_refined", "inter_robot")


def _paper_method(method: str) -> str:
    return "data_association" if method.startswith("data_association") else method


def _table2(doc: Document, runs: Runs, design: Mapping[str, Any]) -> None:
    little, large = design.get("table2_overlaps", (2, 33))
    doc.h(2, "Table II: relative transform error with very little and with large overlap")
    doc.p(f"Very little overlap: K = {little}; large overlap: K = {large} shared landmarks. "
          "Relative error = |T_est,k − T_true,k| / |T_true,k| per component (true T_1_2 = "
          "(100 m, 100 m, −π/2)); a failed alignment counts as the identity, i.e. 100 %. "
          "Data association with RANSAC's best hypothesis alone (refinement off, the paper's "
          "method) and with the Gauss-Newton refinement of the winner (refinement on, beyond "
          "the paper), on the same maps. Our numbers: medians over runs.")
    rows = []
    for method in TABLE_METHODS:
        for label, k in (("little", little), ("large", large)):
            recs = runs.select("overlap", overlap=k)
            if not recs:
                continue
            paper = PAPER_TABLE2[(_paper_method(method), label)]
            ours = [_nanmedian(np.asarray(_col(recs, method, w)))
                    for w in ("rel_dx", "rel_dy", "rel_dtheta")]
            fails = int(np.nansum(_col(recs, method, "failed")))
            rows.append([LABELS[method], f"{'very little' if label == 'little' else 'large'} "
                         f"(K = {k})", *[_pct(v) for v in ours],
                         *[f"{v:g} %" for v in paper], f"{len(recs)} ({fails} failed)"])
    doc.table(["method", "overlap", "ours dx", "ours dy", "ours θ", "paper dx", "paper dy",
               "paper θ", "runs"], rows)


def _table3(doc: Document, runs: Runs, design: Mapping[str, Any]) -> None:
    k1, k2 = design.get("table3_overlaps", (22, 33))
    doc.h(2, "Table III: transform and landmark errors at two overlaps")
    doc.p("Median (IQR) over runs of |dx|, |dy| [m] and of the merged map's landmark RMS "
          "errors in x and y [m]; data association with the refinement off (the paper's) and "
          "on (beyond the paper).")
    rows = []
    names = {"dx": "dx", "dy": "dy", "landmark_x": "landmark x RMS",
             "landmark_y": "landmark y RMS"}
    r1, r2 = runs.select("overlap", overlap=k1), runs.select("overlap", overlap=k2)
    for method in TABLE_METHODS:
        for what, name in names.items():
            p = PAPER_TABLE3[(_paper_method(method), what)]
            rows.append([LABELS[method], name, _med_iqr(_col(r1, method, what)), f"{p[0]:g}",
                         _med_iqr(_col(r2, method, what)), f"{p[1]:g}"])
    doc.table(["method", "error", f"ours K = {k1}", f"paper K = {k1}", f"ours K = {k2}",
               f"paper K = {k2}"], rows)


def _per_k_verdict(c: Mapping[str, float | int]) -> str:
    if c["n"] == 0:
        return "–"
    if c["low"] > 0:
        return "DA better"
    if c["high"] < 0:
        return "IR better"
    return "no significant difference"


def overlap_cliff(runs: Runs) -> dict[str, Any] | None:
    """Per K: RANSAC's failure rate and the paired test of (IR − DA) translation error; the
    cliff is the first K from which data association is significantly better at every larger K,
    and the last K where RANSAC fails in most runs."""
    ks = runs.values("overlap", "overlap")
    if not ks:
        return None
    per_k: list[dict[str, Any]] = []
    for k in ks:
        recs = runs.select("overlap", overlap=k)
        c = paired_difference(_col(recs, "data_association", "translation"),
                              _col(recs, "inter_robot", "translation"), seed=100 + int(k))
        fail = float(np.nanmean(_col(recs, "data_association", "failed")))
        per_k.append({"K": int(k), "cmp": c, "verdict": _per_k_verdict(c), "fail_rate": fail,
                      "runs": len(recs)})
    better_from = None
    for i in range(len(per_k)):
        if all(e["verdict"] == "DA better" for e in per_k[i:]):
            better_from = per_k[i]["K"]
            break
    failing = [e["K"] for e in per_k if e["fail_rate"] > 0.5]
    from mrslam.align.ransac import RansacConfig

    return {"per_k": per_k, "better_from": better_from,
            "last_failing": max(failing) if failing else None,
            "min_supports": RansacConfig().min_supports}


def _overlap_sweep(doc: Document, runs: Runs) -> dict[str, Any] | None:
    cliff = overlap_cliff(runs)
    if cliff is None:
        return None
    doc.h(3, "Errors against overlap (K = 0 to 40): a cliff at RANSAC's minimum supports")
    rows = []
    for e in cliff["per_k"]:
        k = e["K"]
        recs = runs.select("overlap", overlap=k)
        rvs = [_first_rv(r) for r in recs]
        true = [rv["overlap_true"] for rv in rvs if rv is not None]
        c = e["cmp"]
        star = " *" if c["n"] and (c["low"] > 0 or c["high"] < 0) else ""
        paired = ("–" if c["n"] == 0 else f"{_f(float(c['median']), 2)} "
                  f"[{_f(float(c['low']), 2)}, {_f(float(c['high']), 2)}]{star}")
        rows.append([str(k), f"{_f(_nanmedian(np.asarray(true, float)), 0)}",
                     _f(_nanmedian(np.asarray(_sig_col(recs, "width", "overlap"))), 1),
                     _f(_nanmedian(np.asarray(_sig_col(recs, "width_z", "overlap"))), 1),
                     f"{int(np.nansum(_sig_col(recs, 'width', 'picks_da')))}/{len(recs)}",
                     f"{int(np.nansum(_sig_col(recs, 'width_z', 'picks_da')))}/{len(recs)}",
                     _f(_nanmedian(np.asarray(_col(recs, 'data_association', 'translation')))),
                     _f(_nanmedian(np.asarray(_col(recs, 'inter_robot', 'translation')))),
                     _f(_nanmedian(np.asarray(_sig_col(recs, "width", "translation")))),
                     _f(_nanmedian(np.asarray(_sig_col(recs, "width_z", "translation")))),
                     paired, e["verdict"], _pct(e["fail_rate"])])
    doc.table(["K", "true overlap", "counted, width (paper)", "counted, width+z",
               "selector picks DA, width", "selector picks DA, width+z", "DA transl. [m]",
               "IR transl. [m]", "selector, width [m]", "selector, width+z [m]",
               "IR − DA paired [m] (95 % CI)", "verdict", "RANSAC failed"], rows)
    doc.p("Counted overlap: the leader's count of shared landmarks by signature (mutual nearest "
          "neighbours within the team's signature threshold), under the paper's width alone and "
          "under (width, z); the selector picks data association when the count reaches thr = "
          f"{PAPER_THRESHOLD}. Paired column: median over runs of (inter-robot − data "
          "association) translation error with its 95 % bootstrap interval; * marks an "
          "interval excluding zero (positive: data association better); the verdict is that "
          "test per K.")
    doc.p(_cliff_text(cliff))
    doc.fig("overlap_errors.png", "Transform and landmark errors against the number of shared "
            "landmarks: median and IQR band over runs; open markers: the paper's Table III.")
    return cliff


def _cliff_text(cliff: Mapping[str, Any]) -> str:
    ms = cliff["min_supports"]
    bf, lf = cliff["better_from"], cliff["last_failing"]
    fail_txt = ("RANSAC fails in most runs at K ≤ "
                f"{lf}" if lf is not None else "RANSAC fails in no more than half the runs at "
                "any K")
    better_txt = (f"data association is significantly better at every K ≥ {bf}"
                  if bf is not None else "data association is not significantly better at "
                  "every K from some K on")
    return (f"Reading: the curves do not cross smoothly. RANSAC needs a hypothesis from two "
            f"correspondences and at least {ms} supports, so below that many shared landmarks "
            f"it fails and the identity is used; {fail_txt}; {better_txt}. The switch is a "
            "cliff at RANSAC's minimum supports, not a crossing of two error curves.")


def _noise_section(doc: Document, runs: Runs, sensor: str) -> bool:
    noises = runs.values("noise", "noise_m", noise_sensor=sensor)
    if not noises:
        return False
    heading, what_noise = NOISE_READINGS[sensor]
    k = runs.select("noise", noise_sensor=sensor)[0]["spec"]["overlap"]
    n = len(runs.select("noise", noise_m=noises[0], noise_sensor=sensor))
    doc.h(2, f"{heading}: transform error against {what_noise}")
    others = {"landmark": "the inter-robot sensor's stays at 0.1 m",
              "inter_robot": "the landmark sensor's stays at 0.1 m",
              "both": "both sensors get the same value"}[sensor]
    doc.p(f"Controlled-overlap scenario with K = {k} shared landmarks; the range noise σ of "
          f"{what_noise.replace(' only', '')} is swept from {noises[0]:g} m to {noises[-1]:g} m "
          f"({others}; the filter knows it), bearing noise fixed at 1°; {n} runs per value. "
          "The paper shows its Fig. 2 without numbers: only its conclusion can be compared.")
    rows = []
    for sv in noises:
        recs = runs.select("noise", noise_m=sv, noise_sensor=sensor)
        c = paired_difference(_col(recs, "data_association", "translation"),
                              _col(recs, "inter_robot", "translation"),
                              seed=int(1000 * sv) % 997)
        rows.append([f"{sv:g}", *[_med_iqr(_col(recs, m, "translation"), 2)
                                  for m in ("data_association", "inter_robot", "selector",
                                            "fused")],
                     "–" if c["n"] == 0 else f"{_f(float(c['median']), 2)} "
                     f"[{_f(float(c['low']), 2)}, {_f(float(c['high']), 2)}]",
                     _per_k_verdict(c),
                     str(int(np.nansum(_col(recs, "data_association", "failed"))))])
    doc.table(["σ range [m]", "DA transl. err. [m]", "IR transl. err. [m]", "selector [m]",
               "fused [m]", "IR − DA paired [m] (95 % CI)", "verdict", "RANSAC failed"], rows)
    c, high = _noise_claim(runs, sensor)
    doc.p(f"Verdict ({heading}, σ ≥ {high[0]:g} m pooled): data association better at large "
          f"noise: **{_verdict(c, 'data_association', 'inter_robot')}**; "
          + _cmp_text(c, "data_association", "inter_robot") + ".")
    doc.fig(f"fig2{heading[-1]}_noise.png", f"{heading} (ours): median and IQR band of the "
            f"translation and rotation errors against {what_noise}.")
    return True


def _noise_claim(runs: Runs, sensor: str, what: str = "translation"
                 ) -> tuple[dict[str, float | int], list[float]]:
    noises = runs.values("noise", "noise_m", noise_sensor=sensor)
    high = [sv for sv in noises if sv >= 2.0] or noises[-1:]
    a: list[float] = []
    b: list[float] = []
    for sv in high:
        recs = runs.select("noise", noise_m=sv, noise_sensor=sensor)
        a += _col(recs, "data_association", what)
        b += _col(recs, "inter_robot", what)
    return paired_difference(a, b, seed=3), high


def _mission_section(doc: Document, runs: Runs, name: str, title: str) -> str | None:
    recs = runs.select(name)
    if not recs:
        return None
    first = recs[0]
    doc.h(2, title)
    doc.p(f"`{Path(first['spec']['config']).name}`, {len(recs)} seeds. Per rendezvous of seed "
          f"{first['seed']} (the scenario file's seed first): the counted overlap under the "
          "run's signature (true overlap; count under the other signature), the selector's "
          "decision, the transform it used, the truth and the paper's (matched by follower).")
    paper = list(PAPER_MISSIONS[name])
    rows = []
    for i, rv in enumerate(first["result"]["rendezvous"]):
        p = next((q for q in paper if q["follower"] == rv["follower_id"]), None)
        if p is not None:
            paper.remove(p)
        err = rv["methods"]["selector"]["error_abs"]
        other = "width_z" if rv.get("signature", "width") == "width" else "width"
        rows.append([str(i + 1), f"{rv['follower_id']} → 1", f"{rv['time_s']:.1f}",
                     f"{rv['overlap']} ({rv['overlap_true']}; {other}: "
                     f"{rv['by_signature'][other]['overlap']})", LABELS[rv["decision"]],
                     LABELS.get(rv["method"], rv["method"]),
                     _T(rv["T"]) if rv["success"] else "failed", _T(rv["T_true"]),
                     f"{err[0]:.3f}, {err[1]:.3f}, {err[2]:.4f}",
                     "–" if p is None else f"{p['overlap']}, {LABELS[p['method']]}, {_T(p['T'])}"])
    doc.table(["#", "robots", "time [s]", "overlap (true; other signature)", "decision",
               "method used", "T used (dx, dy, θ)", "T true", "error |dx|, |dy|, |dθ|",
               "paper (overlap, method, T)"], rows)
    n_rv = max(len(r["result"]["rendezvous"]) for r in recs)
    rows = []
    for i in range(n_rv):
        rvs = [r["result"]["rendezvous"][i] for r in recs if len(r["result"]["rendezvous"]) > i]
        ov = [rv["overlap"] for rv in rvs]
        picks = sum(rv["decision"] == "data_association" for rv in rvs)
        cells = [_f(float(np.median([math.hypot(*rv["methods"][m]["error_abs"][:2])
                                     for rv in rvs])), 3)
                 for m in ("selector", "data_association", "inter_robot", "fused")]
        rows.append([str(i + 1), f"{int(np.median(ov))} ({min(ov)}–{max(ov)})",
                     f"{picks}/{len(rvs)}", *cells])
    doc.p(f"Over all {len(recs)} seeds (median translation error [m] per rendezvous):")
    doc.table(["#", "overlap median (range)", "DA chosen", "selector", "DA", "IR", "fused"],
              rows)
    gme = [r["result"]["global_map"]["error"].get("landmark_rmse_m") for r in recs]
    doc.p(f"Final global map landmark RMS error: median {_med_iqr(gme)} m over the seeds; "
          f"seed {first['seed']}: {first['result']['global_map']['error'].get('landmarks')} "
          "landmarks.")
    fname = f"{name}_global_map.png"
    doc.fig(fname, f"{title}: the final global map of seed {first['seed']} (squares: leader "
            "only; other markers: one follower only; hexagrams: fused).")
    return fname


def _claims(doc: Document, runs: Runs, design: Mapping[str, Any],
            cliff: Mapping[str, Any] | None) -> None:
    doc.h(2, "The paper's claims")
    doc.p("Evidence: paired comparisons over runs (same seed, same maps) of the translation "
          "error sqrt(dx² + dy²) and of the merged map's landmark RMS; a claim is confirmed "
          "when the 95 % bootstrap interval of the paired median difference excludes zero in "
          "its favour.")
    rows = []
    ks = runs.values("overlap", "overlap")
    large = [k for k in design.get("table3_overlaps", (22, 33)) if k in ks]
    if large:
        for what, unit in (("translation", "m"), ("landmark", "m")):
            c = paired_difference(_pool(runs, "overlap", "overlap", large, "data_association",
                                        what),
                                  _pool(runs, "overlap", "overlap", large, "inter_robot", what),
                                  seed=1)
            rows.append(["Data association beats inter-robot observation when the overlap is "
                         f"large (K = {', '.join(map(str, large))}; {what} error)",
                         _verdict(c, "data_association", "inter_robot"),
                         _cmp_text(c, "data_association", "inter_robot", unit)])
    small = [k for k in ks if k <= 2]
    if small:
        for what, unit in (("translation", "m"), ("landmark", "m")):
            c = paired_difference(_pool(runs, "overlap", "overlap", small, "inter_robot", what),
                                  _pool(runs, "overlap", "overlap", small, "data_association",
                                        what), seed=2)
            fails = int(np.nansum(_pool(runs, "overlap", "overlap", small, "data_association",
                                        "failed")))
            rows.append(["Inter-robot observation wins on disjoint maps (K = "
                         f"{', '.join(map(str, small))}; {what} error)",
                         _verdict(c, "inter_robot", "data_association"),
                         _cmp_text(c, "inter_robot", "data_association", unit)
                         + f"; RANSAC failed in {fails} runs"])
    if cliff is not None:
        bf = cliff["better_from"]
        if bf is None:
            verdict = "not confirmed (no K from which data association is always better)"
        elif bf == PAPER_THRESHOLD:
            verdict = "confirmed (data association is better from K = 10 on)"
        else:
            verdict = (f"not confirmed: the switch is a cliff at RANSAC's minimum supports "
                       f"(data association better at every K ≥ {bf})")
        rows.append([f"thr = {PAPER_THRESHOLD} shared landmarks is where data association "
                     "becomes the better method", verdict, _cliff_text(cliff)])
        wide = [e for e in cliff["per_k"] if e["K"] <= 4]
        if wide:
            picks = [(e["K"], int(np.nansum(_sig_col(runs.select("overlap", overlap=e["K"]),
                                                       "width", "picks_da"))), e["runs"])
                     for e in wide]
            rows.append(["The width signature tells the selector the overlap (section VI)",
                         "not confirmed" if any(p for _, p, _ in picks) else "confirmed",
                         "with width alone the selector picks data association in "
                         + ", ".join(f"{p}/{n} runs at K = {k}" for k, p, n in picks)
                         + " (see the counted-overlap columns)"])
    for sensor in NOISE_SENSORS_ORDER:
        if not runs.values("noise", "noise_m", noise_sensor=sensor):
            continue
        heading, what_noise = NOISE_READINGS[sensor]
        for what, unit in (("translation", "m"), ("landmark", "m")):
            c, high = _noise_claim(runs, sensor, what)
            rows.append([f"Data association is the better choice at large observation noise "
                         f"({heading}, {what_noise}, σ = {', '.join(f'{s:g}' for s in high)} m;"
                         f" {what} error)",
                         _verdict(c, "data_association", "inter_robot"),
                         _cmp_text(c, "data_association", "inter_robot", unit)])
    doc.table(["claim", "verdict", "evidence"], rows)


NOISE_SENSORS_ORDER = ("landmark", "inter_robot", "both")


def _definitions(doc: Document, design: Mapping[str, Any]) -> None:
    lay = design.get("layout", {})
    doc.h(2, "Experiment design and definitions")
    doc.ul([
        "Controlled-overlap scenario (`configs/reproduce/two_robot_overlap.toml`, Tables I-III,"
        " Fig. 2): robot 1 drives east along y = 0 from the origin, robot 2 south along x = 100 "
        "from (100, 100); they meet once, about 20 m apart (inter-robot sensor range), so the "
        "true T_1_2 = (100 m, 100 m, −π/2). "
        f"{lay.get('n_leader_only', 20)} landmarks only robot 1 sees, "
        f"{lay.get('n_follower_only', 20)} only robot 2 sees and K shared landmarks in the "
        f"meeting box {tuple(lay.get('shared_box', ()))} that both see before they meet; the "
        "true overlap of the two maps is recorded per run. FastSLAM 2.0 with 20 particles and "
        "known association per robot, sensor range 30 m, 180° field of view, σ = 0.1 m and 1° "
        "unless swept.",
        "Every run is the real pipeline: simulated FastSLAM 2.0 maps, overlap count, RANSAC "
        "data association, the inter-robot transform (eq. 7-9), the Fig. 3 selector (thr = 10)"
        ", the fused estimate, and merging (eq. 10-13).",
        "Transform error: (|dx|, |dy|, |dθ|) against the true T_1_2; translation error "
        "sqrt(dx² + dy²). A failed alignment is replaced by the identity, so its error is "
        "|T_true| (100 % relative error, as the paper's Table II reports).",
        "Relative error: |T_est,k − T_true,k| / |T_true,k| per component k ∈ {dx, dy, θ}.",
        "Landmark RMS: RMS of the x (y) differences of the merged map's landmarks to the true "
        "landmarks in robot 1's frame, robot 2's map merged with that method's transform.",
        "Overlap reading: per K, a paired bootstrap test of (inter-robot − data association) "
        "translation error over seeds and RANSAC's failure rate; the switch is where RANSAC "
        "starts to find its minimum supports (a cliff), not a crossing of median curves.",
        "Signature: every run counts overlap with "
        f"`signature = \"{design.get('signature', 'width')}\"` "
        "(the paper's: landmark width alone); each rendezvous also records the count under "
        "(width, z) and what the selector picks under each signature.",
        "Refinement: the paper's data association stops at RANSAC's best hypothesis "
        f"(`alignment.refine = {str(design.get('refine', False)).lower()}` in every run); the "
        "covariance-weighted Gauss-Newton refinement of the winner is beyond the paper and is "
        "shown beside it in Tables II and III (same maps).",
        "Poses: each robot sends the pose that belongs to its map (the maximum-weight "
        "particle's with the maximum-weight map, the combined pose with a combination).",
        "Seeds: run i of every grid cell uses seed i (missions: the scenario file's seed 1 "
        "first); each run's record (`runs/<run_id>.json`) holds its spec, seed, resolved "
        "config, generated landmarks, package version and results, and this report is rebuilt "
        "from those files alone.",
    ])


# ------------------------------------------------------------------------------ the report


def build_report(out_dir: Path) -> tuple[Document, dict[str, Any]]:
    """The report document and its figures (``name -> matplotlib figure``) from a sweep folder.

    Only run records are read (``runs/*.json``, restricted to ``sweep.json``'s run list when
    present), so the report regenerates exactly from its folder.
    """
    manifest, records = load_runs(out_dir)
    runs = Runs(tuple(records))
    design: dict[str, Any] = manifest.get("design", {})
    ok = [r for r in records if r.get("status") == "ok"]
    failed = [r for r in records if r.get("status") != "ok"]
    planned = manifest.get("runs", [r["run_id"] for r in records])
    missing = sorted(set(planned) - {r["run_id"] for r in records})
    versions = sorted({r.get("package", {}).get("version", "?") for r in records})
    per_cell: dict[str, int] = {}
    for r in records:
        e = r["spec"]["experiment"]
        per_cell[e] = max(per_cell.get(e, 0), int(r["seed"]))
    doc = Document()
    figures: dict[str, Any] = {}
    doc.h(1, "Reproduction of the paper's experiments (sections V and VI)")
    doc.p(f"mrslam {', '.join(versions) or '?'}; {len(planned)} runs planned, {len(ok)} "
          f"succeeded, {len(failed)} failed, {len(missing)} missing. Runs per grid cell: "
          + ", ".join(f"{e} {n}" for e, n in per_cell.items()) + ". "
          "The paper's numbers are the \"Reported figures\" of the project's NOTES.md.")
    if manifest.get("command"):
        doc.p(f"Generated by `{manifest['command']}`.")
    _definitions(doc, design)
    if runs.select("map_combination"):
        _table1(doc, runs, design)
    cliff = None
    if runs.select("overlap"):
        _table2(doc, runs, design)
        _table3(doc, runs, design)
        cliff = _overlap_sweep(doc, runs)
        figures["overlap_errors.png"] = overlap_figure(runs, cliff,
                                                       design.get("table3_overlaps", (22, 33)))
    for sensor in NOISE_SENSORS_ORDER:
        if _noise_section(doc, runs, sensor):
            name = f"fig2{NOISE_READINGS[sensor][0][-1]}_noise.png"
            figures[name] = noise_figure(runs, sensor)
    for name, title in (("two_robots", "Section VI.A: two robots"),
                        ("four_robots", "Section VI.B: four robots")):
        fname = _mission_section(doc, runs, name, title)
        if fname is not None:
            figures[fname] = mission_figure(runs.select(name)[0], title)
    if runs.select("overlap") or runs.select("noise"):
        _claims(doc, runs, design, cliff)
    if failed or missing:
        doc.h(2, "Failed and missing runs")
        doc.ul([f"`{r['run_id']}`: {r.get('error', 'unknown error')}" for r in failed]
               + [f"`{m}`: no record" for m in missing])
    return doc, figures


def write_report(out_dir: Path) -> tuple[Path, Path, list[Path]]:
    """Write ``report.md``, ``report.html``, the figures (PNG) and ``summary.md`` (the README's
    block, :func:`summary_markdown`) into ``out_dir``."""
    from mrslam.viz.style import close

    out_dir = Path(out_dir)
    doc, figures = build_report(out_dir)
    images: dict[str, bytes] = {}
    paths: list[Path] = []
    for name, fig in figures.items():
        p = out_dir / name
        save_figure(fig, p)
        close(fig)
        images[name] = p.read_bytes()
        paths.append(p)
    md = out_dir / "report.md"
    atomic_write_bytes(md, doc.markdown().encode())
    page = out_dir / "report.html"
    atomic_write_bytes(page, doc.html(images, "mrslam: reproduction of the paper").encode())
    atomic_write_bytes(out_dir / "summary.md", summary_markdown(out_dir).encode())
    return md, page, paths


# ------------------------------------------------------------------------ the README block

README_BEGIN = "<!-- reproduction summary: generated by `mrslam reproduce`, do not edit -->"
README_END = "<!-- end of the reproduction summary -->"


def summary_markdown(out_dir: Path, link: str = "docs/reproduction") -> str:
    """The README's reproduction summary, every number taken from the folder's runs (the same
    estimators as the report); figure and report links are prefixed by ``link``."""
    manifest, records = load_runs(out_dir)
    runs = Runs(tuple(records))
    design: dict[str, Any] = manifest.get("design", {})
    ok = [r for r in records if r.get("status") == "ok"]
    per_cell: dict[str, int] = {}
    for r in ok:
        e = r["spec"]["experiment"]
        per_cell[e] = max(per_cell.get(e, 0), int(r["seed"]))
    out: list[str] = [
        f"The committed report ([{link}/report.md]({link}/report.md)): {len(ok)} runs ("
        + ", ".join(f"{e} {n} per cell" for e, n in per_cell.items()) + "). Every run counts "
        f"overlap with the paper's width-only signature (`signature = "
        f"\"{design.get('signature', 'width')}\"`) and uses RANSAC's best hypothesis as the "
        f"paper does (`alignment.refine = {str(design.get('refine', False)).lower()}`); the "
        "Gauss-Newton refinement of the winner is beyond the paper and is shown beside it."]
    if runs.select("map_combination"):
        rows = ["| method | single map (pose sent) | ours |dx|, |dy| [m], |dθ| [rad] | paper |",
                "|---|---|---|---|"]
        for method in ("inter_robot", "data_association"):
            for mm in ("max_weight", "weighted"):
                recs = runs.select("map_combination", map_method=mm)
                if not recs:
                    continue
                med = [_quantiles(_col(recs, method, w))[1] for w in ("dx", "dy", "dtheta")]
                p = PAPER_TABLE1[(method, mm)]
                rows.append(f"| {LABELS[method]} | {MAP_LABELS[mm]} ({MAP_POSES[mm]}) | "
                            f"{_f(med[0], 2)}, {_f(med[1], 2)}, {_f(med[2], 3)} | "
                            f"{p[0]:g}, {p[1]:g}, {p[2]:g} |")
        out += [f"**Table I** (K = {design.get('table1_overlap', 22)}; medians over runs)",
                "\n".join(rows)]
    ks = runs.values("overlap", "overlap")
    if ks:
        k_hi = max(k for k in design.get("table2_overlaps", (2, 33)))
        recs = runs.select("overlap", overlap=k_hi)
        off = _quantiles(_col(recs, "data_association_unrefined", "translation"))[1]
        on = _quantiles(_col(recs, "data_association_refined", "translation"))[1]
        out.append(f"**Refinement** (beyond the paper; K = {k_hi}, median translation error): "
                   f"{_f(off, 2)} m with RANSAC's hypothesis alone, {_f(on, 2)} m refined.")
        cliff = overlap_cliff(runs)
        if cliff is not None:
            out.append(f"**Overlap** (Tables II-III): {_cliff_text(cliff)}")
        low = [k for k in ks if k <= 4]
        if low:
            parts = []
            for k in low:
                sel = runs.select("overlap", overlap=k)
                by_w = _f(_nanmedian(np.asarray(_sig_col(sel, "width", "overlap"))), 1)
                by_wz = _f(_nanmedian(np.asarray(_sig_col(sel, "width_z", "overlap"))), 1)
                parts.append(f"true {k}: counted {by_w} by width, {by_wz} by (width, z); the "
                             "selector picks data association in "
                             f"{int(np.nansum(_sig_col(sel, 'width', 'picks_da')))}/{len(sel)} "
                             f"and {int(np.nansum(_sig_col(sel, 'width_z', 'picks_da')))}/"
                             f"{len(sel)} runs")
            out.append("**Signature** (median counted overlap): " + "; ".join(parts) + ".")
    lines = []
    for sensor in NOISE_SENSORS_ORDER:
        if not runs.values("noise", "noise_m", noise_sensor=sensor):
            continue
        heading, what_noise = NOISE_READINGS[sensor]
        c, high = _noise_claim(runs, sensor)
        lines.append(f"- {heading}, {what_noise}: at σ ≥ {high[0]:g} m, IR − DA = "
                     f"{_f(float(c['median']), 2)} m [{_f(float(c['low']), 2)}, "
                     f"{_f(float(c['high']), 2)}] (paired, 95 %): "
                     f"{_verdict(c, 'data_association', 'inter_robot')}")
    if lines:
        out.append("**Fig. 2** (the paper: data association is the better choice at large "
                   "noise), translation error:\n" + "\n".join(lines))
        figs = " ".join(f"![{NOISE_READINGS[s][0]}]({link}/fig2{NOISE_READINGS[s][0][-1]}"
                        "_noise.png)" for s in NOISE_SENSORS_ORDER
                        if runs.values("noise", "noise_m", noise_sensor=s))
        out.append(figs)
    return "\n\n".join(out) + "\n"


def splice_readme(readme: str, summary: str) -> str:
    """``readme`` with the text between :data:`README_BEGIN` and :data:`README_END` replaced by
    ``summary`` (both markers must be present once)."""
    from mrslam.errors import InputError

    if readme.count(README_BEGIN) != 1 or readme.count(README_END) != 1:
        raise InputError("README: the reproduction summary markers are missing or repeated")
    head, rest = readme.split(README_BEGIN)
    _, tail = rest.split(README_END)
    return f"{head}{README_BEGIN}\n{summary}{README_END}{tail}"
