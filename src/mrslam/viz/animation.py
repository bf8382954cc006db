"""An animated GIF of a mission: the robots' true and estimated paths and the growing global map."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam.viz.style import COLORS, robot_color, style


@dataclass
class MissionAnimation:
    """Records snapshots during :func:`mrslam.team.run_mission` and writes a GIF at the end.

    Everything is drawn in the leader's frame; followers appear once their first rendezvous
    has given a transform (before that only their true paths are shown).
    """

    path: Path
    every_s: float = 1.0
    fps: int = 10
    frames: list[dict[str, Any]] = field(default_factory=list)

    def observe(self, result: Any, step: int) -> None:
        dt = result.scenario.config.sim.dt_control_s
        every = max(1, round(self.every_s / dt))
        if step % every:
            return
        est = {}
        for rid, runner in result.runners.items():
            k = min(runner.step_index, step)
            if rid == result.leader_id:
                est[rid] = runner.est_pose[k].copy()
            elif rid in result.transforms:
                from mrslam.geometry import compose

                est[rid] = compose(result.transforms[rid], runner.est_pose[k])
        gm = result.rendezvous[-1].global_map if result.rendezvous else None
        self.frames.append({
            "t": step * dt, "step": step, "est": est,
            "gm": None if gm is None else (gm.map.means.copy(), gm.kinds()),
            "n_rv": len(result.rendezvous),
        })

    def close(self, result: Any, on_frame: Callable[[], None] | None = None) -> None:
        """Draw every recorded frame and write the GIF; ``on_frame()`` after each frame."""
        import matplotlib.pyplot as plt
        from matplotlib.animation import FuncAnimation, PillowWriter

        robots = sorted(result.runners)
        true_xy = result.sim.landmarks_in_frame(result.leader_id)
        true_paths = {r: result.true_path_in_leader_frame(r) for r in robots}
        allp = np.concatenate([p[:, :2] for p in true_paths.values()] + [true_xy])
        lo, hi = allp.min(axis=0) - 10, allp.max(axis=0) + 10
        with style():
            fig, ax = plt.subplots(figsize=(8.5, 4.2))
            fig.subplots_adjust(left=0.08, right=0.70, bottom=0.12, top=0.9)
        trails: dict[int, list[NDArray[np.float64]]] = {r: [] for r in robots}

        def draw(i: int) -> list[Any]:
            f = self.frames[i]
            ax.clear()
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal")
            ax.scatter(true_xy[:, 0], true_xy[:, 1], s=8, marker="+", color="0.8", lw=0.6)
            for j, r in enumerate(robots):
                tp = true_paths[r][: min(f["step"], len(true_paths[r]) - 1) + 1]
                ax.plot(tp[:, 0], tp[:, 1], color=robot_color(j), lw=0.5, alpha=0.4)
                if r in f["est"]:
                    trails[r].append(f["est"][r][:2])
                    tr = np.array(trails[r])
                    ax.plot(tr[:, 0], tr[:, 1], color=robot_color(j), lw=1.0)
                    ax.plot(*f["est"][r][:2], marker="o", ms=5, color=robot_color(j))
                ax.plot(*tp[-1, :2], marker="x", ms=5, color=robot_color(j))
            if f["gm"] is not None:
                means, kinds = f["gm"]
                colors: list[Any] = [COLORS["fused"] if k == "fused" else
                          (robot_color(robots.index(result.leader_id)) if k == "leader_only"
                           else "#D55E00") for k in kinds]
                ax.scatter(means[:, 0], means[:, 1], s=12, facecolors="none", edgecolors=colors,
                           lw=0.7)
            ax.set_title(f"t = {f['t']:.0f} s, rendezvous so far: {f['n_rv']}")
            ax.set_xlabel(f"x [m] (robot {result.leader_id}'s frame)")
            ax.set_ylabel("y [m]")
            animation_legend(fig, ax, robots, result.leader_id)
            return []

        if not self.frames:
            plt.close(fig)
            return
        anim = FuncAnimation(fig, draw, frames=len(self.frames), blit=False)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.tmp.gif")
        anim.save(str(tmp), writer=PillowWriter(fps=self.fps),
                  progress_callback=None if on_frame is None else lambda i, n: on_frame())
        tmp.replace(self.path)
        plt.close(fig)


def animation_legend(fig: Any, ax: Any, robots: list[int], leader_id: int) -> Any:
    """The GIF's legend in the figure's right margin (the axes end at 0.70 of the width), its
    labels wrapped and sized to fit there, so no frame clips it."""
    for j, r in enumerate(robots):
        ax.plot([], [], color=robot_color(j), lw=1.0, marker="o", ms=4,
                label=f"robot {r}{' (leader)' if r == leader_id else ''}")
    ax.plot([], [], color="0.4", lw=0.5, alpha=0.6, marker="x", ms=4, ls="-",
            label="true path, true pose")
    ax.plot([], [], color="0.4", lw=1.0, marker="o", ms=4,
            label="estimate (after its\nfirst rendezvous)")
    ax.scatter([], [], s=8, marker="+", color="0.7", label="true landmarks")
    ax.scatter([], [], s=12, facecolors="none", edgecolors=COLORS["fused"], lw=0.7,
               label="global map\n(black: fused)")
    handles, labels = ax.get_legend_handles_labels()
    old = fig.legends[:]
    for leg in old:
        leg.remove()
    return fig.legend(handles, labels, loc="center left", bbox_to_anchor=(0.715, 0.5),
                      fontsize=7, borderaxespad=0.0)
