"""A team's secure set-up in one folder (``mrslam team init DIR``).

The leader keeps the team secret; every follower and the operator get their own key (HKDF of the
secret, :func:`mrslam.net.keys.derive_robot_key`), so no robot can sign as another; a team CA
signs a certificate per member for Zenoh's mutual TLS, and the leader's Zenoh config carries the
access control that lets each robot publish only its own key expressions
(:func:`mrslam.net.tls.make_team_tls`). An empty revocation list sits beside them for
``mrslam leader --revoked``. Every secret file is written readable by its owner only (mode 600).

Layout of ``DIR``::

    team.key               the team secret: the leader's only (--key-file of `mrslam leader`)
    keys/robot-<id>.key    follower <id>'s own key (--key-file of `mrslam robot --id <id>`)
    keys/operator.key      the operator's key (`mrslam map get --key-file`)
    tls/                   ca.pem, <member>.pem/.key and <member>.json5 (--zenoh-config)
    revoked.txt            robot ids the leader refuses, one a line (--revoked)
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from mrslam.errors import NetworkError, OutputError
from mrslam.net.keys import write_robot_key
from mrslam.net.tls import check_hosts, make_team_tls

#: the operator's robot id (``mrslam map get``)
OPERATOR = 0


@dataclass(frozen=True)
class TeamFiles:
    """Where :func:`init_team` put each member's files.

    Attributes:
        secret: the team secret's file (the leader's).
        robot_keys: each follower's key file, by robot id; ``operator_key`` the operator's.
        zenoh_configs: each member's Zenoh config (``leader``, ``operator``, ``robot-<id>``).
        revoked: the revocation list (empty).
    """

    secret: Path
    robot_keys: dict[int, Path]
    operator_key: Path
    zenoh_configs: dict[str, Path]
    revoked: Path


def init_team(out: Path, robots: list[int], team: str = "team", days: int = 30,
              hosts: tuple[str, ...] = (), *, force: bool = False) -> TeamFiles:
    """Make a team's secret, per-robot keys, TLS certificates, Zenoh configs and revocation list
    in ``out`` (layout in the module docstring).

    Args:
        out: the folder (created; refused if it already holds a team secret, unless ``force``:
            a new secret would silently invalidate every key handed out).
        robots: the follower ids (>= 1, distinct).
        team: the team name in the key expressions.
        days: validity of the certificates.
        hosts: host names or addresses the members are reached at (e.g. the leader's), put in
            the certificates besides localhost / 127.0.0.1 (Zenoh checks the name on connect).

    Raises:
        NetworkError: bad robot ids; OutputError: an unwritable folder or an existing team.
    """
    ids = [int(r) for r in robots]
    if not ids or any(r < 1 for r in ids) or len(set(ids)) != len(ids):
        raise NetworkError(f"--robots: distinct follower ids >= 1, got {robots}")
    check_hosts(hosts)
    out = Path(out)
    secret_path = out / "team.key"
    if secret_path.exists() and not force:
        raise OutputError(f"{secret_path}: a team is already set up there (its keys are in use); "
                          "choose another folder or pass --force to replace every key")
    secret = secrets.token_hex(32)
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(secret_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secret + "\n")
        revoked = out / "revoked.txt"
        revoked.write_text("# robot ids whose keys the leader refuses, one a line "
                           "(mrslam leader --revoked)\n")
    except OSError as exc:
        raise OutputError(f"{out}: cannot write the team's files ({exc.strerror or exc})"
                          ) from None
    keys = out / "keys"
    robot_keys = {}
    for r in ids:
        robot_keys[r] = keys / f"robot-{r}.key"
        write_robot_key(robot_keys[r], secret.encode(), r)
    operator = keys / "operator.key"
    write_robot_key(operator, secret.encode(), OPERATOR)
    configs = make_team_tls(out / "tls", ids, team, days, hosts)
    return TeamFiles(secret=secret_path, robot_keys=robot_keys, operator_key=operator,
                     zenoh_configs=configs, revoked=revoked)
