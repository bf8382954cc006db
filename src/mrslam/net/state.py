"""The leader's persisted state: encrypted and authenticated (AES-256-GCM) with a key derived
from the team secret, and validated as strictly as a network message before a restarted leader
resumes from it.

File ``leader_state.bin`` (:data:`STATE_FILE`)::

    b"mrslam.leader_state/4\\n" | iv (12 bytes) | AES-256-GCM(state_key, iv, state JSON)

with the header as associated data; ``state_key = HKDF-SHA256(team secret,
info=b"mrslam/leader-state/aead")`` (:meth:`mrslam.net.keys.TeamSecret.state_key`). Without the
team secret the file reads as noise (it holds every merged follower map, so the global map is
unreadable at rest without the key); one changed byte, a truncated file, or a state written
for another team is refused with a one-line error, and so is a file above
:data:`MAX_STATE_BYTES` (before it is read).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from mrslam.errors import NetworkError
from mrslam.io.results import _jsonable, atomic_write_bytes

STATE_FILE = "leader_state.bin"
HEADER = b"mrslam.leader_state/4\n"
IV_BYTES = 12
#: larger state files are refused before reading (a leader's state is a few follower maps)
MAX_STATE_BYTES = 256 * 2**20

Int = Annotated[int, Field(strict=True, ge=0, lt=2**62)]
Float = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class StateEntry(_Strict):
    rendezvous: Int
    map: dict[str, Any]
    T: tuple[Float, Float, Float]
    cov_T: tuple[tuple[Float, Float, Float], tuple[Float, Float, Float],
                 tuple[Float, Float, Float]] | None


class LeaderState(_Strict):
    leader_id: Int
    #: SHA-256 of the scenario the state belongs to (:func:`scenario_digest`), its team name and
    #: robots: a leader resumes only its own mission's state
    scenario: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    team: Annotated[str, Field(max_length=200)]
    robots: list[Int]
    mission: Annotated[str, Field(pattern=r"^[0-9a-f]{32}$")]
    last_seq: dict[str, Int]
    done: list[tuple[Int, Int]]
    digests: list[tuple[Int, Int, Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]]]
    entries: dict[str, StateEntry]
    records: list[dict[str, Any]]
    pending: list[str]
    rejected: dict[str, Int]
    accepted: Int
    quarantined: list[tuple[Int, Int, Annotated[str, Field(max_length=1000)]]]

    @field_validator("last_seq", "entries")
    @classmethod
    def _robot_ids(cls, v: dict[str, Any]) -> dict[str, Any]:
        for k in v:
            if not k.isdigit() or len(k) > 18:
                raise ValueError(f"key {k!r} is not a robot id")
        return v


def scenario_digest(config: BaseModel, source: str | None = None) -> str:
    """SHA-256 (hex) of a scenario's settings as canonical JSON (with ``source``, the data a
    real-data mission reads, when given): equal for the same mission (seed included) in every
    process, different for any other."""
    import hashlib

    dump = config.model_dump(mode="json")
    return hashlib.sha256(_canonical(dump if source is None else {"settings": dump,
                                                                  "source": source})).hexdigest()


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def seal_state(state: dict[str, Any], key: bytes) -> bytes:
    """The file's bytes for ``state``."""
    from cryptography.hazmat.primitives.ciphers.aead import AESGCM

    iv = os.urandom(IV_BYTES)
    return HEADER + iv + AESGCM(key).encrypt(iv, _canonical(_jsonable(state)), HEADER)


def write_state(path: Path, state: dict[str, Any], key: bytes) -> None:
    """Atomic, encrypted and authenticated state file."""
    atomic_write_bytes(path, seal_state(state, key))


def _one_line(exc: ValidationError, prefix: str = "") -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"])
    return f"field '{prefix}{loc}': {err['msg']}"


def read_state(path: Path, key: bytes) -> LeaderState:
    """The state in ``path``, or :class:`NetworkError` naming the problem in one line."""
    from cryptography.exceptions import InvalidTag
    from cryptography.hazmat.primitives.ciphers.aead import AESGCM

    def refuse(why: str) -> NetworkError:
        return NetworkError(f"{path}: refusing to resume from the leader state: {why} (remove "
                            "the file or run with --no-resume to start a new mission)")

    try:
        with open(path, "rb") as fh:  # a bounded read, whatever the file claims to be
            data = fh.read(MAX_STATE_BYTES + 1)
    except OSError as exc:
        raise refuse(f"cannot read it ({exc.strerror or exc})") from None
    if len(data) > MAX_STATE_BYTES:
        raise refuse(f"larger than the limit of {MAX_STATE_BYTES} bytes")
    if not data.startswith(HEADER):
        raise refuse(f"not a sealed leader state (it must start with {HEADER[:-1].decode()!r})")
    body = data[len(HEADER):]
    if len(body) < IV_BYTES + 16:
        raise refuse("truncated")
    try:
        text = AESGCM(key).decrypt(body[:IV_BYTES], body[IV_BYTES:], HEADER)
    except InvalidTag:
        raise refuse("it does not decrypt with this team key (the file was edited, truncated, "
                     "or written with another team key)") from None
    try:
        return LeaderState.model_validate_json(text)
    except ValidationError as exc:
        raise refuse(_one_line(exc, "state.")) from None
