"""The reproduction report: the paper's Tables I-III, Fig. 2, sections VI.A/VI.B and its claims,
our numbers beside the paper's, rebuilt from a sweep folder's ``runs/*.json`` alone.

Definitions (also printed in the report):

- transform error: ``(|dx|, |dy|, |dtheta|)`` of the estimate against the true ``T_1_2``
  (:func:`mrslam.geometry.transform_error`); translation error ``sqrt(dx^2 + dy^2)``.
- a failed or unavailable method: Table II scores it as the identity (100 %, the paper's
  convention); every absolute error counts it as unavailable (n of N) instead.
- relative error (Table II): ``|T_est,k - T_true,k| / |T_true,k|`` per component ``k`` (the
  angle difference wrapped to ``(-pi, pi]``); a failed alignment therefore scores 100 %.
- landmark RMS (Table III): RMS over the merged map's landmarks of the x (y) difference to the
  true landmark, in robot 1's frame, after merging robot 2's map with that method's transform.
- statistics over runs: medians, interquartile ranges; paired bootstrap over runs (seeded) for
  comparisons and for the crossing point.

:func:`write_report` writes ``report.md``, ``report.html`` (one self-contained page, figures
embedded as base64 PNG) and the figures as PNG files beside them.

Its parts: the paper's numbers and the report's labels (``report_paper``), the estimators
(``report_stats``), the run records and their metrics (``report_runs``), the document and its
number formats (``report_document``), the tables, readings and claims (``report_tables``), the
figures (``report_figures``) and the README block (``report_summary``), all modules of
:mod:`mrslam.experiments`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mrslam.experiments.report_document import Document
from mrslam.experiments.report_figures import mission_figure, noise_figure, overlap_figure
from mrslam.experiments.report_paper import NOISE_READINGS, NOISE_SENSORS_ORDER
from mrslam.experiments.report_runs import Runs, load_runs
from mrslam.experiments.report_summary import summary_markdown
from mrslam.experiments.report_tables import (
    _claims,
    _mission_section,
    _noise_section,
    _overlap_sweep,
    _table1,
    _table2,
    _table3,
)
from mrslam.io.results import atomic_write_bytes, save_figure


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
        "sqrt(dx² + dy²).",
        "Relative error: |T_est,k − T_true,k| / |T_true,k| per component k ∈ {dx, dy, θ}.",
        "Landmark RMS: RMS of the x (y) differences of the merged map's landmarks to the true "
        "landmarks in robot 1's frame, robot 2's map merged with that method's transform.",
        "Overlap reading: per K, a paired bootstrap test of (inter-robot − data association) "
        "translation error over seeds and RANSAC's failure rate; the onset of data "
        "association is the smallest K whose cell is significant and from which a majority "
        "of the cells are (one non-significant cell does not reset it).",
        "Unavailable methods: an absolute error (Tables I and III, the sweeps, the missions) "
        "is taken over the runs where the method gave a transform; the others are counted as "
        "unavailable (n of N), never scored as the identity. Only Table II keeps the paper's "
        "convention of the identity (100 %) for a failed alignment.",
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


def _verdicts(doc: Document, at: int, runs: Runs, design: Mapping[str, Any],
              cliff: Mapping[str, Any] | None) -> None:
    """Insert the verdicts and the list of mechanisms beyond the paper at block ``at``."""
    from mrslam.experiments.report_verdicts import beyond_paper, verdict_lines

    part = Document()
    part.h(2, "Verdicts")
    part.p("One line per table, figure and section of the paper: its test, its run count and "
           "whether the paper's result is reproduced; a cell with fewer runs than the full "
           "report's is marked tentative.")
    part.ul(verdict_lines(runs, design, cliff))
    extra = beyond_paper(runs)
    if extra:
        part.h(2, "Beyond the paper, active here")
        part.p("Read from the runs' resolved configs (experiments in brackets):")
        part.ul(extra)
    doc.blocks[at:at] = part.blocks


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
    commands = manifest.get("commands") or ([manifest["command"]] if manifest.get("command")
                                            else [])
    if commands:
        doc.p("Generated by " + ", then ".join(f"`{c}`" for c in commands) + ".")
    at_verdicts = len(doc.blocks)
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
    if runs.select("map_drift"):
        from mrslam.experiments.report_verdicts import gap_section

        gap_section(doc, runs, design)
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
    _verdicts(doc, at_verdicts, runs, design, cliff)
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

