"""The leader's persisted state: authenticated (HMAC-SHA256) and validated as strictly as a
network message before a restarted leader resumes from it.

File ``leader_state.json``::

    {"schema": "mrslam.leader_state/2", "hmac": <64 hex digits>, "state": {...}}

``hmac = HMAC-SHA256(state_key, canonical JSON of state)`` (sorted keys, no spaces), with the
state key derived from the team secret (:meth:`mrslam.net.keys.TeamSecret.state_key`). One
changed digit, or a state written for another team, is refused with a one-line error.
"""

from __future__ import annotations

import hashlib
import hmac
import json
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from mrslam.errors import NetworkError
from mrslam.io.results import _jsonable, write_json

SCHEMA = "mrslam.leader_state/2"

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
    mission: Annotated[str, Field(pattern=r"^[0-9a-f]{32}$")]
    last_seq: dict[str, Int]
    done: list[tuple[Int, Int]]
    digests: list[tuple[Int, Int, Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]]]
    entries: dict[str, StateEntry]
    records: list[dict[str, Any]]
    pending: list[str]
    rejected: dict[str, Int]
    accepted: Int

    @field_validator("last_seq", "entries")
    @classmethod
    def _robot_ids(cls, v: dict[str, Any]) -> dict[str, Any]:
        for k in v:
            if not k.isdigit():
                raise ValueError(f"key {k!r} is not a robot id")
        return v


class _File(_Strict):
    schema_: Literal["mrslam.leader_state/2"] = Field(alias="schema")
    hmac: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    state: dict[str, Any]


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _tag(key: bytes, state: Any) -> str:
    return hmac.new(key, b"mrslam/leader_state/2" + _canonical(state), hashlib.sha256).hexdigest()


def write_state(path: Path, state: dict[str, Any], key: bytes) -> None:
    """Atomic, authenticated state file."""
    clean = _jsonable(state)
    write_json(path, {"schema": SCHEMA, "hmac": _tag(key, clean), "state": clean})


def _one_line(exc: ValidationError, prefix: str = "") -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"])
    return f"field '{prefix}{loc}': {err['msg']}"


def read_state(path: Path, key: bytes) -> LeaderState:
    """The state in ``path``, or :class:`NetworkError` naming the problem in one line."""
    def refuse(why: str) -> NetworkError:
        return NetworkError(f"{path}: refusing to resume from the leader state: {why} (remove "
                            "the file or run with --no-resume to start a new mission)")

    try:
        text = path.read_text()
    except OSError as exc:
        raise refuse(f"cannot read it ({exc.strerror or exc})") from None
    try:
        f = _File.model_validate_json(text)
    except ValidationError as exc:
        raise refuse(_one_line(exc)) from None
    try:
        ok = hmac.compare_digest(f.hmac, _tag(key, f.state))
    except ValueError:  # NaN or infinity somewhere: not written by us
        ok = False
    if not ok:
        raise refuse("its HMAC does not match (the file was edited, or written with another "
                     "team key)")
    try:
        return LeaderState.model_validate_json(_canonical(f.state))
    except ValidationError as exc:
        raise refuse(_one_line(exc, "state.")) from None
