"""``mrslam reproduce``: the sweep runner (resume, failures, executors), run records, the report
and its estimators."""

from __future__ import annotations

import json
import math
import shutil
import signal
import threading
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from mrslam.errors import InputError
from mrslam.experiments.records import RUN_SCHEMA
from mrslam.experiments.report import write_report
from mrslam.experiments.report_runs import load_runs
from mrslam.experiments.report_stats import (
    bootstrap_crossing,
    crossing_point,
    paired_difference,
    relative_error,
)
from mrslam.experiments.reproduce import reproduce
from mrslam.experiments.reproduce_run import run_one
from mrslam.experiments.reproduce_specs import Design, RunSpec, plan_runs
from mrslam.experiments.reproduce_sweep import check_scheduler, run_path, run_sweep

#: a tiny design: every experiment, one seed per cell
TINY = Design(overlaps=(2, 22, 33), table1_overlap=22, table2_overlaps=(2, 33),
              table3_overlaps=(22, 33), noise_overlap=22, noises_m=(0.1, 5.0))


def _strip(rec: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in rec.items() if k not in ("timing", "digest")}


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduce") / "pool"
    with ProcessPoolExecutor(max_workers=2) as ex:
        res = reproduce(out, runs=1, design=TINY, executor=ex)
    assert res.summary.failed == 0
    return out


# ------------------------------------------------------------------------------ estimators


def test_relative_error_hand_made() -> None:
    rel = relative_error([1.0, 2.0, 0.1], [10.0, -40.0, 0.5])
    np.testing.assert_allclose(rel, [0.1, 0.05, 0.2])
    # a failed alignment replaced by the identity scores 100 %
    T_true = np.array([100.0, 100.0, -math.pi / 2])
    np.testing.assert_allclose(relative_error(np.abs(T_true), T_true), [1.0, 1.0, 1.0])
    # a zero true component has no relative error
    assert np.isnan(relative_error([1.0, 1.0, 0.0], [5.0, 5.0, 0.0])[2])


def test_crossing_point_on_synthetic_curves() -> None:
    x = np.arange(0, 41, 2, dtype=float)
    a = 30.0 - x            # method a improves with x
    b = np.full_like(x, 10.0)
    c, status = crossing_point(x, a, b)
    assert status == "crossed" and c == pytest.approx(20.0)
    # between grid points: linear interpolation (a = 31 - x crosses b = 10 at 21)
    c, _ = crossing_point(x, 31.0 - x, b)
    assert c == pytest.approx(21.0)
    assert crossing_point(x, a + 100.0, b) == (None, "b_always_better")
    assert crossing_point(x, a - 100.0, b) == (0.0, "a_never_worse")


def test_bootstrap_crossing_spread_contains_the_truth() -> None:
    rng = np.random.default_rng(3)
    x = np.arange(0, 41, 2, dtype=float)
    runs = 40
    a = (30.0 - x)[None, :] + rng.normal(0.0, 2.0, (runs, x.size))
    b = 10.0 + rng.normal(0.0, 2.0, (runs, x.size))
    out = bootstrap_crossing(x, a, b, n_boot=300, seed=1)
    assert out["status"] == "crossed"
    assert out["low"] <= 20.0 <= out["high"]
    assert out["high"] - out["low"] < 6.0
    assert out["crossed_fraction"] == 1.0


def test_paired_difference_sign() -> None:
    a = np.array([1.0, 2.0, 3.0, 4.0, 5.0] * 4)
    cmp = paired_difference(a, a + 1.0, n_boot=200)
    assert cmp["median"] == pytest.approx(1.0) and cmp["low"] > 0 and cmp["a_better"] == 1.0


# --------------------------------------------------------------------------------- runs


def test_plan_runs_and_bad_input() -> None:
    specs = plan_runs(["overlap"], runs=2, design=TINY)
    assert [s.run_id for s in specs][:2] == ["overlap-K02-s001", "overlap-K02-s002"]
    assert len(specs) == 6 and len({s.run_id for s in specs}) == 6
    with pytest.raises(InputError, match="unknown experiment"):
        plan_runs(["table9"])
    with pytest.raises(InputError, match="--runs"):
        plan_runs(runs=0)
    with pytest.raises(InputError, match="scheduler"):
        check_scheduler("localhost:8786")
    assert check_scheduler("tcp://127.0.0.1:8786") == "tcp://127.0.0.1:8786"


def test_identical_seeds_give_identical_records() -> None:
    spec = RunSpec("overlap", 5, TINY.base_config, overlap=4, layout=TINY.layout,
                   signature="width", refine=False)
    r1, r2 = run_one(spec), run_one(spec)
    assert r1["status"] == "ok"
    assert json.dumps(_strip(r1), sort_keys=True) == json.dumps(_strip(r2), sort_keys=True)
    # the record says how to regenerate it
    assert r1["seed"] == 5 and r1["config"]["seed"] == 5 and r1["package"]["version"]
    assert len(r1["landmarks"]["rows"]) == 20 + 20 + 4
    rv = r1["result"]["rendezvous"][0]
    assert rv["overlap_true"] == 4
    assert set(rv["methods"]) == {"data_association", "inter_robot", "selector", "fused",
                                  "data_association_refined", "data_association_unrefined"}
    # the paper's setup: width-only signature, no refinement; the other choices are recorded
    assert rv["signature"] == "width" and rv["refine"] is False
    assert rv["methods"]["data_association_unrefined"] == rv["methods"]["data_association"]
    assert rv["by_signature"]["width_z"]["overlap"] == 4  # (width, z) counts the true overlap
    assert rv["by_signature"]["width"]["overlap"] >= rv["by_signature"]["width_z"]["overlap"]
    other = run_one(RunSpec("overlap", 6, TINY.base_config, overlap=4, layout=TINY.layout))
    assert other["landmarks"] != r1["landmarks"]


_CALLS: list[str] = []
_LOCK = threading.Lock()


def _fake_task(spec: RunSpec) -> dict[str, Any]:
    """A stand-in run: records the call; the K = 2, seed 2 run raises."""
    with _LOCK:
        _CALLS.append(spec.run_id)
    if spec.overlap == 2 and spec.seed == 2:
        raise RuntimeError("injected failure")
    return {"schema": RUN_SCHEMA, "run_id": spec.run_id, "status": "ok", "spec": spec.to_dict(),
            "seed": spec.seed, "result": {"rendezvous": []}}


def test_sweep_records_failures_and_resumes(tmp_path: Path) -> None:
    specs = plan_runs(["overlap"], runs=3, design=Design(overlaps=(2, 4)))
    _CALLS.clear()
    with ThreadPoolExecutor(max_workers=2) as ex:
        s1 = run_sweep(specs, tmp_path, ex, task=_fake_task)
    assert (s1.computed, s1.failed, s1.reused) == (6, 1, 0)
    assert s1.failed_ids == ["overlap-K02-s002"]
    failed = json.loads(run_path(tmp_path, specs[1]).read_text())
    assert failed["status"] == "error" and "injected failure" in failed["error"]
    assert "RuntimeError" in failed["traceback"]
    assert all(run_path(tmp_path, s).is_file() for s in specs)  # the sweep went on
    # interrupted sweep: delete two finished runs; only those (and the failure) recompute
    for s in (specs[0], specs[4]):
        run_path(tmp_path, s).unlink()
    _CALLS.clear()
    with ThreadPoolExecutor(max_workers=2) as ex:
        s2 = run_sweep(specs, tmp_path, ex, task=_fake_task)
    assert sorted(_CALLS) == sorted([specs[0].run_id, specs[1].run_id, specs[4].run_id])
    assert (s2.reused, s2.computed) == (3, 3)
    _CALLS.clear()
    with ThreadPoolExecutor(max_workers=2) as ex:
        s3 = run_sweep(specs, tmp_path, ex, task=_fake_task, retry_failed=False)
    assert _CALLS == [] and s3.reused == 6


def test_resume_real_runs_recomputes_only_deleted(tiny_sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy"
    shutil.copytree(tiny_sweep, out)
    victim = out / "runs" / "overlap-K22-s001.json"
    before = victim.read_text()
    victim.unlink()
    done: list[str] = []
    with ThreadPoolExecutor(max_workers=1) as ex:
        res = reproduce(out, runs=1, design=TINY, executor=ex,
                        on_done=lambda rec, _s: done.append(rec["run_id"]))
    assert done == ["overlap-K22-s001"]
    assert res.summary.reused == res.summary.planned - 1
    assert _strip(json.loads(victim.read_text())) == _strip(json.loads(before))
    assert (out / "report.md").read_text() == (tiny_sweep / "report.md").read_text()


# ------------------------------------------------------------------------------- report


def test_report_has_every_table_with_the_papers_numbers(tiny_sweep: Path) -> None:
    md = (tiny_sweep / "report.md").read_text()
    for heading in ("Table I:", "Table II:", "Table III:", "## Fig. 2a", "## Fig. 2b",
                    "## Fig. 2c", "Section VI.A",
                    "Section VI.B", "The paper's claims", "Experiment design and definitions"):
        assert heading in md
    # the paper's reported figures (NOTES.md) beside ours
    for paper in ("4.7347 m, 5.6185 m, 0.1096 rad", "0.3938 m, 0.3386 m, 0 rad", "7.303 %",
                  "3.3403 %", "0.36515", "8.2956", "1.50365", "(39.09, -39.42, -0.0013)",
                  "(36.81, 41.65, 0.11)"):
        assert paper in md, paper
    _, records = load_runs(tiny_sweep)
    rec = next(r for r in records if r["run_id"] == "overlap-K33-s001")
    dx = rec["result"]["rendezvous"][0]["methods"]["data_association"]["error_abs"][0]
    assert f"{dx:.3f} ({dx:.3f}–{dx:.3f})" in md  # our Table III cell for one run
    assert "moment-matched combination" in md
    for claim in ("when the overlap is large", "disjoint maps", "becomes the better method",
                  "large observation noise", "minimum supports", "## Verdicts",
                  "## Beyond the paper, active here", "tentative (1 run): **Table III**",
                  "refinement on (beyond the paper)", "counted, width (paper)",
                  "the maximum-weight particle's pose"):
        assert claim in md
    page = (tiny_sweep / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 6 and "<table>" in page
    for png in ("fig2a_noise.png", "fig2b_noise.png", "fig2c_noise.png", "overlap_errors.png",
                "two_robots_global_map.png",
                "four_robots_global_map.png"):
        assert (tiny_sweep / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"({png})" in md


def test_report_regenerates_from_the_folder(tiny_sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    shutil.copytree(tiny_sweep / "runs", out / "runs")
    shutil.copy(tiny_sweep / "sweep.json", out / "sweep.json")
    write_report(out)
    assert (out / "report.md").read_text() == (tiny_sweep / "report.md").read_text()


def test_dask_cluster_gives_the_process_pools_report(tiny_sweep: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "dask"
    with distributed.LocalCluster(host="127.0.0.1", n_workers=2, processes=True,
                                  threads_per_worker=1, dashboard_address=None) as cluster:
        res = reproduce(out, runs=1, design=TINY, scheduler=cluster.scheduler_address)
    assert res.summary.failed == 0 and res.summary.computed == res.summary.planned
    assert (out / "report.md").read_text() == (tiny_sweep / "report.md").read_text()
    for p in sorted((tiny_sweep / "runs").glob("*.json")):
        assert _strip(json.loads((out / "runs" / p.name).read_text())) == _strip(
            json.loads(p.read_text())), p.name


# ---------------------------------------------------------------------------------- CLI


@pytest.mark.parametrize("args, message", [
    (["table9"], "unknown experiment 'table9'"),
    (["--runs", "0"], "--runs must be >= 1"),
    (["--scheduler", "8786"], "bad scheduler address"),
    (["--workers", "0"], "--workers must be >= 1"),
])
def test_cli_bad_input_is_one_line_and_exit_1(tmp_path: Path, args: list[str],
                                              message: str) -> None:
    from mrslam.cli_reproduce import reproduce as command

    app = typer.Typer()
    app.command()(command)
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
    assert res.exit_code == 1
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]


# ------------------------------------------------------------------ Table I: map and pose


def test_the_pose_sent_belongs_to_the_map() -> None:
    from pydantic import ValidationError

    from mrslam.config import MapCombineConfig
    from mrslam.slam import FastSlam2, FilterNoise

    f = FastSlam2(3, FilterNoise(np.eye(2), np.eye(2), 1.0), np.random.default_rng(0))
    ps = f.particles
    ps.pose[:] = [[0.0, 0.0, 0.1], [10.0, 4.0, 0.3], [2.0, 2.0, -0.2]]
    ps.pose_cov[:] = np.eye(3)[None] * np.array([1.0, 2.0, 3.0])[:, None, None]
    w = np.array([0.2, 0.5, 0.3])
    ps.log_w[:] = np.log(w)

    def pose_of(method: str) -> tuple[np.ndarray, np.ndarray]:
        return f.handoff_pose(MapCombineConfig(method=method))  # type: ignore[arg-type]

    pose, cov = pose_of("max_weight")  # the maximum-weight particle's own pose
    np.testing.assert_allclose(pose, [10.0, 4.0, 0.3])
    np.testing.assert_allclose(cov, 2.0 * np.eye(3))
    mean, cov_w = pose_of("weighted")  # eq. 14-15 applied to the pose
    np.testing.assert_allclose(mean[:2], w @ ps.pose[:, :2])
    np.testing.assert_allclose(cov_w, np.eye(3) * float((w * w) @ [1.0, 2.0, 3.0]))
    mean_m, cov_m = pose_of("moment_matched")
    np.testing.assert_allclose(mean_m, mean)
    assert np.all(np.linalg.eigvalsh(cov_m - cov_w) > 0)  # the mixture adds the spread
    with pytest.raises(ValidationError, match=r"method"):
        pose_of("median")


def test_table1_inter_robot_rows_differ_by_the_pose(tiny_sweep: Path) -> None:
    _, records = load_runs(tiny_sweep)
    rows = {r["spec"]["map_method"]: r["result"]["rendezvous"][0] for r in records
            if r["spec"]["experiment"] == "map_combination"}
    assert rows["max_weight"]["pose_follower"] != rows["weighted"]["pose_follower"]
    ir = {m: rv["methods"]["inter_robot"]["T"] for m, rv in rows.items()}
    assert ir["max_weight"] != ir["weighted"]


# ---------------------------------------------------------- digests, merging, interrupts


def test_an_edited_run_file_is_recomputed_and_not_reported(tmp_path: Path) -> None:
    specs = plan_runs(["overlap"], runs=2, design=Design(overlaps=(2, 4)))
    with ThreadPoolExecutor(max_workers=2) as ex:
        run_sweep(specs, tmp_path, ex, task=_fake_task)
    victim = run_path(tmp_path, specs[2])
    rec = json.loads(victim.read_text())
    assert len(rec["digest"]) == 64
    rec["seed"] = 99  # one changed value, the file still valid JSON
    victim.write_text(json.dumps(rec))
    _, seen = load_runs(tmp_path)
    assert specs[2].run_id not in {r["run_id"] for r in seen} and len(seen) == len(specs) - 1
    _CALLS.clear()
    with ThreadPoolExecutor(max_workers=1) as ex:
        s = run_sweep(specs, tmp_path, ex, task=_fake_task, retry_failed=False)
    assert _CALLS == [specs[2].run_id] and s.reused == 3
    assert json.loads(victim.read_text())["seed"] == specs[2].seed


def test_a_partial_run_merges_into_the_fuller_report(tiny_sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "full"
    shutil.copytree(tiny_sweep, out)
    before = json.loads((out / "sweep.json").read_text())["runs"]
    with ThreadPoolExecutor(max_workers=1) as ex:
        res = reproduce(out, ["two_robots"], runs=2, design=TINY, executor=ex,
                        command="mrslam reproduce two_robots --runs 2")
    assert res.summary.reused == 1 and res.summary.computed == 1
    after = json.loads((out / "sweep.json").read_text())
    assert set(before) < set(after["runs"]) and "two_robots-s002" in after["runs"]
    assert after["commands"] == ["mrslam reproduce two_robots --runs 2"]
    md = (out / "report.md").read_text()
    for heading in ("Table I:", "Table II:", "## Fig. 2a", "Section VI.B", "two_robots.toml`, 2"):
        assert heading in md, heading


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_sweep_keeps_its_runs_and_leaves_no_orphan(
        tmp_path: Path, signum: int) -> None:
    """Bounded in time: the first run file must appear within 120 s, the command must stop
    within 30 s of the signal (it would otherwise run its 340 runs for minutes)."""
    import subprocess
    import sys
    import time

    from mrslam.experiments.reproduce_sweep import load_record

    out = tmp_path / "sig"
    p = subprocess.Popen([sys.executable, "-m", "mrslam.cli", "reproduce", "overlap",
                          "--runs", "20", "--workers", "2", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "runs").glob("*.json")) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert list((out / "runs").glob("*.json")), "no run finished within 120 s"
        workers = _children(p.pid)
        assert workers, "the pool has no worker processes"
        p.send_signal(signum)
        output = p.communicate(timeout=30)[0].decode()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, output
    assert "interrupted" in output and "resume" in output
    files = sorted((out / "runs").glob("*.json"))
    assert 0 < len(files) < 340
    assert all(load_record(f) is not None for f in files)  # finished runs kept, intact
    time.sleep(0.5)
    assert not [w for w in workers if _running(w)], "orphaned workers"


def test_readme_summary_comes_from_the_runs(tiny_sweep: Path, tmp_path: Path) -> None:
    from mrslam.cli_reproduce import reproduce as command
    from mrslam.experiments.report_summary import README_BEGIN, README_END, summary_markdown

    summary = (tiny_sweep / "summary.md").read_text()
    assert summary == summary_markdown(tiny_sweep)
    for part in ("**Table I**", "Fig. 2a", "Fig. 2b", "Fig. 2c", "beyond the paper",
                 "counted", "(docs/reproduction/fig2a_noise.png)"):
        assert part in summary, part
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n\n{README_BEGIN}\nold numbers\n{README_END}\n\nafter\n")
    out = tmp_path / "copy"
    shutil.copytree(tiny_sweep, out)
    (out / "report.md").unlink()
    app = typer.Typer()
    app.command()(command)
    res = CliRunner().invoke(app, ["--report-only", "--out", str(out), "--readme", str(readme)])
    assert res.exit_code == 0, res.output
    assert (out / "report.md").read_text() == (tiny_sweep / "report.md").read_text()
    text = readme.read_text()
    assert "old numbers" not in text and text.startswith("# x\n\nbefore\n")
    assert text.endswith("\n\nafter\n") and summary_markdown(out, "copy") in text
    bad = CliRunner().invoke(app, ["--report-only", "--out", str(tmp_path / "none")])
    assert bad.exit_code == 1 and "no runs/ folder" in bad.output


@pytest.mark.parametrize("config", ["two_robots", "four_robots", "reproduce/two_robot_overlap"])
def test_reproduction_runs_fastslam_whatever_the_files_default(config: str) -> None:
    # the mission files set the smoother for `make run`; the paper's reproduction is FastSLAM 2.0
    from mrslam.experiments.reproduce_run import spec_scenario

    path = str(Path(__file__).resolve().parents[2] / "configs" / f"{config}.toml")
    overlap = 22 if config.startswith("reproduce") else None
    scn, _, _ = spec_scenario(RunSpec("missions", 1, path, overlap=overlap))
    assert scn.config.filter.estimator == "fastslam"
