"""The report's sections: Tables I-III, the errors against overlap and their cliff, Fig. 2's
noise readings, the missions of sections VI.A/VI.B and the verdicts on the paper's claims
(paired comparisons over runs)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mrslam.experiments.report_document import _T, Document, _f, _med_iqr, _pct
from mrslam.experiments.report_paper import (
    LABELS,
    MAP_LABELS,
    MAP_POSES,
    NOISE_READINGS,
    NOISE_SENSORS_ORDER,
    PAPER_MISSIONS,
    PAPER_TABLE1,
    PAPER_TABLE2,
    PAPER_TABLE3,
    PAPER_THRESHOLD,
)
from mrslam.experiments.report_runs import Runs, _col, _first_rv, _sig_col, _tentative
from mrslam.experiments.report_stats import _nanmedian, paired_difference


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


#: the rule of :func:`robust_onset`, as the report states it
ONSET_RULE = ("the smallest K whose own cell is significant and from which a majority of the "
              "cells (that one included) are significant")


def robust_onset(significant: Sequence[bool], xs: Sequence[Any]
                 ) -> tuple[Any | None, tuple[int, int]]:
    """The smallest ``x`` whose cell is significant and from which more than half of the cells
    (``x`` and every larger one) are: one non-significant cell does not reset it. Returns
    ``(x, (significant cells from x, cells from x))``, or ``(None, (0, 0))``."""
    for i, sig in enumerate(significant):
        rest = list(significant[i:])
        if sig and 2 * sum(rest) > len(rest):
            return xs[i], (sum(rest), len(rest))
    return None, (0, 0)


def overlap_cliff(runs: Runs) -> dict[str, Any] | None:
    """Per K: RANSAC's failure rate and the paired test of (IR − DA) translation error; the
    onset is where data association becomes significantly better (:func:`robust_onset`), and
    the last K where RANSAC fails in most runs."""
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
    better_from, better_cells = robust_onset([e["verdict"] == "DA better" for e in per_k],
                                             [e["K"] for e in per_k])
    failing = [e["K"] for e in per_k if e["fail_rate"] > 0.5]
    from mrslam.align.ransac import RansacConfig

    return {"per_k": per_k, "better_from": better_from, "better_cells": better_cells,
            "last_failing": max(failing) if failing else None,
            "min_supports": RansacConfig().min_supports}


def _overlap_sweep(doc: Document, runs: Runs) -> dict[str, Any] | None:
    cliff = overlap_cliff(runs)
    if cliff is None:
        return None
    ks = [e["K"] for e in cliff["per_k"]]
    doc.h(3, f"Errors against overlap (K = {ks[0]} to {ks[-1]})")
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
    doc.p(_cliff_text(cliff, runs))
    doc.fig("overlap_errors.png", "Transform and landmark errors against the number of shared "
            "landmarks: median and IQR band over runs; open markers: the paper's Table III.")
    return cliff


#: a data-association transform this far (translation, m) from the truth is "wrong"
WRONG_M = 10.0


def _cliff_text(cliff: Mapping[str, Any], runs: Runs) -> str:
    """The overlap reading, every clause from the runs: what RANSAC does below its minimum
    supports (fails / returns a wrong transform, counted), and where data association becomes
    significantly better under :data:`ONSET_RULE`."""
    ms = cliff["min_supports"]
    low = [e for e in cliff["per_k"] if e["K"] < ms]
    parts = []
    if low:
        recs = [r for e in low for r in runs.select("overlap", overlap=e["K"])]
        failed = int(np.nansum(_col(recs, "data_association", "failed")))
        err = np.asarray(_col(recs, "data_association", "translation"), float)
        wrong = int(np.sum(err[np.isfinite(err)] > WRONG_M))
        good = int(np.sum(err[np.isfinite(err)] <= WRONG_M))
        parts.append(f"below RANSAC's {ms} minimum supports (K = "
                     f"{', '.join(str(e['K']) for e in low)}; {len(recs)} runs) it failed in "
                     f"{failed} runs, returned a transform more than {WRONG_M:g} m off in "
                     f"{wrong} and one within {WRONG_M:g} m in {good}")
    lf = cliff["last_failing"]
    parts.append(f"RANSAC fails in most runs at K ≤ {lf}" if lf is not None else
                 "RANSAC fails in no more than half the runs at any K")
    bf = cliff["better_from"]
    n_sig, n_cells = cliff.get("better_cells", (0, 0))
    if bf is None:
        parts.append(f"no K satisfies the onset rule ({ONSET_RULE})")
    else:
        parts.append(f"data association is significantly better from K = {bf} on ({n_sig} "
                     f"of the {n_cells} cells K ≥ {bf} significant; rule: {ONSET_RULE})")
    return "Reading: " + "; ".join(parts) + "."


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
          f"noise: **{_cell_tentative(runs, 'noise', 'noise_m')}"
          f"{_verdict(c, 'data_association', 'inter_robot')}**; "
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
        cells = [_available_median(rvs, m)
                 for m in ("selector", "data_association", "inter_robot", "fused")]
        rows.append([str(i + 1), f"{int(np.median(ov))} ({min(ov)}–{max(ov)})",
                     f"{picks}/{len(rvs)}", *cells])
    doc.p(f"Over all {len(recs)} seeds (median translation error [m] per rendezvous, over the "
          "seeds where the method gave a transform; \"n/N available\" when it did not in "
          "every seed: an unavailable method is counted, never scored as the identity):")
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


def _available_median(rvs: Sequence[Mapping[str, Any]], method: str) -> str:
    """Median translation error of ``method`` over the rendezvous where it gave a transform,
    with ``n/N available`` when it did not everywhere."""
    ok = [math.hypot(*rv["methods"][method]["error_abs"][:2]) for rv in rvs
          if rv["methods"][method]["success"]]
    med = _f(float(np.median(ok)), 3) if ok else "–"
    return med if len(ok) == len(rvs) else f"{med} ({len(ok)}/{len(rvs)} available)"


def _cell_tentative(runs: Runs, experiment: str, key: str) -> str:
    """``"tentative (n runs): "`` when the experiment's smallest cell holds fewer runs than the
    full report's (:func:`mrslam.experiments.report_runs._tentative`)."""
    cells: dict[tuple[Any, ...], int] = {}
    for r in runs.select(experiment):
        sp = r["spec"]
        cell = (sp.get(key), sp.get("noise_sensor"), sp.get("map_method"))
        cells[cell] = cells.get(cell, 0) + 1
    return _tentative(runs, experiment, min(cells.values())) if cells else ""


def _claims(doc: Document, runs: Runs, design: Mapping[str, Any],
            cliff: Mapping[str, Any] | None) -> None:
    doc.h(2, "The paper's claims")
    doc.p("Evidence: paired comparisons over runs (same seed, same maps) of the translation "
          "error sqrt(dx² + dy²) and of the merged map's landmark RMS; a claim is confirmed "
          "when the 95 % bootstrap interval of the paired median difference excludes zero in "
          "its favour.")
    rows = []
    ks = runs.values("overlap", "overlap")
    t_over = _cell_tentative(runs, "overlap", "overlap")
    t_noise = _cell_tentative(runs, "noise", "noise_m")
    large = [k for k in design.get("table3_overlaps", (22, 33)) if k in ks]
    if large:
        for what, unit in (("translation", "m"), ("landmark", "m")):
            c = paired_difference(_pool(runs, "overlap", "overlap", large, "data_association",
                                        what),
                                  _pool(runs, "overlap", "overlap", large, "inter_robot", what),
                                  seed=1)
            rows.append(["Data association beats inter-robot observation when the overlap is "
                         f"large (K = {', '.join(map(str, large))}; {what} error)",
                         t_over + _verdict(c, "data_association", "inter_robot"),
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
                         t_over + _verdict(c, "inter_robot", "data_association"),
                         _cmp_text(c, "inter_robot", "data_association", unit)
                         + f"; RANSAC failed in {fails} runs"])
    if cliff is not None:
        bf = cliff["better_from"]
        if bf is None:
            verdict = "not confirmed (no K from which data association is mostly better)"
        elif bf == PAPER_THRESHOLD:
            verdict = "confirmed (data association is better from K = 10 on)"
        else:
            verdict = f"not confirmed (data association significantly better from K = {bf})"
        rows.append([f"thr = {PAPER_THRESHOLD} shared landmarks is where data association "
                     "becomes the better method", t_over + verdict, _cliff_text(cliff, runs)])
        wide = [e for e in cliff["per_k"] if e["K"] <= 4]
        if wide:
            picks = [(e["K"], int(np.nansum(_sig_col(runs.select("overlap", overlap=e["K"]),
                                                       "width", "picks_da"))), e["runs"])
                     for e in wide]
            rows.append(["The width signature tells the selector the overlap (section VI)",
                         t_over + ("not confirmed" if any(p for _, p, _ in picks)
                                   else "confirmed"),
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
                         t_noise + _verdict(c, "data_association", "inter_robot"),
                         _cmp_text(c, "data_association", "inter_robot", unit)])
    doc.table(["claim", "verdict", "evidence"], rows)

