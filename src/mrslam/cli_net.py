"""``mrslam robot | leader | team | map get``: the team as separate processes over Zenoh."""

from __future__ import annotations

import os
import secrets
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from mrslam.cli_common import fail as _fail
from mrslam.errors import MrSlamError

map_app = typer.Typer(help="The leader's global map over the network.", no_args_is_help=True)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
KeyFile = Annotated[Path | None, typer.Option(
    help="File holding the team key (else $MRSLAM_TEAM_KEY; never on the command line).")]
Team = Annotated[str, typer.Option(help="Team name in the key expressions.")]
ZenohConfig = Annotated[Path | None, typer.Option(
    help="Zenoh JSON5 config to start from (e.g. TLS settings for a real deployment).")]




def _key(key_file: Path | None) -> bytes:
    from mrslam.net.schema import team_key

    return team_key(None if key_file is None else str(key_file))


def _transport(listen: list[str] | None, connect: list[str] | None, zenoh_config: Path | None
               ) -> Any:
    from mrslam.net.transport import ZenohTransport

    last: Exception | None = None
    for _ in range(50):  # the peer we connect to may still be starting
        try:
            return ZenohTransport(listen, connect, None if zenoh_config is None
                                  else str(zenoh_config))
        except MrSlamError as exc:
            last = exc
            time.sleep(0.2)
    raise MrSlamError(f"cannot reach the team network: {last}")


def robot(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML).")],
    id: Annotated[int, typer.Option("--id", help="This robot's id (a follower).")],
    connect: Annotated[str, typer.Option(help="Zenoh endpoint of the leader.")] = DEFAULT_ENDPOINT,
    key_file: KeyFile = None,
    team: Team = "team",
    linger: Annotated[float, typer.Option(help="Seconds to resend unacknowledged maps.")] = 30.0,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Run one follower: its share of the simulation, its FastSLAM 2.0, its rendezvous."""
    from mrslam.io.scenario import load_scenario
    from mrslam.net.nodes import run_follower

    try:
        key = _key(key_file)
        scn = load_scenario(scenario)
        transport = _transport(None, [connect], zenoh_config)
        try:
            stats = run_follower(scn, id, key, transport, team, linger_s=linger)
        finally:
            transport.close()
    except MrSlamError as exc:
        _fail(exc)
    typer.echo(f"robot {id}: sent {stats['sent']} map(s), {stats['acked']} acknowledged")


def leader(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML).")],
    listen: Annotated[str, typer.Option(help="Zenoh endpoint to listen on.")] = DEFAULT_ENDPOINT,
    out: Annotated[Path, typer.Option("--out", "-o", help="Result folder (and state).")] = Path(
        "results/leader"),
    key_file: KeyFile = None,
    team: Team = "team",
    wait: Annotated[float, typer.Option(help="Seconds to wait for late maps at the end.")] = 30.0,
    serve: Annotated[float, typer.Option(
        help="Seconds to keep serving the global map after the mission.")] = 0.0,
    resume: Annotated[bool, typer.Option(help="Resume from OUT/leader_state.json.")] = True,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Run the leader: merge maps as they arrive, serve the global map as a Zenoh queryable."""
    from mrslam.io.scenario import load_scenario
    from mrslam.net.nodes import LeaderNode
    from mrslam.net.output import write_leader_results

    try:
        key = _key(key_file)
        scn = load_scenario(scenario)
        out.mkdir(parents=True, exist_ok=True)
        if not resume and (out / "leader_state.json").exists():
            (out / "leader_state.json").unlink()
        transport = _transport([listen], None, zenoh_config)
        try:
            node = LeaderNode(scn, key, transport, team, state_dir=out)
            node.run(wait_s=wait)
            write_leader_results(out, node, " ".join(["mrslam", *sys.argv[1:]]))
            if serve > 0:
                time.sleep(serve)
        finally:
            transport.close()
    except MrSlamError as exc:
        _fail(exc)
    for rv in node.records():
        typer.echo(f"rendezvous with robot {rv['follower_id']} at {rv['time_s']:.1f} s: overlap "
                   f"{rv['overlap']}, {rv['method']}, T = "
                   f"{[round(v, 4) for v in rv['T_leader_follower']]}")
    typer.echo(f"accepted {node.accepted} messages, rejected {sum(node.rejected.values())} "
               f"{dict(node.rejected) if node.rejected else ''}; missing {node.missing}")
    typer.echo(f"results in {out}/ (global_map.json, rendezvous.json, metrics.json)")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def team_cmd(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML).")],
    processes: Annotated[bool, typer.Option(
        "--processes", help="Start the leader and every robot as separate processes.")] = False,
    out: Annotated[Path, typer.Option(
        "--out", "-o", help="Result folder (the leader's results, logs/).")] = Path("results/team"),
    port: Annotated[int | None, typer.Option(help="Loopback port (default: a free one).")] = None,
    timeout: Annotated[float, typer.Option(help="Seconds before giving up on a process.")] = 600,
) -> None:
    """Start the leader and every follower on 127.0.0.1 and wait for them."""
    from mrslam.io.scenario import load_config

    if not processes:
        _fail(MrSlamError("team: only --processes is supported; `mrslam run` runs in-process"))
    try:
        cfg = load_config(scenario)
    except MrSlamError as exc:
        _fail(exc)
    env = dict(os.environ)
    if not env.get("MRSLAM_TEAM_KEY"):
        env["MRSLAM_TEAM_KEY"] = secrets.token_hex(32)  # a key for this run only
    endpoint = f"tcp/127.0.0.1:{port or _free_port()}"
    py = [sys.executable, "-m", "mrslam.cli"]
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    handles = []
    try:
        lf = open(logs / "leader.log", "wb")
        handles.append(lf)
        procs["leader"] = subprocess.Popen([*py, "leader", str(scenario), "--listen", endpoint,
                                            "--out", str(out), "--no-resume"], env=env,
                                           stdout=lf, stderr=subprocess.STDOUT)
        for r in cfg.robots:
            if r.id == cfg.team.leader_id:
                continue
            fh = open(logs / f"robot_{r.id}.log", "wb")
            handles.append(fh)
            procs[f"robot {r.id}"] = subprocess.Popen(
                [*py, "robot", str(scenario), "--id", str(r.id), "--connect", endpoint,
                 "--linger", "20"], env=env, stdout=fh, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        codes: dict[str, int] = {}
        while len(codes) < len(procs) and time.monotonic() < deadline:
            for name, p in procs.items():
                if name not in codes and p.poll() is not None:
                    codes[name] = p.returncode
            time.sleep(0.1)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        for h in handles:
            h.close()
    for name in procs:
        typer.echo(f"{name}: exit code {codes.get(name, 'killed (timeout)')}")
    typer.echo((logs / "leader.log").read_text(errors="replace").strip())
    if any(c != 0 for c in codes.values()) or len(codes) < len(procs):
        raise typer.Exit(1)


@map_app.command("get")
def map_get(
    endpoint: Annotated[str, typer.Argument(help="Zenoh endpoint of the leader.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Where to write the map (JSON).")],
    key_file: KeyFile = None,
    team: Team = "team",
    timeout: Annotated[float, typer.Option(help="Seconds to wait for the reply.")] = 5.0,
) -> None:
    """Fetch the leader's current global map (verified with the team key)."""
    import json

    from mrslam.io.folders import global_map_from_dict
    from mrslam.io.results import atomic_write_bytes
    from mrslam.net.nodes import verify_map_reply
    from mrslam.net.transport import global_map_key

    try:
        key = _key(key_file)
        transport = _transport(None, [endpoint], None)
        try:
            reply = transport.query(global_map_key(team), timeout)
        finally:
            transport.close()
        if reply is None:
            raise MrSlamError(f"no global map from {endpoint} within {timeout:g} s")
        payload = verify_map_reply(reply, key)
        gm = global_map_from_dict(json.loads(payload), endpoint)
        atomic_write_bytes(out, payload)
    except MrSlamError as exc:
        _fail(exc)
    typer.echo(f"global map: {len(gm)} landmarks from {endpoint} -> {out}")
