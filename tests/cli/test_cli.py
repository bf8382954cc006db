"""The command line as a user calls it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mrslam.cli import app

runner = CliRunner()



def test_simulate_writes_the_result_folder(data_dir, tmp_path, small_scenario):
    scn = small_scenario(two_robots=True)
    out = tmp_path / "out"
    res = runner.invoke(app, ["simulate", str(scn), "--out", str(out)])
    assert res.exit_code == 0, res.output
    for name in ("config.json", "run.json", "metrics.json", "ground_truth.json", "robot_1.png",
                 "robot_2.png", "robot_1/trajectory_true.csv", "robot_1/trajectory_est.csv",
                 "robot_1/map.json", "robot_2/map.npz"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    for rid in ("1", "2"):
        r = m["robots"][rid]
        for key in ("pose_rmse_m", "landmark_rmse_m", "nees_mean", "control_steps",
                    "observation_steps", "wall_s"):
            assert key in r
        assert r["control_steps"] > 0 and r["landmark_rmse_m"] < 5.0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["filter"]["particles"] == 20 and cfg["vehicle"]["speed_mps"] == 3.0
    from mrslam.io.results import read_map

    mp = read_map(out / "robot_2" / "map.npz")
    assert mp == read_map(out / "robot_2" / "map.json")  # the two files agree
    assert mp.robot_id == 2 and len(mp) > 0


def _untimed(d):
    """``d`` without the keys that time the process (wall, CPU, speed-up, real-time factor)."""
    if isinstance(d, dict):
        return {k: _untimed(v) for k, v in d.items()
                if not any(w in k for w in ("wall", "cpu", "speedup", "realtime"))}
    return [_untimed(v) for v in d] if isinstance(d, list) else d


def test_no_figures_writes_the_same_results_without_pngs(tmp_path, small_scenario):
    """``--no-figures``: the same metrics and maps, no PNG, for simulate and run."""
    scn = small_scenario(two_robots=True)
    for cmd in ("simulate", "run"):
        with_figs, without = tmp_path / f"{cmd}_a", tmp_path / f"{cmd}_b"
        assert runner.invoke(app, [cmd, str(scn), "--out", str(with_figs)]).exit_code == 0
        res = runner.invoke(app, [cmd, str(scn), "--out", str(without), "--no-figures"])
        assert res.exit_code == 0, res.output
        assert any(with_figs.glob("*.png")) and not any(without.rglob("*.png"))
        a, b = (_untimed(json.loads((d / "metrics.json").read_text()))
                for d in (with_figs, without))
        assert a == b  # the process's own times differ; everything measured is the same
        assert ".png" not in res.output.splitlines()[-1]


def test_bad_scenario_is_one_line_and_exit_1(tmp_path, small_scenario):
    scn = small_scenario(particles=-4, two_robots=True)
    res = subprocess.run([sys.executable, "-m", "mrslam.cli", "simulate", str(scn), "--out",
                          str(tmp_path / "o")], capture_output=True, text=True)
    assert res.returncode == 1
    err = res.stderr.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert str(scn) in err and "filter.particles" in err


def test_missing_file_and_unknown_option(tmp_path):
    res = runner.invoke(app, ["simulate", str(tmp_path / "nope.toml")])
    assert res.exit_code == 1
    assert "cannot read scenario file" in res.output
    res = runner.invoke(app, ["simulate", "x.toml", "--association", "psychic"])
    assert res.exit_code == 1


def test_help_lists_commands():
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    assert "simulate" in res.output and "experiment" in res.output


def test_package_is_importable_without_cli_or_plotting():
    code = ("import sys, mrslam.slam, mrslam.sim.scenario, mrslam.maps; "
            "assert 'matplotlib' not in sys.modules and 'typer' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_configs_are_valid(configs_dir: Path, data_dir):
    from mrslam.io.scenario import is_mission_file, load_mission_file, load_scenario

    kinds = []
    for p in sorted(configs_dir.glob("*.toml")):
        if is_mission_file(p):
            cfg, folder = load_mission_file(p)  # its source folder is found too
            assert folder.is_dir()
            kinds.append(cfg.source.kind)
        else:
            load_scenario(p)
            kinds.append("sim")
    assert "sim" in kinds and "mrclam" in kinds


def test_run_writes_the_mission_folder(configs_dir, tmp_path):
    out = tmp_path / "mission"
    gif = tmp_path / "mission.gif"
    res = runner.invoke(app, ["run", str(configs_dir / "two_robots.toml"), "--out", str(out),
                              "--particles", "30", "--animate", str(gif)])
    assert res.exit_code == 0, res.output
    last = res.output.strip().splitlines()[-1]
    assert last.startswith("results in") and str(gif) in last  # the GIF is listed too
    assert f"writing {gif}" in res.output  # and its writing announced
    assert "rendezvous 1" in res.output and "inter-robot observations" in res.output
    assert "rendezvous 2" in res.output and "data association" in res.output
    for name in ("rendezvous.json", "global_map.json", "global_map.npz", "metrics.json",
                 "global_map.png", "global_map_rendezvous_1.png", "global_map_rendezvous_2.png",
                 "config.json", "robot_2/map.json"):
        assert (out / name).is_file(), name
    rv = json.loads((out / "rendezvous.json").read_text())
    assert [r["method"] for r in rv] == ["inter_robot", "data_association"]
    for r in rv:
        assert len(r["T_leader_follower"]) == 3 and len(r["cov_T"]) == 3
        assert max(r["error_abs"][:2]) < 3.0
    gm = json.loads((out / "global_map.json").read_text())
    assert len(gm["sources"]) == len(gm["ids"]) == len(gm["kinds"])
    assert {k for src in gm["sources"] for k in src} == {"1", "2"}
    m = json.loads((out / "metrics.json").read_text())
    assert m["global_map"]["landmark_rmse_m"] < 6.0
    assert gif.stat().st_size > 10_000


def test_run_rejects_a_leader_that_is_not_a_robot(configs_dir, tmp_path):
    src = (configs_dir / "two_robots.toml").read_text().replace("leader_id = 1", "leader_id = 7")
    p = tmp_path / "bad.toml"
    p.write_text(src)
    res = runner.invoke(app, ["run", str(p), "--out", str(tmp_path / "o")])
    assert res.exit_code == 1
    assert "team.leader_id" in res.output or "leader_id 7" in res.output


def test_plan_and_planning_experiment(configs_dir, tmp_path):
    out = tmp_path / "mission"
    res = runner.invoke(app, ["run", str(configs_dir / "two_robots.toml"), "--out", str(out),
                              "--particles", "30"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["plan", str(out), "--goal", "40", "-45"])
    assert res.exit_code == 0, res.output
    assert "closed loop" in res.output and "beyond the sensor's" not in res.output
    assert "paper: length" in res.output and "tangent: length" in res.output
    plan = json.loads((out / "plan.json").read_text())
    assert plan["mode"] == "closed_loop"
    for name in ("paper", "tangent", "safe"):
        p = plan["planners"][name]
        assert p["reached"] and p["length_m"] > 200.0
        assert p["true_collisions"] >= 0 and "true_min_clearance_m" in p
    # the safe planner, closed loop, hits nothing in the true world
    assert plan["planners"]["safe"]["true_collisions"] == 0
    assert plan["planners"]["safe"]["true_min_clearance_m"] > 0.0
    assert (out / "plan.png").is_file()
    # the same request replaces plan.json; another one keeps it unless --force
    res = runner.invoke(app, ["plan", str(out), "--goal", "40", "-45"])
    assert res.exit_code == 0, res.output
    other = ["plan", str(out), "--goal", "40", "-45", "--planner", "safe", "--mode", "open_loop"]
    res = runner.invoke(app, other)
    assert res.exit_code == 1 and "--force" in res.output and "--out" in res.output, res.output
    assert json.loads((out / "plan.json").read_text())["mode"] == "closed_loop"
    res = runner.invoke(app, [*other, "--force"])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "plan.json").read_text())["mode"] == "open_loop"
    # a goal on a landmark is refused with the reason and exit code 2, not a path
    gm = json.loads((out / "global_map.json").read_text())
    x, y = gm["means_m"][0]
    for planner in ("tangent", "safe"):
        res = runner.invoke(app, ["plan", str(out), "--goal", str(x), str(y), "--planner",
                                  planner, "--force"])
        assert res.exit_code == 2, res.output
        assert "no path" in res.output and "inside the" in res.output
    # bad flags: one line naming the flag, exit code 1
    for args, flag in ((["--goal", "nan", "0"], "--goal"), (["--goal", "1e9", "0"], "--goal"),
                       (["--goal", "0", "0", "--k-sigma", "-1"], "--k-sigma"),
                       (["--goal", "0", "0", "--k-sigma", "inf"], "--k-sigma"),
                       (["--goal", "0", "0", "--collision-probability", "0.9"],
                        "--collision-probability"),
                       (["--goal", "0", "0", "--mode", "sideways"], "--mode"),
                       (["--goal", "0", "0", "--planner", "rrt"], "--planner")):
        res = runner.invoke(app, ["plan", str(out), *args])
        assert res.exit_code == 1, (args, res.output)
        assert flag in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["plan", str(tmp_path / "nothing"), "--goal", "0", "0"])
    assert res.exit_code == 1 and "global_map.json" in res.output
    # a goal far outside the mapped area is refused unless --allow-unmapped
    far = ["--goal", str(max(m[0] for m in gm["means_m"]) + 80.0), "-20"]
    res = runner.invoke(app, ["plan", str(out), *far, "--planner", "tangent"])
    assert res.exit_code == 1 and "--allow-unmapped" in res.output, res.output
    res = runner.invoke(app, ["plan", str(out), *far, "--planner", "tangent",
                              "--allow-unmapped", "--out", str(tmp_path / "far")])
    assert res.exit_code in (0, 3), res.output
    far_plan = json.loads((tmp_path / "far" / "plan.json").read_text())["planners"]["tangent"]
    assert res.exit_code == (0 if far_plan["reached"] else 3)
    # ... and said to lie beyond the map's reach, as the planning experiment splits its goals
    assert "beyond the sensor's" in res.output and "on its odometry" in res.output
    res = runner.invoke(app, ["experiment", "planning", str(out), "--pairs", "3", "--out",
                              str(tmp_path / "pl"), "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "3/3 pairs (100%)" in res.output  # the per-pair progress reached its end
    doc = json.loads((tmp_path / "pl" / "planning.json").read_text())
    assert doc["mode"] == "closed_loop"
    assert "true start to the true goal" in doc["reachability"]
    assert set(doc["summary"]) == {"paper", "tangent", "safe"}
    assert doc["sampler"] == "free" and set(doc["summary_crowded"]) == set(doc["summary"])
    # success is the world's judgement: the true final position within 1.5 m of the true goal
    for name in ("paper", "tangent", "safe"):
        reach = [r for r in doc["pairs"] if r["true_shortest_m"] is not None]
        for r in doc["pairs"]:
            o = r[name]
            if "length_m" in o:
                assert o["arrived"] == (o["true_goal_error_m"] <= 1.5)
        ok = [r for r in reach if r[name]["arrived"] and r[name]["true_collisions"] == 0]
        assert doc["summary"][name]["success_rate"] == pytest.approx(
            len(ok) / max(len(reach), 1))
    for row in doc["summary"].values():
        assert {"pairs", "success_rate", "collision_rate", "no_path_rate", "median_length_ratio",
                "min_true_clearance_m", "median_planning_time_s"} <= set(row)
        assert all(" " not in k for k in row)
        assert all(v is None or isinstance(v, (int, float)) for v in row.values())
        assert row["pairs"] == 3
    assert (tmp_path / "pl" / "planning.png").is_file()
    # the free sampler draws from the true free space (in crowded areas too), the clear one
    # only where the map's discs leave 2 m
    from mrslam.experiments.planning import T_truth_map, crowded, free_pairs, random_pairs
    from mrslam.geometry import compose
    from mrslam.io.folders import read_mission_folder

    folder = read_mission_folder(out)
    T = T_truth_map(folder)
    n_crowded = {}
    for name, draw in (("free", free_pairs), ("clear", random_pairs)):
        pts = []
        for st, g in draw(folder, 60, np.random.default_rng(0)):
            ts, tg = compose(T, st)[:2], compose(T, np.array([g[0], g[1], 0.0]))[:2]
            for q in (ts, tg):
                gap = np.hypot(*(folder.true_xy - q).T) - folder.true_widths / 2 - 0.5
                assert gap.min() > 0.0
            assert np.hypot(*(ts - tg)) >= 30.0 - 1e-6
            pts.append(crowded(np.stack([ts, tg]), folder.true_xy))
        n_crowded[name] = sum(pts)
    assert n_crowded["free"] > n_crowded["clear"]
    # a goal beyond the map: farther than the sensor's range from every mapped landmark
    from mrslam.experiments.planning import goal_map_distance_m, goal_unmapped, mapped_margin_m

    means = folder.global_map.map.means
    inside = (float(means[0, 0]), float(means[0, 1]) + 1.0)
    beyond = (float(means[:, 0].max()) + mapped_margin_m(folder) + 5.0, float(means[0, 1]))
    assert not goal_unmapped(folder, inside) and goal_map_distance_m(folder, inside) <= 1.0
    assert goal_unmapped(folder, beyond)
    for r in doc["pairs"]:
        assert r["goal_unmapped"] == (r["goal_map_distance_m"] > mapped_margin_m(folder))
    n_unmapped = sum(r["goal_unmapped"] for r in doc["pairs"])
    for name in ("paper", "tangent", "safe"):
        assert doc["summary_unmapped_goal"][name]["pairs"] == n_unmapped
        assert doc["summary_mapped_goal"][name]["pairs"] == 3 - n_unmapped
    # --planner runs a subset; an unknown one is refused by name
    res = runner.invoke(app, ["experiment", "planning", str(out), "--pairs", "2", "--out",
                              str(tmp_path / "pl2"), "--workers", "1", "--planner", "safe"])
    assert res.exit_code == 0, res.output
    doc2 = json.loads((tmp_path / "pl2" / "planning.json").read_text())
    assert doc2["planners"] == ["safe"] and set(doc2["summary"]) == {"safe"}
    assert all("paper" not in r and "safe" in r for r in doc2["pairs"])
    res = runner.invoke(app, ["experiment", "planning", str(out), "--pairs", "2", "--out",
                              str(tmp_path / "pl3"), "--planner", "safe,astar"])
    assert res.exit_code == 1 and "--planner" in res.output and "astar" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "pl3").exists()


def test_rerun_recording_or_a_clear_missing_extra(configs_dir, tmp_path):
    import importlib.util

    rrd = tmp_path / "m.rrd"
    res = runner.invoke(app, ["run", str(configs_dir / "two_robots.toml"), "--out",
                              str(tmp_path / "o"), "--particles", "10", "--rerun", str(rrd)])
    if importlib.util.find_spec("rerun") is None:
        assert res.exit_code == 1
        assert "rerun-sdk" in res.output and "viz" in res.output
    else:
        assert res.exit_code == 0, res.output
        assert rrd.stat().st_size > 10_000


def test_simulate_with_the_smoother_reports_both_frames(data_dir, tmp_path, small_scenario):
    import pytest

    pytest.importorskip("gtsam")
    scn = small_scenario(two_robots=True)
    out = tmp_path / "out"
    res = runner.invoke(app, ["simulate", str(scn), "--out", str(out), "--estimator", "smoother"])
    assert res.exit_code == 0, res.output
    assert "ATE aligned" in res.output and "landmark NEES" in res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["estimator"] == "smoother"
    for r in m["robots"].values():
        # the SE(2) fit can only lower the RMS error
        assert r["landmark_rmse_aligned_m"] <= r["landmark_rmse_m"] + 1e-12
        assert r["ate_rmse_m"] <= r["pose_rmse_m"] + 1e-12
        assert 0.0 < r["landmark_nees_mean"] < 50.0
    bad = runner.invoke(app, ["simulate", str(scn), "--out", str(out), "--estimator", "ekf"])
    assert bad.exit_code == 1 and "estimator" in bad.output


def test_experiment_tracking_writes_the_deviation_and_refuses_real_data(tmp_path: Path,
                                                                        configs_dir) -> None:
    out = tmp_path / "tracking"
    res = runner.invoke(app, ["experiment", "tracking", str(configs_dir / "two_robots.toml"),
                              "--pairs", "3", "--workers", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    got = json.loads((out / "tracking.json").read_text())
    assert got["summary"]["driven"] >= 2
    assert 0.0 < got["summary"]["max_tracking_deviation_m"] <= 0.3
    assert len(got["rows"]) == got["summary"]["pairs"]
    res = runner.invoke(app, ["experiment", "tracking", str(configs_dir / "mrclam6.toml"),
                              "--out", str(out)])
    assert res.exit_code == 1
    assert "real-data mission file (source 'mrclam')" in res.output
    assert "Traceback" not in res.output
