"""The report's verdicts: one line per table, figure and section of the paper, each naming its
test and its run count, and the list of mechanisms beyond the paper active in the runs, all
computed from the run records (nothing here is prose about a number)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mrslam.experiments.report_document import _f
from mrslam.experiments.report_paper import (
    LABELS,
    MAP_LABELS,
    NOISE_READINGS,
    NOISE_SENSORS_ORDER,
    PAPER_MISSIONS,
    PAPER_TABLE1,
    PAPER_TABLE3,
    PAPER_THRESHOLD,
)
from mrslam.experiments.report_runs import Runs, _available, _col, _tentative
from mrslam.experiments.report_stats import _nanmedian, paired_difference

#: a relative error above this makes a transform unusable (Table II's "fails")
UNUSABLE_REL = 0.10


def _sig(c: Mapping[str, float | int], better: str, worse: str) -> str:
    if c["n"] == 0:
        return "not tested (no paired runs)"
    if c["low"] > 0:
        return f"{LABELS[better]} better"
    if c["high"] < 0:
        return f"{LABELS[worse]} better"
    return "no significant difference"


def _ci(c: Mapping[str, float | int]) -> str:
    return (f"median {_f(float(c['median']), 2)} m [{_f(float(c['low']), 2)}, "
            f"{_f(float(c['high']), 2)}], {c['n']} pairs")


def _table1(runs: Runs) -> str | None:
    parts = []
    n = 0
    for mm in ("max_weight", "weighted"):
        recs = runs.select("map_combination", map_method=mm)
        if not recs:
            continue
        n = len(recs)
        c = paired_difference(_col(recs, "data_association", "translation"),
                              _col(recs, "inter_robot", "translation"), seed=11)
        ratios = []
        for m in ("data_association", "inter_robot"):
            ours = _nanmedian(np.asarray(_col(recs, m, "translation")))
            p = PAPER_TABLE1[(m, mm)]
            ratios.append(f"{LABELS[m]} {_f(ours, 2)} m vs the paper's "
                          f"{_f(math.hypot(p[0], p[1]), 2)} m")
        expect = "data association better"
        got = _sig(c, "data_association", "inter_robot")
        parts.append(f"{MAP_LABELS[mm]} map: {got} ({_ci(c)}; paper: {expect}: "
                     f"{'reproduced' if got == expect else 'not reproduced'}); median "
                     "translation error " + ", ".join(ratios))
    if not parts:
        return None
    return (_tentative(runs, "map_combination", n) + "**Table I** (paired bootstrap of IR − DA "
            f"translation error, {n} runs per row): " + "; ".join(parts) + ".")


def _table2(runs: Runs, design: Mapping[str, Any]) -> str | None:
    little, large = design.get("table2_overlaps", (2, 33))
    r_little = runs.select("overlap", overlap=little)
    r_large = runs.select("overlap", overlap=large)
    if not r_little or not r_large:
        return None
    parts = []
    for k, recs, paper_unusable in ((little, r_little, True), (large, r_large, False)):
        rel = np.array([_col(recs, "data_association", w) for w in ("rel_dx", "rel_dy")])
        unusable = int(np.sum(np.nanmax(rel, axis=0) > UNUSABLE_REL))
        failed = int(np.nansum(_col(recs, "data_association", "failed")))
        frac = unusable / len(recs)
        ok = frac > 0.5 if paper_unusable else frac < 0.5
        parts.append(f"K = {k}: data association unusable (failed, or relative dx or dy error "
                     f"> {100 * UNUSABLE_REL:g} %) in {unusable}/{len(recs)} runs ({failed} "
                     f"failed); the paper: {'unusable (100 %)' if paper_unusable else 'usable'}"
                     f": {'reproduced' if ok else 'not reproduced'}")
    n = min(len(r_little), len(r_large))
    return (_tentative(runs, "overlap", n) + "**Table II** (count of unusable data-association "
            f"transforms, {n} runs per overlap): " + "; ".join(parts) + ".")


def _unpaired(a: Sequence[float], b: Sequence[float], seed: int, n_boot: int = 2000
              ) -> dict[str, float | int]:
    """Median(b) − median(a) with a bootstrap 95 % interval (independent samples)."""
    aa = np.asarray([x for x in a if np.isfinite(x)], float)
    bb = np.asarray([x for x in b if np.isfinite(x)], float)
    if aa.size == 0 or bb.size == 0:
        return {"n": 0, "median": math.nan, "low": math.nan, "high": math.nan}
    rng = np.random.default_rng(seed)
    d = (np.median(bb[rng.integers(0, bb.size, (n_boot, bb.size))], axis=1)
         - np.median(aa[rng.integers(0, aa.size, (n_boot, aa.size))], axis=1))
    return {"n": int(min(aa.size, bb.size)), "median": float(np.median(bb) - np.median(aa)),
            "low": float(np.percentile(d, 2.5)), "high": float(np.percentile(d, 97.5))}


def _table3(runs: Runs, design: Mapping[str, Any]) -> str | None:
    k1, k2 = design.get("table3_overlaps", (22, 33))
    r1, r2 = runs.select("overlap", overlap=k1), runs.select("overlap", overlap=k2)
    if not r1 or not r2:
        return None
    parts = []
    for k, recs in ((k1, r1), (k2, r2)):
        c = paired_difference(_col(recs, "data_association", "translation"),
                              _col(recs, "inter_robot", "translation"), seed=20 + k)
        got = _sig(c, "data_association", "inter_robot")
        parts.append(f"K = {k}: {got} ({_ci(c)}; paper: data association better: "
                     f"{'reproduced' if got == 'data association better' else 'not reproduced'})")
    p1 = math.hypot(*(PAPER_TABLE3[("data_association", w)][0] for w in ("dx", "dy")))
    p2 = math.hypot(*(PAPER_TABLE3[("data_association", w)][1] for w in ("dx", "dy")))
    t = _unpaired(_col(r1, "data_association", "translation"),
                  _col(r2, "data_association", "translation"), seed=23)
    trend = ("improves" if t["high"] < 0 else "worsens" if t["low"] > 0
             else "no significant change")
    parts.append(f"trend K = {k1} → {k2} of data association's translation error: ours "
                 f"{trend} (median difference {_f(float(t['median']), 2)} m "
                 f"[{_f(float(t['low']), 2)}, {_f(float(t['high']), 2)}], unpaired bootstrap); "
                 f"the paper improves {_f(p1, 2)} → {_f(p2, 2)} m: "
                 f"{'reproduced' if trend == 'improves' else 'not reproduced'}")
    n = min(len(r1), len(r2))
    return (_tentative(runs, "overlap", n) + "**Table III** (paired bootstrap of IR − DA "
            f"translation error per K, {n} runs per K): " + "; ".join(parts) + ".")


def _fig2(runs: Runs) -> list[str]:
    from mrslam.experiments.report_tables import _noise_claim

    out = []
    for sensor in NOISE_SENSORS_ORDER:
        noises = runs.values("noise", "noise_m", noise_sensor=sensor)
        if not noises:
            continue
        heading, what = NOISE_READINGS[sensor]
        c, high = _noise_claim(runs, sensor)
        n = len(runs.select("noise", noise_m=noises[0], noise_sensor=sensor))
        got = _sig(c, "data_association", "inter_robot")
        out.append(_tentative(runs, "noise", n) + f"**{heading}** ({what}; paired bootstrap "
                   f"of IR − DA translation error pooled over σ = "
                   f"{', '.join(f'{s:g}' for s in high)} m, {n} runs per σ): {got} "
                   f"({_ci(c)}); the paper: data association better at large noise: "
                   f"{'reproduced' if got == 'data association better' else 'not reproduced'}.")
    return out


def _threshold(cliff: Mapping[str, Any] | None, runs: Runs) -> str | None:
    from mrslam.experiments.report_tables import ONSET_RULE

    if cliff is None:
        return None
    bf = cliff["better_from"]
    n = min(e["runs"] for e in cliff["per_k"])
    ks = [e["K"] for e in cliff["per_k"]]
    if bf is None:
        got, ok = "no onset", False
    else:
        sig, cells = cliff["better_cells"]
        got = f"data association significantly better from K = {bf} ({sig} of {cells} cells)"
        near = [k for k in ks if abs(ks.index(k) - ks.index(bf)) <= 1]
        ok = PAPER_THRESHOLD in near
    return (_tentative(runs, "overlap", n) + "**Overlap threshold** (paired bootstrap of IR − "
            f"DA per K over K = {ks[0]}-{ks[-1]}, {n} runs per K; onset: {ONSET_RULE}): {got}; "
            f"the paper's thr = {PAPER_THRESHOLD}: "
            f"{'reproduced (within one grid step)' if ok else 'not reproduced'}.")


def _mission(runs: Runs, name: str, title: str) -> list[str]:
    recs = runs.select(name)
    if not recs:
        return []
    out = []
    paper = list(PAPER_MISSIONS[name])
    first = recs[0]["result"]["rendezvous"]
    for i, rv0 in enumerate(first):
        p = next((q for q in paper if q["follower"] == rv0["follower_id"]), None)
        if p is None:
            continue
        paper.remove(p)
        rvs = [r["result"]["rendezvous"][i] for r in recs if len(r["result"]["rendezvous"]) > i
               and r["result"]["rendezvous"][i]["follower_id"] == rv0["follower_id"]]
        n = len(rvs)
        same = sum(rv["decision"] == p["method"] for rv in rvs)
        ov = [rv["overlap"] for rv in rvs]
        true = [rv["overlap_true"] for rv in rvs]
        sel = [math.hypot(*rv["methods"]["selector"]["error_abs"][:2]) for rv in rvs
               if rv["methods"]["selector"]["success"]]
        ir_ok, _ = _available([{"result": {"rendezvous": [rv]}} for rv in rvs], "inter_robot")
        line = (f"rendezvous {i + 1} (robot {rv0['follower_id']} → 1): the paper's decision "
                f"{LABELS[p['method']]} (overlap {p['overlap']}) reproduced in {same}/{n} seeds "
                f"(counted overlap {min(ov)}-{max(ov)}, true {min(true)}-{max(true)})")
        if same * 2 <= n:
            wz = [rv["by_signature"]["width_z"] for rv in rvs if "by_signature" in rv]
            wz_same = sum(b["decision"] == p["method"] for b in wz)
            wz_ov = [b["overlap"] for b in wz]
            line += (f": **not reproduced**; with `signature = \"width_z\"` the count is "
                     f"{min(wz_ov)}-{max(wz_ov)} and the selector would choose "
                     f"{LABELS[p['method']]} in {wz_same}/{len(wz)} seeds" if wz else
                     ": **not reproduced**; the runs do not record the width_z count")
        if p["T"] is not None:
            pe = math.hypot(p["T"][0] - rv0["T_true"][0], p["T"][1] - rv0["T_true"][1])
            line += (f"; translation error of the transform used: ours median "
                     f"{_f(float(np.median(sel)) if sel else math.nan, 2)} m "
                     f"({len(sel)}/{n} seeds with a transform), the paper's T "
                     f"{_f(pe, 2)} m from our true T")
        else:
            line += ("; the paper prints no transform (ours median "
                     f"{_f(float(np.median(sel)) if sel else math.nan, 2)} m)")
        if ir_ok < n:
            line += f"; inter-robot observation unavailable in {n - ir_ok}/{n} seeds"
        out.append(line)
    n = len(recs)
    return [_tentative(runs, name, n) + f"**{title}** (decision and transform per rendezvous "
            f"against the paper's, {n} seeds): " + "; ".join(out) + "."]


def verdict_lines(runs: Runs, design: Mapping[str, Any], cliff: Mapping[str, Any] | None
                  ) -> list[str]:
    """One line per table, figure and section of the paper that the runs cover."""
    lines = [_table1(runs), _table2(runs, design), _table3(runs, design), *_fig2(runs),
             _threshold(cliff, runs), gap_verdict(runs, design)]
    lines += _mission(runs, "two_robots", "VI.A")
    lines += _mission(runs, "four_robots", "VI.B")
    return [x for x in lines if x]


#: config field -> (the paper's value, or None when it gives none; what it is)
PAPER_SETTINGS: dict[tuple[str, str], tuple[Any, str]] = {
    ("team", "geometric_constraint"): ("squared", "th1 in the NOTES distance form "
                                       "| |u'| − |u| | < th1, not the printed squared form"),
    ("team", "overlap_signature_threshold_m"): (None, "overlap signature threshold {v:g} m "
                                                "(the paper gives none)"),
    ("team", "low_overlap"): ("inter_robot", "team.low_overlap = \"{v}\" below thr"),
    ("team", "transform_covariance"): ("relative", "team.transform_covariance = \"{v}\""),
    ("team", "strategy"): ("paper", "team.strategy = \"{v}\" instead of Fig. 3's selector"),
    ("team", "inflate_transform_uncertainty"): (False, "the transform's uncertainty inflated "
                                                "into the merged covariances"),
    ("alignment", "refine"): (False, "Gauss-Newton refinement of RANSAC's winner"),
    ("map", "handoff_covariance"): ("combination", "the handed-over map's covariance "
                                    "moment-matched (eq. 15 corrected)"),
    ("", "signature"): ("width", "overlap counted with signature \"{v}\""),
}


def beyond_paper(runs: Runs) -> list[str]:
    """Mechanisms beyond the paper active in the runs, read from their resolved configs, with
    the experiments they are active in; the robot-robot NIS check (no config field) with the
    rendezvous where the inter-robot method was unavailable after a follower's first."""
    active: dict[str, list[str]] = {}
    exps: dict[str, dict[str, Any]] = {}
    for r in runs.records:
        if r.get("status") == "ok":
            exps.setdefault(r["spec"]["experiment"], r["config"])
    for exp, cfg in exps.items():
        for (sec, key), (paper, text) in PAPER_SETTINGS.items():
            v = (cfg if not sec else cfg.get(sec, {})).get(key)
            if v is not None and v != paper:
                active.setdefault(text.format(v=v), []).append(exp)
    out = [f"{text} ({', '.join(e)})" for text, e in active.items()]
    out += _leader_checks(runs)
    return out


def _leader_checks(runs: Runs) -> list[str]:
    """The leader's checks beyond the paper (no config field): the robot-robot NIS gate on
    every sighting after a follower's first alignment, and the acceptance of a transform for
    the mission's global map, counted from the records that carry their accounts."""
    from mrslam.align.verify import VerifyConfig

    later = unavailable = gated = recorded = refused = checked = 0
    exps: set[str] = set()
    for r in runs.records:
        if r.get("status") != "ok":
            continue
        seen: set[int] = set()
        for rv in r["result"]["rendezvous"]:
            if "accepted" in rv:
                checked += 1
                refused += not rv["accepted"]
            if rv["follower_id"] in seen:
                later += 1
                exps.add(r["spec"]["experiment"])
                unavailable += not rv["methods"]["inter_robot"]["success"]
                if "robot_gate" in rv:
                    recorded += 1
                    gated += "inconsistent" in rv["robot_gate"]
            seen.add(rv["follower_id"])
    out = []
    if later:
        prob = VerifyConfig().robot_gate_probability
        why = (f"; the records of {recorded} of them say the gate dropped the sighting at "
               f"{gated}" if recorded else "; the records do not say whether the gate or the "
               "range removed it")
        out.append(f"the robot-robot NIS check (chi-square, 4 dof, probability {prob:g}; no "
                   "config field) gates every sighting after a follower's first alignment "
                   "against the accepted transform: the inter-robot method was unavailable at "
                   f"{unavailable} of {later} such rendezvous ({', '.join(sorted(exps))})"
                   + why + "; an unavailable method is counted, not scored")
    if checked:
        out.append("the leader's acceptance check (support and consistency of a transform "
                   "before it enters the mission's global map; no config field) refused "
                   f"{refused} of {checked} recorded rendezvous; the per-method tables merge "
                   "each method's transform regardless, only the missions' final global map "
                   "depends on it")
    return out


def _gap_cols(recs: Sequence[Mapping[str, Any]]) -> dict[str, list[float]]:
    """Per run with a map-implied transform: translation errors of data association and of the
    map-implied transform against the truth, and of data association against the latter."""
    out: dict[str, list[float]] = {"da": [], "map": [], "da_map": []}
    for r in recs:
        if not r["result"]["rendezvous"]:
            continue
        rv = r["result"]["rendezvous"][0]
        mi = rv.get("map_implied")
        if mi is None or "da_vs_map_abs" not in mi:
            continue
        out["da"].append(math.hypot(*rv["methods"]["data_association"]["error_abs"][:2]))
        out["map"].append(math.hypot(*mi["error_abs"][:2]))
        out["da_map"].append(math.hypot(*mi["da_vs_map_abs"][:2]))
    return out


def gap_rows(runs: Runs, design: Mapping[str, Any]) -> list[tuple[int, dict[str, list[float]]]]:
    """Table III's overlaps with the runs that record the map-implied transform."""
    out = []
    for k in design.get("table3_overlaps", (22, 33)):
        cols = _gap_cols(runs.select("map_drift", overlap=k))
        if cols["da"]:
            out.append((int(k), cols))
    return out


def gap_verdict(runs: Runs, design: Mapping[str, Any]) -> str | None:
    """Why data association is worse than the paper's at Table I/III's overlaps: its distance
    to the transform the two maps imply (the method's own error) against that transform's error
    (each robot's own map drift, which no alignment from landmarks can remove)."""
    rows = gap_rows(runs, design)
    if not rows:
        return None
    parts = []
    for k, c in rows:
        da, mp, dm = (float(np.median(c[w])) for w in ("da", "map", "da_map"))
        paper = math.hypot(*(PAPER_TABLE3[("data_association", w)][
            list(design.get("table3_overlaps", (22, 33))).index(k)] for w in ("dx", "dy")))
        cause = ("the maps' own drift" if dm < 0.5 * mp else
                 "the method (RANSAC's hypothesis), not only the maps")
        parts.append(f"K = {k} ({len(c['da'])} runs): data association {_f(da, 2)} m from the "
                     f"truth, {_f(dm, 2)} m from the map-implied transform, which is itself "
                     f"{_f(mp, 2)} m from the truth (paper: {_f(paper, 2)} m): the gap is "
                     f"{cause}")
    n = min(len(c["da"]) for _, c in rows)
    return (_tentative(runs, "map_drift", n) + "**Data-association gap to the paper** (medians of "
            "translation errors; the map-implied transform is the least-squares SE(2) fit of "
            "the follower's mapped landmarks onto the leader's at the truly shared ones): "
            + "; ".join(parts) + ".")


def gap_section(doc: Any, runs: Runs, design: Mapping[str, Any]) -> bool:
    """The map-drift experiment as a table: data association against the truth and against
    the map-implied transform, and the latter against the truth, per Table III overlap."""
    from mrslam.experiments.report_document import _med_iqr

    rows = gap_rows(runs, design)
    if not rows:
        return False
    ks = list(design.get("table3_overlaps", (22, 33)))
    doc.h(3, "The data-association gap: the method against each robot's own map drift")
    doc.p("The `map_drift` runs repeat Table III's overlaps and record the transform the two maps "
          "imply: the least-squares SE(2) fit of the follower's mapped landmarks onto the "
          "leader's at the landmarks both mapped (true ids). Its error against the truth is "
          "what the robots' own map drift leaves to any alignment from landmarks; data "
          "association's distance to it is the method's own error. Median (IQR) translation "
          "errors [m].")
    table = []
    for k, c in rows:
        paper = math.hypot(*(PAPER_TABLE3[("data_association", w)][ks.index(k)]
                             for w in ("dx", "dy")))
        table.append([str(k), _med_iqr(c["da"]), _med_iqr(c["da_map"]), _med_iqr(c["map"]),
                      _f(paper), str(len(c["da"]))])
    doc.table(["K", "data association vs truth", "data association vs map-implied",
               "map-implied vs truth", "paper, data association", "runs"], table)
    line = gap_verdict(runs, design)
    if line:
        doc.p(line)
    return True
