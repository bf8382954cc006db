"""Regenerate the README's figures and numbers from the current code (``make docs``).

Every number the README quotes from a run sits between markers::

    <!-- docs:begin NAME -->
    ...generated text...
    <!-- docs:end NAME -->

This script runs the commands the README describes (through the CLI, as a user would), copies
their figures to ``docs/figures/`` and replaces the text between each pair of markers; the
``stamp`` block says on which machine and commit. It also writes ``docs/config.md``, the
configuration reference generated from the config models. Text outside the markers is never
touched, so other sections of the README can be edited freely.

    python docs/make_docs.py                    # everything (a few minutes on 2 cores)
    python docs/make_docs.py --only config      # just some sections: stamp, two_robots,
                                                # four_robots, webmap, mrclam, victoria_park,
                                                # config
    python docs/make_docs.py --check            # only check the markers are well-formed
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
README = REPO / "README.md"
FIGURES = HERE / "figures"

BLOCK = re.compile(r"<!-- docs:begin (?P<name>[a-z0-9_]+) -->\n(?P<body>.*?)"
                   r"<!-- docs:end (?P=name) -->", re.S)
MARKER = re.compile(r"<!-- docs:(begin|end) ([a-z0-9_]+) -->")


class DocsError(Exception):
    """A README whose markers do not pair up, or a command that failed."""


def check_markers(text: str) -> list[str]:
    """Names of the generated blocks, in order; raises :class:`DocsError` if the markers of
    any block are missing, unpaired, nested or repeated."""
    names: list[str] = []
    open_name: str | None = None
    for m in MARKER.finditer(text):
        kind, name = m.group(1), m.group(2)
        if kind == "begin":
            if open_name is not None:
                raise DocsError(f"docs:begin {name} inside the open block {open_name}")
            if name in names:
                raise DocsError(f"block {name} appears twice")
            open_name = name
        else:
            if open_name != name:
                raise DocsError(f"docs:end {name} without its docs:begin"
                                + (f" (open block: {open_name})" if open_name else ""))
            names.append(name)
            open_name = None
    if open_name is not None:
        raise DocsError(f"docs:begin {open_name} is never closed")
    return names


def replace_blocks(text: str, blocks: dict[str, str]) -> str:
    """``text`` with the body of every block named in ``blocks`` replaced."""
    present = set(check_markers(text))
    missing = sorted(set(blocks) - present)
    if missing:
        raise DocsError(f"README.md has no markers for {missing}")

    def sub(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in blocks:
            return m.group(0)
        body = blocks[name].rstrip("\n") + "\n"
        return f"<!-- docs:begin {name} -->\n{body}<!-- docs:end {name} -->"

    return BLOCK.sub(sub, text)


# ------------------------------------------------------------------------------ running things
def mrslam(*args: str, cwd: Path = REPO) -> str:
    """Run ``mrslam ARGS`` in a fresh interpreter; its stdout (raises on a non-zero exit)."""
    env = {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "100"}
    cmd = [sys.executable, "-m", "mrslam.cli", *args]
    print("  $ mrslam " + " ".join(args), flush=True)
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise DocsError(f"mrslam {' '.join(args)} exited {proc.returncode}:\n{proc.stderr}")
    return proc.stdout


def data_dir() -> Path:
    env = os.environ.get("MRSLAM_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


def copy_figure(src: Path, name: str) -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, FIGURES / name)


def printed(stdout: str) -> str:
    """The printed report without the trailing ``results in ...`` line, as a code block."""
    lines = [ln for ln in stdout.rstrip("\n").splitlines() if not ln.startswith("results in")]
    return "```\n" + "\n".join(lines) + "\n```"


def git_commit() -> str:
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, check=True,
                             capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                "src", "configs"], cwd=REPO, capture_output=True,
                               text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + (" (with uncommitted changes in src/ or configs/)" if dirty else "")


# ------------------------------------------------------------------------------ the sections
def section_stamp(work: Path) -> dict[str, str]:
    sys.path.insert(0, str(REPO / "benchmarks"))
    from run_all import machine  # the same machine line as BENCHMARKS.md

    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    return {"stamp": (f"The figures and the numbers between `docs:` markers in this README come "
                      f"from `make docs` (`docs/make_docs.py`), run at commit {git_commit()} on "
                      f"{when}; machine: {machine()}.")}


def section_two_robots(work: Path) -> dict[str, str]:
    out = work / "two_robots"
    stdout = mrslam("run", "configs/two_robots.toml", "--out", str(out))
    copy_figure(out / "global_map_rendezvous_1.png", "two_robots_rendezvous_1.png")
    copy_figure(out / "global_map_rendezvous_2.png", "two_robots_rendezvous_2.png")
    copy_figure(out / "global_map.png", "two_robots_global_map.png")
    plan = mrslam("plan", str(out), "--goal", "40", "-45", "--planner", "all")
    copy_figure(out / "plan.png", "two_robots_plan.png")
    return {"two_robots_run": printed(stdout), "two_robots_plan": printed(plan)}


def section_four_robots(work: Path) -> dict[str, str]:
    out = work / "four_robots"
    stdout = mrslam("run", "configs/four_robots.toml", "--out", str(out))
    copy_figure(out / "global_map.png", "four_robots_global_map.png")
    rvs = json.loads((out / "rendezvous.json").read_text())
    text = "; ".join(f"robot {rv['follower_id']} at {rv['time_s']:.0f} s: overlap {rv['overlap']}, "
                     f"{rv['method'].replace('_', ' ')}" for rv in rvs)
    gm = [ln for ln in stdout.splitlines() if ln.startswith("global map:")]
    return {"four_robots_run": f"Rendezvous: {text}." + (f" The {gm[0]}." if gm else "")}


def section_webmap(work: Path) -> dict[str, str]:
    out = work / "webmap"
    mrslam("simulate", "configs/webmap.toml", "--out", str(out))
    copy_figure(out / "robot_1.png", "webmap_robot_1.png")
    m = json.loads((out / "metrics.json").read_text())["robots"]["1"]
    return {"webmap": (
        f"The whole run ({m['control_steps']:,} control steps, {m['observation_steps']:,} "
        f"scans) took {m['wall_s']:.1f} s (pose RMSE {m['pose_rmse_m']:.2f} m, landmark RMSE "
        f"{m['landmark_rmse_m']:.2f} m, seed 1).")}


def _range(values: list[float], fmt: str = ".2f") -> str:
    lo, hi = min(values), max(values)
    return f"{lo:{fmt}}" if f"{lo:{fmt}}" == f"{hi:{fmt}}" else f"{lo:{fmt}}-{hi:{fmt}}"


def section_mrclam(work: Path) -> dict[str, str]:
    ds_path = data_dir() / "mrclam" / "MRCLAM_Dataset6"
    if not ds_path.is_dir():
        raise DocsError(f"{ds_path}: not found (set MRSLAM_DATA)")
    out = work / "mrclam6"
    mrslam("mrclam", str(ds_path), "--out", str(out), "--estimator", "fastslam")
    m = json.loads((out / "metrics.json").read_text())
    robots = m["robots"]
    with_truth = {r: v for r, v in robots.items() if "ate_rmse_m" in v}
    maps = [v["map"]["landmark_rmse_aligned_m"] for v in robots.values()
            if v["map"].get("landmark_rmse_aligned_m") is not None]
    merged = sorted(int(r) for r in m.get("transforms", {}))
    never = [int(r) for r in robots if int(r) != m["leader_id"] and int(r) not in merged]
    gm = m["global_map"]
    nan = float("nan")
    text = (f"FastSLAM 2.0 (`--estimator fastslam`), dataset 6, {len(robots)} robots, 100 "
            f"particles, seed 0: ATE "
            f"{_range([v['ate_rmse_m'] for v in with_truth.values()])} m against "
            f"{_range([v['odometry_ate_rmse_m'] for v in with_truth.values()], '.1f')} m for raw "
            f"odometry, robot map RMSE {_range(maps)} m after alignment; global map "
            f"({gm.get('landmarks', 0)} landmarks, {gm.get('duplicates', 0)} duplicates, robots "
            f"{', '.join(str(r) for r in gm.get('robots_merged', []))} merged over "
            f"{m['encounters']} encounters and the periodic map messages): "
            f"{gm.get('landmark_rmse_aligned_m', nan):.3f} m RMSE after an SE(2) fit to the "
            f"surveyed landmarks, mean NEES {gm.get('landmark_nees_aligned_mean', nan):.1f} "
            f"(target 6), {gm.get('landmark_rmse_m', nan):.2f} m in robot {m['leader_id']}'s "
            f"frame. ")
    if never:
        names = " and ".join(str(r) for r in never)
        text += (f"Robot{'s' if len(never) > 1 else ''} {names} never "
                 f"merge{'s' if len(never) == 1 else ''} (no accepted transform). ")
    text += (f"{m['recorded_s']:.0f} s of data took {m['wall_s']:.1f} s "
             f"({m['speedup']:.0f}x real time).")
    for number in (6, 1):
        path = ds_path.parent / f"MRCLAM_Dataset{number}"
        if not path.is_dir():
            raise DocsError(f"{path}: not found (set MRSLAM_DATA)")
        sm_out = work / f"mrclam{number}_smoother"
        mrslam("mrclam", str(path), "--out", str(sm_out))
        sm = json.loads((sm_out / "metrics.json").read_text())
        sg = sm["global_map"]
        lead = ("The default, the smoother with the joint global map (GTSAM, Cauchy loss, "
                "landmark noise inflated for its correlation in time), dataset 6" if number == 6
                else "Dataset 1 (no robot ground truth), the default")
        in_frame = ("" if sg.get("landmark_nees_mean") is None else
                    f" ({sg['landmark_nees_mean']:.2f} in robot 1's frame)")
        text += (f" {lead}: global map "
                 f"{sg.get('landmark_rmse_aligned_m', nan):.3f} m RMSE after the fit, mean NEES "
                 f"{sg.get('landmark_nees_aligned_mean', nan):.2f}{in_frame}, "
                 f"{sg.get('duplicates', 0)} "
                 f"duplicates, robots {', '.join(str(r) for r in sg.get('robots_merged', []))} "
                 f"merged; {sm['wall_s']:.1f} s ({sm['speedup']:.0f}x real time).")

    from mrslam.config import RealDataConfig
    from mrslam.experiments.mrclam import estimate_noise
    from mrslam.io.mrclam import load_mrclam

    n = estimate_noise(load_mrclam(ds_path))
    c = RealDataConfig(estimator="fastslam")
    s_r, s_b = RealDataConfig(estimator="smoother").landmark_sigmas
    f_r, f_b = c.landmark_sigmas
    noise = (f"Dataset 6: sigma_v {n.sigma_v_mps:.3f} m/s and sigma_w {n.sigma_w_radps:.2f} "
             f"rad/s per sample (both grow with the window: the errors are correlated), landmark "
             f"range {n.sigma_range_m:.2f} m and bearing {n.sigma_bearing_rad:.3f} rad "
             f"({100 * n.landmark_outlier_fraction:.1f} % beyond 5 sigma), robot-to-robot "
             f"{n.robot_sigma_range_m:.3f} m and {n.robot_sigma_bearing_rad:.3f} rad. Both "
             f"estimators use a landmark at most every {c.landmark_interval_s:g} s, odometry "
             f"{c.sigma_v_mps:.2f} m/s and {c.sigma_w_radps:.2f} rad/s (inflated: the errors "
             f"are correlated in time) and robot-to-robot {c.robot_sigma_range_m:.2f} m and "
             f"{c.robot_sigma_bearing_rad:.2f} rad; landmarks: the smoother {s_r:.2f} m and "
             f"{s_b:.2f} rad, FastSLAM {f_r:.2f} m and {f_b:.2f} rad (both inflated: a "
             "landmark's errors are correlated over the minutes a robot sees it).")
    return {"mrclam": text, "mrclam_noise": noise}


def section_victoria_park(work: Path) -> dict[str, str]:
    """The whole Victoria Park drive cut into four robots (``robots = [1, 2, 3, 4]`` in a copy of
    ``configs/victoria_park.toml``; its data path falls back to MRSLAM_DATA)."""
    if not (data_dir() / "victoria_park").is_dir():
        raise DocsError(f"{data_dir() / 'victoria_park'}: not found (set MRSLAM_DATA)")
    work.mkdir(parents=True, exist_ok=True)
    cfg = work / "victoria_park_4.toml"
    text = (REPO / "configs" / "victoria_park.toml").read_text()
    if "\nrobots = [1]\n" not in text:
        raise DocsError("configs/victoria_park.toml: no `robots = [1]` line to cut the drive")
    cfg.write_text(text.replace("\nrobots = [1]\n", "\nrobots = [1, 2, 3, 4]\n"))
    out = work / "victoria_park_4"
    stdout = mrslam("run", str(cfg), "--out", str(out))
    copy_figure(out / "gps.png", "victoria_park_4_gps.png")
    return {"victoria_park_run": printed(stdout)}


def section_config(work: Path) -> dict[str, str]:
    from mrslam.config_reference import config_reference

    (HERE / "config.md").write_text(config_reference())
    print("  wrote docs/config.md", flush=True)
    return {}


SECTIONS: dict[str, Callable[[Path], dict[str, str]]] = {
    "config": section_config,
    "webmap": section_webmap,
    "two_robots": section_two_robots,
    "four_robots": section_four_robots,
    "mrclam": section_mrclam,
    "victoria_park": section_victoria_park,
    "stamp": section_stamp,
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="", help="comma-separated sections: " + ", ".join(SECTIONS))
    ap.add_argument("--work", type=Path, default=REPO / "results" / "docs",
                    help="where the runs write their result folders")
    ap.add_argument("--check", action="store_true", help="only check the README's markers")
    args = ap.parse_args(argv)
    text = README.read_text()
    names = check_markers(text)
    if args.check:
        print(f"README.md: {len(names)} generated blocks: {', '.join(names)}")
        return 0
    wanted = [s.strip() for s in args.only.split(",") if s.strip()] or list(SECTIONS)
    unknown = [s for s in wanted if s not in SECTIONS]
    if unknown:
        ap.error(f"unknown section(s) {unknown}; choose from {', '.join(SECTIONS)}")
    if "stamp" not in wanted:
        wanted.append("stamp")
    blocks: dict[str, str] = {}
    t0 = time.perf_counter()
    for name in wanted:
        print(f"[docs] {name}", flush=True)
        blocks.update(SECTIONS[name](args.work))
    README.write_text(replace_blocks(README.read_text(), blocks))
    print(f"[docs] README.md: {len(blocks)} blocks regenerated in "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except DocsError as exc:
        print(f"make docs: error: {exc}", file=sys.stderr)
        sys.exit(1)
