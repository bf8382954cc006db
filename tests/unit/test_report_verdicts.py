"""The report's verdicts and readings come from the runs: render the report from a subset of the
committed runs, alter the runs, render again, and the readings must follow the alteration."""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from mrslam.experiments.records import record_digest
from mrslam.experiments.report import build_report
from mrslam.experiments.report_tables import robust_onset

RUNS = Path(__file__).resolve().parents[2] / "docs" / "reproduction" / "runs"
SEEDS = 10


def _records() -> list[dict[str, Any]]:
    out = []
    for p in sorted(RUNS.glob("*.json")):
        name = p.stem
        if not name.startswith(("overlap-", "two_robots", "four_robots", "map_drift-")):
            continue
        if int(name.rsplit("-s", 1)[1]) > SEEDS:
            continue
        out.append(json.loads(p.read_text()))
    return out


def _render(tmp: Path, records: list[dict[str, Any]],
            alter: Callable[[dict[str, Any]], None] | None = None) -> str:
    (tmp / "runs").mkdir(parents=True)
    for rec in records:
        r = copy.deepcopy(rec)
        if alter is not None:
            alter(r)
        r["digest"] = record_digest(r)
        (tmp / "runs" / f"{r['run_id']}.json").write_text(json.dumps(r))
    doc, figures = build_report(tmp)
    from mrslam.viz.style import close

    for fig in figures.values():
        close(fig)
    return doc.markdown()


def _line(md: str, start: str) -> str:
    return next(x for x in md.splitlines() if x.startswith(start))


@pytest.fixture(scope="module")
def records() -> list[dict[str, Any]]:
    if not RUNS.is_dir():
        pytest.skip("no committed reproduction runs")
    return _records()


@pytest.fixture(scope="module")
def original(records: list[dict[str, Any]], tmp_path_factory: pytest.TempPathFactory) -> str:
    return _render(tmp_path_factory.mktemp("orig"), records)


def test_robust_onset_survives_one_cell() -> None:
    xs = [0, 2, 4, 6, 8, 10, 12]
    assert robust_onset([False, False, True, True, False, True, True], xs) == (4, (4, 5))
    # the last cell alone is a majority of one: the rule says so rather than "every K"
    assert robust_onset([False, True, False, False, False, False, True], xs) == (12, (1, 1))
    assert robust_onset([False] * 7, xs) == (None, (0, 0))


def test_every_verdict_is_there_with_its_run_count_and_tentative(original: str) -> None:
    # the overlap cells hold 10 of the full report's 50 runs: tentative
    for head in ("**Table II**", "**Table III**", "**Overlap threshold**"):
        assert f"{SEEDS} runs per" in _line(original, f"- tentative ({SEEDS} runs): {head}")
    # ... and so is every claim the overlap cells decide
    claims = original.split("## The paper's claims")[1]
    rows = [x for x in claims.splitlines() if x.startswith("| ") and "K = " in x]
    assert rows and all(f"| tentative ({SEEDS} runs): " in x for x in rows)
    # the missions hold all of the full report's 10 seeds: final
    for head in ("**VI.A**", "**VI.B**"):
        assert f"{SEEDS} seeds" in _line(original, f"- {head}")
    assert "## Beyond the paper, active here" in original
    assert "overlap signature threshold 0.05 m" in original
    assert "th1 in the NOTES distance form" in original


def test_vib_decision_follows_the_runs(records: list[dict[str, Any]], original: str,
                                       tmp_path: Path) -> None:
    vib = _line(original, "- **VI.B**")
    assert f"reproduced in 0/{SEEDS} seeds" in vib and "**not reproduced**" in vib
    assert 'signature = "width_z"' in vib

    def robot3_inter_robot(r: dict[str, Any]) -> None:
        if r["spec"]["experiment"] == "four_robots":
            for rv in r["result"]["rendezvous"]:
                if rv["follower_id"] == 3:
                    rv["decision"] = "inter_robot"

    vib2 = _line(_render(tmp_path, records, robot3_inter_robot),
                 "- **VI.B**")
    assert "**not reproduced**" not in vib2
    assert vib2.count(f"reproduced in {SEEDS}/{SEEDS} seeds") == 3


def test_unavailable_is_counted_not_scored_as_identity(records: list[dict[str, Any]],
                                                       original: str, tmp_path: Path) -> None:
    via = _line(original, "- **VI.A**")
    n_unavail = sum(not r["result"]["rendezvous"][1]["methods"]["inter_robot"]["success"]
                    for r in records if r["spec"]["experiment"] == "two_robots")
    assert n_unavail > 0
    assert f"inter-robot observation unavailable in {n_unavail}/{SEEDS} seeds" in via
    # the per-rendezvous table's IR median is over the available seeds only
    assert f"({SEEDS - n_unavail}/{SEEDS} available)" in original
    # no median equals the identity's error |T_true| = 56.569 m
    assert "56.569" not in original

    def all_available(r: dict[str, Any]) -> None:
        if r["spec"]["experiment"] == "two_robots":
            m = r["result"]["rendezvous"][1]["methods"]["inter_robot"]
            m["success"], m["error_abs"] = True, [0.5, 0.5, 0.01]

    md = _render(tmp_path, records, all_available)
    assert "unavailable" not in _line(md, "- **VI.A**")
    assert "0.707" in md  # the altered IR error, hypot(0.5, 0.5), is now the median


def test_overlap_reading_and_onset_follow_the_runs(records: list[dict[str, Any]],
                                                   original: str, tmp_path: Path) -> None:
    reading = _line(original, "Reading: below RANSAC's")

    def ransac_fails_below_12_and_is_worse_below_20(r: dict[str, Any]) -> None:
        if r["spec"]["experiment"] != "overlap":
            return
        k = r["spec"]["overlap"]
        rv = r["result"]["rendezvous"][0]
        da = rv["methods"]["data_association"]
        ir = math.hypot(*rv["methods"]["inter_robot"]["error_abs"][:2])
        if k < 12:
            da["success"] = False
        elif k < 20:
            da["error_abs"] = [ir + 5.0, 0.0, 0.01]
        else:
            da["error_abs"] = [max(ir - 0.5, 0.0) / 2, 0.0, 0.001]

    md = _render(tmp_path, records, ransac_fails_below_12_and_is_worse_below_20)
    reading2 = _line(md, "Reading: below RANSAC's")
    assert reading2 != reading
    n_low = sum(1 for r in records if r["spec"]["experiment"] == "overlap"
                and r["spec"]["overlap"] < 3)
    assert f"it failed in {n_low} runs" in reading2
    assert "RANSAC fails in most runs at K ≤ 10" in reading2
    assert "significantly better from K = 20 on" in reading2
    thr = _line(md, f"- tentative ({SEEDS} runs): **Overlap threshold**")
    assert "better from K = 20" in thr and "not reproduced" in thr


def test_the_gap_reading_follows_the_map_implied_transform(records: list[dict[str, Any]],
                                                           original: str,
                                                           tmp_path: Path) -> None:
    line = _line(original, f"- tentative ({SEEDS} runs): **Data-association gap")
    assert line.count("the gap is the maps' own drift") == 2

    def da_far_from_the_maps(r: dict[str, Any]) -> None:
        if r["spec"]["experiment"] == "map_drift":
            mi = r["result"]["rendezvous"][0]["map_implied"]
            mi["da_vs_map_abs"] = [5.0, 5.0, 0.1]
            mi["error_abs"] = [0.1, 0.1, 0.001]

    line2 = _line(_render(tmp_path, records, da_far_from_the_maps),
                  f"- tentative ({SEEDS} runs): **Data-association gap")
    assert "the maps' own drift" not in line2 and "the gap is the method" in line2
    assert "7.07 m from the map-implied transform" in line2
