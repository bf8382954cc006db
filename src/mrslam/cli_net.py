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
from typer.core import TyperGroup

from mrslam.cli_common import fail as _fail
from mrslam.errors import MrSlamError

map_app = typer.Typer(help="The leader's global map over the network.", no_args_is_help=True,
                      rich_markup_mode=None)
keys_app = typer.Typer(help="Team keys: derive a robot's own key from the team secret.",
                       no_args_is_help=True, rich_markup_mode=None)



class _RunByDefault(TyperGroup):
    """``mrslam team CONFIG ...`` is ``mrslam team run CONFIG ...``; ``mrslam team init DIR``
    sets a team up."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ctx.help_option_names:
            args = ["run", *args]
        return list(super().parse_args(ctx, args))


team_app = typer.Typer(cls=_RunByDefault, no_args_is_help=True, rich_markup_mode=None,
                       help="A team: set it up securely (init), or run it on 127.0.0.1 (run, "
                            "the default: 'mrslam team CONFIG --processes').",
                       short_help="Set a team up (init) or run it on 127.0.0.1.")

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: as ``mrslam run``: a rendezvous that gave no transform
EXIT_RENDEZVOUS_FAILED = 3
#: a follower's map was refused or quarantined, or a follower is not in the global map
EXIT_REFUSED = 4
KeyFile = Annotated[Path | None, typer.Option(
    help="File holding the team secret or this robot's key (`mrslam keys robot`); else "
         "$MRSLAM_TEAM_KEY; never on the command line.")]
Team = Annotated[str, typer.Option(help="Team name in the key expressions.")]
ZenohConfig = Annotated[Path | None, typer.Option(
    help="Zenoh JSON5 config to start from (e.g. TLS settings for a real deployment).")]
Insecure = Annotated[bool, typer.Option(
    "--insecure", help="Allow plain TCP off loopback (maps in plaintext on the wire).")]
Revoked = Annotated[Path | None, typer.Option(
    "--revoked", metavar="FILE",
    help="Revocation list: robot ids (one a line, '#' comments) whose keys the leader refuses.")]
Log = Annotated[Path | None, typer.Option(
    "--log", metavar="DIR",
    help="Run on a recorded CSV log (docs/log_format.md) instead of simulating, as `mrslam run "
         "--log`; the scenario gives the settings and must name the log's robots.")]




def _revoked(path: Path | None) -> frozenset[int]:
    """The robot ids of a revocation list (one a line, ``#`` comments); one line on a bad one."""
    if path is None:
        return frozenset()
    try:
        text = path.read_text(encoding="utf-8")[:1_000_000]
    except (OSError, UnicodeDecodeError) as exc:
        raise MrSlamError(f"--revoked {path}: cannot read it ({exc})") from None
    ids = set()
    for n, line in enumerate(text.splitlines(), 1):
        word = line.split("#")[0].strip()
        if not word:
            continue
        if not word.isdigit() or len(word) > 18:
            raise MrSlamError(f"--revoked {path}: line {n}: {word!r} is not a robot id")
        ids.add(int(word))
    return frozenset(ids)


def _show_node_logs() -> None:
    """The leader's and the robots' INFO lines (where it listens, each accepted map, the first
    rejection of each kind, a status line every 5 s) on stderr even without --verbose: the
    ``mrslam.net`` loggers go to INFO, through the root handler of the CLI."""
    import logging

    lg = logging.getLogger("mrslam.net")
    if lg.level == logging.NOTSET or lg.level > logging.INFO:
        lg.setLevel(logging.INFO)


def _seconds(value: float, option: str, positive: bool = False, most: float = 86_400.0
             ) -> float:
    """A duration option: finite, >= 0 (or > 0), at most a day; else one line naming it."""
    import math

    from mrslam.errors import InputError

    if not math.isfinite(value) or value < 0 or (positive and value == 0) or value > most:
        raise InputError(f"{option}: expected a number of seconds {'>' if positive else '>='} 0 "
                         f"and <= {most:g}, got {value}")
    return value


def _events(log: Path | None) -> Any:
    """The recorded event stream of ``--log`` (None: simulate the scenario)."""
    if log is None:
        return None
    from mrslam.io.csvlog import read_log

    return read_log(log)


def _key(key_file: Path | None) -> Any:
    from mrslam.net.keys import load_keys

    return load_keys(key_file)


def _transport(listen: list[str] | None, connect: list[str] | None, zenoh_config: Path | None,
               insecure: bool = False) -> Any:
    from mrslam.net.transport import ZenohTransport, check_endpoint, check_secure

    for e in listen or []:
        check_endpoint(e, "--listen")  # a typo is not worth 50 retries
    for e in connect or []:
        check_endpoint(e, "--connect")
    cfg = None if zenoh_config is None else str(zenoh_config)
    check_secure(list(listen or []), cfg, insecure, "--listen")
    check_secure(list(connect or []), cfg, insecure, "--connect")
    last: Exception | None = None
    for _ in range(50):  # the peer we connect to may still be starting
        try:
            return ZenohTransport(listen, connect, None if zenoh_config is None
                                  else str(zenoh_config))
        except MrSlamError as exc:
            last = exc
            time.sleep(0.2)
    raise MrSlamError(f"cannot reach the team network: {last}")



def _mission(path: Path, log: Path | None, running: int | str | None) -> tuple[Any, Any]:
    """What a node runs and its recorded stream (or None): a real-data mission file's share for
    robot ``running`` (``"leader"``: the file's leader; the node reads the source named in the
    file's ``[source]``, :class:`~mrslam.team.event_mission.StreamShare`), else the simulated
    scenario (with ``--log``: and the recorded log). ``running`` None: only check the file and
    the log (returns a mission file's config, None for a scenario)."""
    from mrslam.io.scenario import load_mission_file, load_scenario, source_kind

    if path.is_file() and source_kind(path) is not None:
        if log is not None:
            raise MrSlamError(f"--log: {path} is a real-data mission file; its [source] names "
                              "the data (give --log with a simulated scenario)")
        from mrslam.experiments.sources import open_source
        from mrslam.team.event_mission import StreamShare

        file, folder = load_mission_file(path)
        if running is None:
            return file, None
        robot = file.mission.leader_id if running == "leader" else int(running)
        stream, truth = open_source(file.source.kind, folder, file.mission)
        return StreamShare(stream, truth, file.mission, (robot,)), None
    events = _events(log)
    return (None if running is None else load_scenario(path)), events


def _followers(path: Path, checked: Any) -> list[int]:
    """The followers of a scenario or a mission file (``checked``: the mission file's config,
    None for a scenario)."""
    if checked is not None:
        m = checked.mission
        return [r for r in m.robots if r != m.leader_id]
    from mrslam.io.scenario import load_config

    cfg = load_config(path)
    return [r.id for r in cfg.robots if r.id != cfg.team.leader_id]


def robot(
    scenario: Annotated[Path, typer.Argument(help="Scenario or real-data mission file (TOML).")],
    id: Annotated[int, typer.Option("--id", help="This robot's id (a follower).")],
    connect: Annotated[str, typer.Option(help="Zenoh endpoint of the leader.")] = DEFAULT_ENDPOINT,
    key_file: KeyFile = None,
    team: Team = "team",
    linger: Annotated[float, typer.Option(
        help="Seconds to keep resending unacknowledged maps after the route's end (the "
             "leader may start later than the robot).")] = 90.0,
    zenoh_config: ZenohConfig = None,
    log: Log = None,
    insecure: Insecure = False,
) -> None:
    """Run one follower: its share of the mission (a simulated scenario, a recorded log, or a
    real-data mission file's source), its estimator, its rendezvous."""
    from mrslam.net.nodes import run_follower

    _show_node_logs()
    try:
        _seconds(linger, "--linger")
        key = _key(key_file)
        mission, events = _mission(scenario, log, id)
        transport = _transport(None, [connect], zenoh_config, insecure)
        try:
            stats = run_follower(mission, id, key, transport, team, linger_s=linger,
                                 events=events)
        finally:
            transport.close()
    except MrSlamError as exc:
        _fail(exc)
    typer.echo(f"robot {id}: sent {stats['sent']} map(s), {stats['acked']} acknowledged")
    if stats["acked"] < stats["sent"]:
        typer.echo(f"error: robot {id}: {stats['sent'] - stats['acked']} map(s) never "
                   "acknowledged by the leader", err=True)
        raise typer.Exit(1)


def leader(
    scenario: Annotated[Path, typer.Argument(help="Scenario or real-data mission file (TOML).")],
    listen: Annotated[str, typer.Option(help="Zenoh endpoint to listen on.")] = DEFAULT_ENDPOINT,
    out: Annotated[Path, typer.Option("--out", "-o", help="Result folder (and state).")] = Path(
        "results/leader"),
    key_file: KeyFile = None,
    team: Team = "team",
    wait: Annotated[float, typer.Option(help="Seconds to wait for late maps at the end.")] = 30.0,
    serve: Annotated[float, typer.Option(
        help="Seconds to keep serving the global map after the mission.")] = 0.0,
    resume: Annotated[bool, typer.Option(
        help="Resume from OUT/leader_state.bin (sealed with the team key).")] = True,
    zenoh_config: ZenohConfig = None,
    log: Log = None,
    insecure: Insecure = False,
    revoked: Revoked = None,
) -> None:
    """Run the leader: merge maps as they arrive, serve the global map as a Zenoh queryable.
    Exit code 1 if a follower's map is missing at the end, 3 if a rendezvous gave no
    transform (as `mrslam run`), 4 if a map was refused or quarantined or a follower is not in
    the global map (each refusal is printed with its reason). A real-data mission file's maps
    sent on a timer may find no transform or be refused (printed, as by `mrslam run FILE`):
    there only a quarantined map or a follower missing from the global map is an error."""
    from mrslam.io.folders import check_writable
    from mrslam.net.nodes import LeaderNode
    from mrslam.net.output import write_leader_results
    from mrslam.net.state import STATE_FILE
    from mrslam.net.transport import global_map_key, mission_key, robots_key

    _show_node_logs()
    try:
        _seconds(wait, "--wait")
        _seconds(serve, "--serve")
        key = _key(key_file)
        _mission(scenario, log, None)  # a bad file or log: one line, before anything is written
        check_writable(out)
        t0 = time.perf_counter()
        mission, events = _mission(scenario, log, "leader")
        if not resume and (out / STATE_FILE).exists():
            (out / STATE_FILE).unlink()
        revoked_ids = _revoked(revoked)
        transport = _transport([listen], None, zenoh_config, insecure)
        try:
            node = LeaderNode(mission, key, transport, team, state_dir=out, events=events,
                              revoked=revoked_ids)
            typer.echo(f"leader {node.leader}: listening on {listen} (team {team!r}: maps and "
                       f"heartbeats on {robots_key(team)}, queries on {mission_key(team)} and "
                       f"{global_map_key(team)}), mission {node.mission_id}, "
                       f"{len(node.expected_keys)} rendezvous expected from robots "
                       f"{sorted(node.followers)}, state in {out / STATE_FILE}", err=True)
            node.run(wait_s=wait)
            write_leader_results(out, node, " ".join(["mrslam", *sys.argv[1:]]),
                                 time.perf_counter() - t0)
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
    rejected = sum(node.rejected.values())
    typer.echo(f"accepted {node.accepted} messages, rejected {rejected}"
               f"{' ' + str(dict(sorted(node.rejected.items()))) if rejected else ''}; missing "
               f"{node.missing or 'none'}")
    refused = [rv for rv in node.records() if not rv.get("accepted", True)]
    for rv in refused:
        typer.echo(f"refused: the map of robot {rv['follower_id']} at {rv['time_s']:.1f} s: "
                   f"{rv.get('check', '')}", err=True)
    for (f, k), why in sorted(node.quarantined.items()):
        typer.echo(f"quarantined: the map of robot {f}, rendezvous {k}: {why}", err=True)
    # a real-data source sends maps on a timer too: one that gives no transform or is refused
    # is reported (as by `mrslam run FILE`), the exit code asks only that every follower is in
    from mrslam.team.share import SimShare

    real_data = not isinstance(node.share, SimShare)
    in_map = set(node.merger.global_map.robots) if node.merger is not None else {node.leader}
    out_of = sorted(node.followers - in_map)
    fused = {"kalman": "Kalman fusion", "intersection": "covariance intersection"}[node.fusion]
    typer.echo(f"global map ({fused} of the maps received): robots {sorted(in_map)} in it; "
               f"{'robots ' + str(out_of) + ' not in it' if out_of else 'every follower in it'}")
    typer.echo(f"results in {out}/ (global_map.json, rendezvous.json, metrics.json, network.json)")
    if node.missing:
        typer.echo(f"error: the leader ends without the map of rendezvous {node.missing} "
                   "(follower, k): those followers' maps are not in the global map", err=True)
        raise typer.Exit(1)
    failed = [rv for rv in node.records() if not rv.get("success", True)]
    if failed and not real_data:
        typer.echo(f"error: {len(failed)} rendezvous gave no transform (robot "
                   f"{', '.join(str(rv['follower_id']) for rv in failed)}); the global map lacks "
                   "those maps", err=True)
        raise typer.Exit(EXIT_RENDEZVOUS_FAILED)
    if (refused and not real_data) or node.quarantined or out_of:
        typer.echo(f"error: {len(refused)} map(s) refused, {len(node.quarantined)} quarantined; "
                   f"robots not in the global map: {out_of or 'none'}", err=True)
        raise typer.Exit(EXIT_REFUSED)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def team_cmd(
    scenario: Annotated[Path, typer.Argument(help="Scenario or real-data mission file (TOML).")],
    processes: Annotated[bool, typer.Option(
        "--processes", help="Start the leader and every robot as separate processes.")] = False,
    out: Annotated[Path, typer.Option(
        "--out", "-o", help="Result folder (the leader's results, logs/).")] = Path("results/team"),
    port: Annotated[int | None, typer.Option(
        min=1, max=65535, help="Loopback port (default: a free one).")] = None,
    timeout: Annotated[float, typer.Option(help="Seconds before giving up on a process.")] = 600,
    tls: Annotated[bool, typer.Option(
        "--tls", help="Zenoh over mutual TLS with certificates made for this team (OUT/tls) "
                      "and the leader's access control.")] = False,
    log: Log = None,
) -> None:
    """Start the leader and every follower on 127.0.0.1 and wait for them (with --log, every
    process runs on the recorded log; with a real-data mission file, every process reads its
    source)."""
    if not processes:
        _fail(MrSlamError("team: only --processes is supported; `mrslam run` runs in-process"))
    try:
        _seconds(timeout, "--timeout", positive=True)
        # a bad file or log stops here, with its one-line message, not in every process
        checked, _ = _mission(scenario, log, None)
        followers = _followers(scenario, checked)
    except MrSlamError as exc:
        _fail(exc)
    from mrslam.io.folders import check_writable
    from mrslam.net.keys import TeamSecret, parse_keys, write_robot_key

    try:
        check_writable(out)
    except MrSlamError as exc:
        _fail(exc)
    env = dict(os.environ)
    if not env.get("MRSLAM_TEAM_KEY"):
        env["MRSLAM_TEAM_KEY"] = secrets.token_hex(32)  # a key for this run only
    try:
        secret = parse_keys(env["MRSLAM_TEAM_KEY"].encode(), "$MRSLAM_TEAM_KEY")
        if not isinstance(secret, TeamSecret):
            raise MrSlamError("$MRSLAM_TEAM_KEY: the team needs the team secret, not a robot key")
    except MrSlamError as exc:
        _fail(exc)
    from_log = [] if log is None else ["--log", str(log)]
    endpoint = f"{'tls' if tls else 'tcp'}/127.0.0.1:{port or _free_port()}"
    zcfg: dict[str, list[str]] = {}
    if tls:
        from mrslam.net.tls import make_team_tls

        try:
            made = make_team_tls(out / "tls", followers)
        except MrSlamError as exc:
            _fail(exc)
        zcfg = {name: ["--zenoh-config", str(path)] for name, path in made.items()}
    py = [sys.executable, "-m", "mrslam.cli"]
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    robot_env = {k: v for k, v in env.items() if k != "MRSLAM_TEAM_KEY"}  # robots: own key only
    procs: dict[str, subprocess.Popen[bytes]] = {}
    handles = []
    try:
        lf = open(logs / "leader.log", "wb")
        handles.append(lf)
        procs["leader"] = subprocess.Popen([*py, "leader", str(scenario), "--listen", endpoint,
                                            "--out", str(out), "--no-resume", *from_log,
                                            *zcfg.get("leader", [])], env=env,
                                           stdout=lf, stderr=subprocess.STDOUT)
        for r in followers:
            fh = open(logs / f"robot_{r}.log", "wb")
            handles.append(fh)
            kf = out / "keys" / f"robot_{r}.key"
            write_robot_key(kf, secret.secret, r)
            procs[f"robot {r}"] = subprocess.Popen(
                [*py, "robot", str(scenario), "--id", str(r), "--connect", endpoint,
                 "--linger", "60", "--key-file", str(kf), *from_log,
                 *zcfg.get(f"robot-{r}", [])],
                env=robot_env, stdout=fh,
                stderr=subprocess.STDOUT)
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
    zenoh_config: ZenohConfig = None,
) -> None:
    """Fetch the leader's current global map: an authenticated query answered with a reply
    signed and sealed for us and bound to the query's nonce (the team secret asks as the
    operator, a robot key as that robot)."""
    import json

    from mrslam.io.folders import global_map_from_dict
    from mrslam.io.results import atomic_write_bytes
    from mrslam.net.keys import OPERATOR_ID, RobotKey
    from mrslam.net.nodes import request

    try:
        _seconds(timeout, "--timeout", positive=True, most=3600.0)
        keys = _key(key_file)
        client = keys.robot_id if isinstance(keys, RobotKey) else OPERATOR_ID
        transport = _transport(None, [endpoint], zenoh_config)
        try:
            payload = request(transport, keys, client, team, "global_map", timeout)
        finally:
            transport.close()
        try:
            gm = global_map_from_dict(json.loads(payload), endpoint)
        except ValueError as exc:
            raise MrSlamError(f"{endpoint}: the global map is not JSON ({exc})") from None
        atomic_write_bytes(out, payload)
    except MrSlamError as exc:
        _fail(exc)
    typer.echo(f"global map: {len(gm)} landmarks from {endpoint} -> {out}")


@keys_app.command("tls")
def keys_tls(
    robots: Annotated[str, typer.Option(help="Follower ids, comma-separated (e.g. 2,3,4).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for certificates and configs.")],
    team: Team = "team",
    days: Annotated[int, typer.Option(min=1, max=3650, help="Validity of the certificates.")] = 30,
) -> None:
    """A team CA, a certificate per member and a Zenoh config per member (mutual TLS; the
    leader's with access control): pass them as --zenoh-config with tls/ endpoints."""
    from mrslam.net.tls import make_team_tls

    try:
        try:
            ids = [int(x) for x in robots.split(",") if x.strip()]
        except ValueError:
            raise MrSlamError(f"--robots: comma-separated robot ids, got {robots!r}") from None
        made = make_team_tls(out, ids, team, days)
    except MrSlamError as exc:
        _fail(exc)
    for name, path in made.items():
        typer.echo(f"{name}: --zenoh-config {path}")


@keys_app.command("robot")
def keys_robot(
    id: Annotated[int, typer.Option("--id", help="The robot (0: the operator).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The robot's key file (mode 600).")],
    key_file: Annotated[Path | None, typer.Option(
        help="File holding the team secret (else $MRSLAM_TEAM_KEY).")] = None,
) -> None:
    """Derive robot ID's own key (HKDF of the team secret): with it the robot speaks for
    itself only."""
    from mrslam.net.keys import TeamSecret, write_robot_key

    try:
        keys = _key(key_file)
        if not isinstance(keys, TeamSecret):
            raise MrSlamError("keys robot: needs the team secret, not a robot key")
        if id < 0:
            raise MrSlamError(f"--id: a robot id is >= 0, got {id}")
        write_robot_key(out, keys.secret, id)
    except MrSlamError as exc:
        _fail(exc)
    typer.echo(f"robot {id}'s key -> {out}")


@team_app.command("init", short_help="A team's secret, per-robot keys and TLS in one folder.")
def team_init(
    out: Annotated[Path, typer.Argument(help="Folder for the team's keys and certificates.")],
    robots: Annotated[str, typer.Option(help="Follower ids, comma-separated (e.g. 2,3,4).")],
    team: Team = "team",
    days: Annotated[int, typer.Option(min=1, max=3650, help="Validity of the certificates.")] = 30,
    host: Annotated[list[str] | None, typer.Option(
        "--host", help="A host name or address the team is reached at (e.g. the leader's), "
                       "written into the certificates; repeat for several.")] = None,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace an existing team's keys (every key handed out stops "
                        "working).")] = False,
) -> None:
    """The secure set-up: the team secret for the leader only, each robot's own key (it can
    sign as itself only), a CA with a certificate and a Zenoh config per member (mutual TLS,
    the leader's with access control) and a revocation list; prints each member's command."""
    from mrslam.net.setup import init_team

    try:
        try:
            ids = [int(x) for x in robots.split(",") if x.strip()]
        except ValueError:
            raise MrSlamError(f"--robots: comma-separated robot ids, got {robots!r}") from None
        made = init_team(out, ids, team, days, tuple(host or ()), force=force)
    except MrSlamError as exc:
        _fail(exc)
    where = (host or ["127.0.0.1"])[0]
    z = made.zenoh_configs
    typer.echo(f"team {team!r}: {len(ids)} followers, certificates valid {days} days, in {out}/")
    typer.echo(f"  {made.secret}: the team secret, the leader's only (never copy it to a robot)")
    typer.echo(f"  {out / 'tls' / 'ca.key'}: the CA's key, to sign new certificates (keep it "
               "off the robots)")
    typer.echo("each member needs its own files only:")
    typer.echo(f"  leader:   mrslam leader CONFIG --listen tls/{where}:7447 --key-file "
               f"{made.secret} --zenoh-config {z['leader']} --revoked {made.revoked} --out DIR")
    for r, kf in made.robot_keys.items():
        typer.echo(f"  robot {r}:  mrslam robot CONFIG --id {r} --connect tls/{where}:7447 "
                   f"--key-file {kf} --zenoh-config {z[f'robot-{r}']}")
    typer.echo(f"  operator: mrslam map get tls/{where}:7447 --key-file {made.operator_key} "
               f"--zenoh-config {z['operator']} --out global_map.json")


team_app.command("run", short_help="Leader and followers on 127.0.0.1, one command.")(team_cmd)
