"""The leader process's result folder (same layout as ``mrslam run``)."""

from __future__ import annotations

from pathlib import Path

from mrslam.io.folders import (
    write_config,
    write_global_map,
    write_ground_truth,
    write_run,
    write_trajectories,
)
from mrslam.io.results import save_figure, write_json, write_map
from mrslam.net.nodes import LeaderNode
from mrslam.team.event_mission import StreamShare
from mrslam.team.share import SimShare


def _network(node: LeaderNode) -> dict[str, object]:
    return {"messages": {"accepted": node.accepted, "rejected": dict(node.rejected)},
            "missing_rendezvous": [list(k) for k in node.missing]}


def write_leader_results(out: Path, node: LeaderNode, command: str, wall_s: float = 0.0) -> None:
    """The leader's folder, with the messages (accepted, rejected by reason, missing) in
    ``network.json``: a simulated mission's as ``mrslam run`` writes it for the leader's robot
    (the messages in ``metrics.json`` too); a real-data mission's by the one mission writer
    (:func:`mrslam.io.folders.write_run`: the leader's robot and the global map) and its
    figures."""
    share = node.share
    if isinstance(share, StreamShare):
        run = share.run(wall_s)
        write_run(out, run, command)
        write_json(out / "rendezvous.json", node.records())
        write_json(out / "network.json", _network(node))
        from mrslam.viz.run_figures import run_figures

        run_figures(out, run)
        return
    assert isinstance(share, SimShare)
    res, sim, cfg = share.result, share.sim, share.scenario.config
    runner = res.runners[node.leader]
    write_config(out, cfg.model_dump(mode="json"), command)
    write_ground_truth(out, sim)
    log = sim.robots[node.leader]
    write_trajectories(out / f"robot_{node.leader}", log.dt_s, log.true_pose_local,
                       runner.est_pose)
    write_map(out / f"robot_{node.leader}" / "map", res.robot_map(node.leader))
    write_json(out / "rendezvous.json", node.records())
    assert res.global_map is not None
    write_global_map(out / "global_map", res.global_map)
    write_json(out / "metrics.json", {
        "scenario": cfg.name, "leader_id": node.leader,
        "global_map": res.global_map_error(),
        "transforms": {str(r): T.tolist() for r, T in res.transforms.items()},
        **_network(node),
    })
    write_json(out / "network.json", _network(node))
    from mrslam.viz.figures import global_map_figure
    from mrslam.viz.style import close

    fig = global_map_figure(res.global_map, sim.landmarks_in_frame(node.leader),
                            {node.leader: runner.est_pose},
                            title=f"{cfg.name}: global map (networked leader)",
                            robots=sorted(sim.robots))
    save_figure(fig, out / "global_map.png")
    close(fig)
