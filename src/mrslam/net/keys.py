"""Team keys: one team secret, a key per robot derived from it, sealed replies.

The leader holds the *team secret*. Every robot ``r`` shares with the leader its own *link key*
``k_r = HKDF-SHA256(secret, salt=b"mrslam/team/2", info=b"mrslam/robot/<r>")`` (RFC 5869, via
the ``cryptography`` package); id 0 is the operator (``mrslam map get``). A robot given only
its link key file (``mrslam keys robot --id R``) cannot sign for another robot: the leader checks
every message with the link key of the robot it claims to come from.

Key files: the team secret is the file's stripped bytes (at least 16); a robot key file is one
line ``mrslam-robot-key/1 <id> <64 hex digits>``. Keys never come from the command line.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from mrslam.errors import NetworkError

OPERATOR_ID = 0
#: key files (and $MRSLAM_TEAM_KEY) longer than this are refused before they are read whole
MAX_KEY_BYTES = 4096
ROBOT_KEY_HEADER = "mrslam-robot-key/1"
_SALT = b"mrslam/team/2"


def _hkdf(secret: bytes, info: bytes) -> bytes:
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.kdf.hkdf import HKDF

    out: bytes = HKDF(algorithm=hashes.SHA256(), length=32, salt=_SALT, info=info).derive(secret)
    return out


def derive_robot_key(secret: bytes, robot_id: int) -> bytes:
    """The link key of robot ``robot_id`` (0 = the operator)."""
    return _hkdf(secret, f"mrslam/robot/{int(robot_id)}".encode())


@dataclass(frozen=True)
class TeamSecret:
    """The leader's secret: it derives every robot's link key."""

    secret: bytes
    _cache: dict[int, bytes] = field(default_factory=dict, compare=False, repr=False)

    def link_key(self, robot_id: int) -> bytes | None:
        if robot_id < 0:
            return None
        k = self._cache.get(robot_id)
        if k is None:
            k = self._cache[robot_id] = derive_robot_key(self.secret, robot_id)
        return k

    def state_key(self) -> bytes:
        """The AES-256-GCM key of the leader's state file (:mod:`mrslam.net.state`)."""
        return _hkdf(self.secret, b"mrslam/leader-state/aead")

    def __repr__(self) -> str:  # never print a secret
        return "TeamSecret(<hidden>)"


@dataclass(frozen=True)
class RobotKey:
    """One robot's link key: it speaks for that robot only."""

    robot_id: int
    key: bytes

    def link_key(self, robot_id: int) -> bytes | None:
        return self.key if robot_id == self.robot_id else None

    def __repr__(self) -> str:
        return f"RobotKey({self.robot_id}, <hidden>)"


Keys = TeamSecret | RobotKey


def as_keyring(key: bytes | Keys) -> Keys:
    """Raw bytes are a team secret (the in-process mission and tests use one)."""
    return TeamSecret(bytes(key)) if isinstance(key, bytes | bytearray) else key


def robot_key_text(secret: bytes, robot_id: int) -> str:
    return f"{ROBOT_KEY_HEADER} {int(robot_id)} {derive_robot_key(secret, robot_id).hex()}\n"


def parse_keys(data: bytes, source: str) -> Keys:
    if len(data) > MAX_KEY_BYTES:
        raise NetworkError(f"{source}: longer than {MAX_KEY_BYTES} bytes, not a key")
    text = data.strip()
    if text.startswith(ROBOT_KEY_HEADER.encode()):
        parts = text.decode(errors="replace").split()
        if (len(parts) != 3 or not parts[1].isdigit() or len(parts[2]) != 64
                or any(c not in "0123456789abcdef" for c in parts[2])):
            raise NetworkError(f"{source}: a robot key is '{ROBOT_KEY_HEADER} <id> <64 hex "
                               "digits>'")
        return RobotKey(int(parts[1]), bytes.fromhex(parts[2]))
    if len(text) < 16:
        raise NetworkError(f"{source}: team key: use at least 16 bytes")
    return TeamSecret(text)


def load_keys(path: str | Path | None = None, env: str = "MRSLAM_TEAM_KEY") -> Keys:
    """The keys in the file ``path`` or else in the environment variable ``env``."""
    if path is not None:
        try:
            with open(path, "rb") as fh:  # a bounded read: the path may be a device or a pipe
                data = fh.read(MAX_KEY_BYTES + 1)
        except OSError as exc:
            raise NetworkError(f"team key file {path}: {exc.strerror or exc}") from None
        if len(data) > MAX_KEY_BYTES:
            raise NetworkError(f"team key file {path}: longer than {MAX_KEY_BYTES} bytes, not a "
                               "key file")
        return parse_keys(data, f"team key file {path}")
    value = os.environ.get(env)
    if not value:
        raise NetworkError(f"no team key: set {env} or pass --key-file FILE")
    if len(value) > MAX_KEY_BYTES:
        raise NetworkError(f"${env}: longer than {MAX_KEY_BYTES} bytes, not a key")
    return parse_keys(value.encode(), f"${env}")


def write_robot_key(path: Path, secret: bytes, robot_id: int) -> None:
    """A robot's key file, readable by its owner only (an unwritable place: one
    :class:`~mrslam.errors.OutputError` line naming it)."""
    from mrslam.errors import OutputError

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(robot_key_text(secret, robot_id))
    except OSError as exc:
        raise OutputError(f"--out {path}: cannot write the key file "
                          f"({exc.strerror or exc})") from None


# ------------------------------------------------------------------ sealed reply bodies
def _reply_key(link_key: bytes) -> bytes:
    return _hkdf(link_key, b"mrslam/reply")


def seal(link_key: bytes, plaintext: bytes, request_nonce: bytes) -> bytes:
    """AES-256-GCM with a key derived from the link key, bound to the request's nonce."""
    from cryptography.hazmat.primitives.ciphers.aead import AESGCM

    iv = os.urandom(12)
    return iv + AESGCM(_reply_key(link_key)).encrypt(iv, plaintext, request_nonce)


def unseal(link_key: bytes, sealed: bytes, request_nonce: bytes) -> bytes:
    from cryptography.exceptions import InvalidTag
    from cryptography.hazmat.primitives.ciphers.aead import AESGCM

    try:
        out: bytes = AESGCM(_reply_key(link_key)).decrypt(sealed[:12], sealed[12:],
                                                          request_nonce)
    except (InvalidTag, ValueError):
        raise NetworkError("the reply does not decrypt with this key for this request") from None
    return out
