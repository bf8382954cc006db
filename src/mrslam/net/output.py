"""The leader process's result folder (same layout as ``mrslam run``)."""

from __future__ import annotations

from pathlib import Path

from mrslam.io.folders import write_config, write_global_map, write_ground_truth, write_trajectories
from mrslam.io.results import save_figure, write_json, write_map
from mrslam.net.nodes import LeaderNode


def write_leader_results(out: Path, node: LeaderNode, command: str) -> None:
    res = node.result
    write_config(out, node.scenario.config.model_dump(mode="json"), command)
    write_ground_truth(out, node.sim)
    log = node.sim.robots[node.leader]
    write_trajectories(out / f"robot_{node.leader}", log.dt_s, log.true_pose_local,
                       node.runner.est_pose)
    write_map(out / f"robot_{node.leader}" / "map", res.robot_map(node.leader))
    write_json(out / "rendezvous.json", node.records())
    assert res.global_map is not None
    write_global_map(out / "global_map", res.global_map)
    write_json(out / "metrics.json", {
        "scenario": node.scenario.config.name, "leader_id": node.leader,
        "global_map": res.global_map_error(),
        "transforms": {str(r): T.tolist() for r, T in res.transforms.items()},
        "messages": {"accepted": node.accepted, "rejected": dict(node.rejected)},
        "missing_rendezvous": [list(k) for k in node.missing],
    })
    from mrslam.viz.figures import global_map_figure
    from mrslam.viz.style import close

    fig = global_map_figure(res.global_map, node.sim.landmarks_in_frame(node.leader),
                            {node.leader: node.runner.est_pose},
                            title=f"{node.scenario.config.name}: global map (networked leader)",
                            robots=sorted(node.sim.robots))
    save_figure(fig, out / "global_map.png")
    close(fig)
