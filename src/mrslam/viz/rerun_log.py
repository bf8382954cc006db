"""A Rerun recording of a mission: robots, particles, maps and their uncertainty over time.

Needs the ``viz`` extra (``pip install mrslam[viz]``); imported only when a ``--rerun*`` option
is given. The same stream goes to any of three sinks at once: an ``.rrd`` file
(``--rerun FILE``), a viewer this command starts (``--rerun-spawn``, listening on 127.0.0.1) and
a viewer already running (``--rerun-connect ADDR``). Everything is logged in the leader's frame
on the timeline ``sim_time``: true landmarks, each robot's true pose, its estimated pose and
particles (followers once a rendezvous has given their transform), each robot's own map with
its 2-sigma covariance ellipses, and the global map with its ellipses after every rendezvous.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam.errors import InputError, MrSlamError
from mrslam.geometry import compose, transform_covariances, transform_points

_COLORS = [(0, 114, 178), (213, 94, 0), (0, 158, 115), (204, 121, 167), (230, 159, 0)]
_KIND_COLORS = {"leader_only": (0, 114, 178), "follower_only": (213, 94, 0),
                "fused": (0, 0, 0)}
#: the port a spawned viewer listens on (Rerun's default)
SPAWN_PORT = 9876


def viewer_url(address: str) -> str:
    """The gRPC URL of a viewer at ``HOST:PORT`` (or a full ``rerun+http://...`` URL)."""
    a = address.strip()
    if re.fullmatch(r"rerun(\+https?)?://[^\s/]+(/proxy)?/?", a):
        return a if a.rstrip("/").endswith("/proxy") else a.rstrip("/") + "/proxy"
    m = re.fullmatch(r"(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):(\d{1,5})", a)
    if not m or not 0 < int(m.group(2)) < 65536:
        raise InputError(f"--rerun-connect: expected HOST:PORT (e.g. 127.0.0.1:9876) or a "
                         f"rerun+http:// URL, got {address!r}")
    return f"rerun+http://{m.group(1)}:{m.group(2)}/proxy"


def ellipse_polylines(means: NDArray[np.float64], covs: NDArray[np.float64],
                      n_sigma: float = 2.0, n_points: int = 33) -> NDArray[np.float64]:
    """``(N, n_points, 2)`` closed outlines of the ``n_sigma`` ellipses of ``(N, 2, 2)``
    covariances centred on ``(N, 2)`` means."""
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    covs = np.asarray(covs, dtype=float).reshape(-1, 2, 2)
    vals, vecs = np.linalg.eigh(0.5 * (covs + np.swapaxes(covs, 1, 2)))
    radii = n_sigma * np.sqrt(np.clip(vals, 0.0, None))  # (N, 2)
    t = np.linspace(0.0, 2 * np.pi, n_points)
    circle = np.stack([np.cos(t), np.sin(t)])  # (2, n_points)
    pts = np.einsum("nij,nj,jk->nki", vecs, radii, circle)
    return means[:, None, :] + pts


def _spawn_viewer(port: int) -> subprocess.Popen[bytes]:
    """Start a Rerun viewer on 127.0.0.1:``port`` that outlives this process."""
    try:
        proc = subprocess.Popen([sys.executable, "-m", "rerun", "--bind", "127.0.0.1", "--port",
                                 str(port)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
    except OSError as exc:
        raise MrSlamError(f"--rerun-spawn: cannot start the Rerun viewer ({exc})") from None
    time.sleep(1.0)  # let it open its port before the first message
    if proc.poll() is not None:
        raise MrSlamError(f"--rerun-spawn: the Rerun viewer exited at once (code "
                          f"{proc.returncode}); is port {port} taken or no display?")
    return proc


@dataclass
class RerunRecorder:
    """Logs a mission to Rerun: to ``path`` (``.rrd``), a spawned viewer and/or ``connect``."""

    path: Path | None = None
    spawn: bool = False
    connect: str | None = None
    every_s: float = 0.5
    n_sigma: float = 2.0
    _rec: Any = None
    _rv_logged: int = 0
    _trails: dict[int, list[Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.path is None and not self.spawn and self.connect is None:
            raise InputError("RerunRecorder: give a path, spawn=True or connect=ADDR")
        urls = [] if self.connect is None else [viewer_url(self.connect)]
        try:
            import rerun as rr
        except ImportError:
            raise MrSlamError("--rerun needs the rerun-sdk package: pip install 'mrslam[viz]'"
                              ) from None
        self._rr = rr
        if self.spawn:
            _spawn_viewer(SPAWN_PORT)
            urls.append(f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy")
        sinks: list[Any] = [rr.GrpcSink(u) for u in urls]
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.insert(0, rr.FileSink(str(self.path)))
        self._rec = rr.RecordingStream("mrslam")
        self._rec.set_sinks(*sinks)

    @property
    def targets(self) -> list[str]:
        """Where the stream goes, for the user: the file and the viewers."""
        out = [] if self.path is None else [str(self.path)]
        if self.spawn:
            out.append(f"viewer on 127.0.0.1:{SPAWN_PORT}")
        if self.connect is not None:
            out.append(f"viewer at {self.connect}")
        return out

    def _log_map(self, entity: str, means: NDArray[np.float64], covs: NDArray[np.float64],
                 colors: Any, radii: float) -> None:
        rr, rec = self._rr, self._rec
        rec.log(entity, rr.Points2D(means, radii=radii, colors=colors))
        rec.log(f"{entity}/ellipses", rr.LineStrips2D(
            ellipse_polylines(means, covs, self.n_sigma), colors=colors, radii=0.05))

    def observe(self, result: Any, step: int) -> None:
        rr, rec = self._rr, self._rec
        dt = result.scenario.config.sim.dt_control_s
        if step == 1:
            true_xy = result.sim.landmarks_in_frame(result.leader_id)
            rec.set_time("sim_time", duration=0.0)
            rec.log("world/true_landmarks", rr.Points2D(true_xy, radii=0.3,
                                                        colors=(180, 180, 180)), static=True)
        if step % max(1, round(self.every_s / dt)):
            return
        rec.set_time("sim_time", duration=step * dt)
        robots = sorted(result.runners)
        for j, rid in enumerate(robots):
            color = _COLORS[j % len(_COLORS)]
            true_pose = result.true_path_in_leader_frame(rid)[
                min(step, result.sim.robots[rid].n_steps)]
            rec.log(f"world/robot_{rid}/true_pose", rr.Points2D(true_pose[None, :2], radii=0.8,
                                                                colors=color))
            T = np.zeros(3) if rid == result.leader_id else result.transforms.get(rid)
            if T is None:
                continue
            parts = compose(T, result.filters[rid].pose_samples())
            if len(parts) > 1:
                rec.log(f"world/robot_{rid}/particles", rr.Points2D(parts[:, :2], radii=0.15,
                                                                    colors=color))
            est = compose(T, result.runners[rid].est_pose[min(step,
                                                              result.runners[rid].step_index)])
            self._trails.setdefault(rid, []).append(est[:2])
            rec.log(f"world/robot_{rid}/estimated_path",
                    rr.LineStrips2D([np.array(self._trails[rid])], colors=color))
            m = result.robot_map(rid)
            if len(m):
                self._log_map(f"world/robot_{rid}/map", transform_points(T, m.means),
                              transform_covariances(T, m.covs), color, 0.35)
        while self._rv_logged < len(result.rendezvous):
            rv = result.rendezvous[self._rv_logged]
            gm = rv.global_map
            kinds = gm.kinds()
            self._log_map("world/global_map", gm.map.means, gm.map.covs,
                          [_KIND_COLORS[k] for k in kinds], 0.5)
            rec.log("log/rendezvous", rr.TextLog(
                f"rendezvous {rv.index + 1}: robot {rv.follower_id}, overlap {rv.overlap}, "
                f"{rv.method}, T = {np.round(rv.T, 3).tolist()}"))
            self._rv_logged += 1

    def close(self, result: Any, timeout_s: float = 10.0) -> None:
        """Send what is buffered (waiting at most ``timeout_s`` for viewers) and close."""
        self._rec.flush(timeout_sec=timeout_s)
        self._rec.disconnect()
