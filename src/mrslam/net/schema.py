"""Team messages: a versioned, documented, authenticated wire format.

Every message on the wire is a MessagePack map, the *envelope*::

    {"v": 1, "sender": <int robot id>, "seq": <int, strictly increasing per sender>,
     "payload": <bytes>, "tag": <32 bytes HMAC-SHA256>}

``tag = HMAC-SHA256(team_key, b"mrslam/1" | sender (8 bytes LE) | seq (8 bytes LE) | payload)``.
The payload is itself a MessagePack map ``{"type": <str>, "time_s": <float>, ...}``; arrays are
``{"dtype": "<f8" | "<i8", "shape": [...], "data": <bytes, little-endian, C order>}``.

Message types (schema version 1):

- ``"map"`` (follower -> leader at a rendezvous, section III.B): ``rendezvous`` (int, the
  follower's rendezvous counter), ``map`` {``ids`` i8 (N,), ``means`` f8 (N, 2) [m], ``covs`` f8
  (N, 2, 2) [m^2], ``signatures`` f8 (N, 2) [m], ``counts`` i8 (N,)}, ``pose`` f8 (3,) and
  ``pose_cov`` f8 (3, 3) in the follower's frame, ``z_other_self`` f8 (2,) (range [m], bearing
  [rad]) of the leader.
- ``"pose"`` (any robot, heartbeat): ``pose`` f8 (3,), ``pose_cov`` f8 (3, 3).
- ``"ack"`` (leader -> follower): ``robot`` (int), ``done`` (list of the follower's rendezvous
  counters the leader has merged); followers resend un-acknowledged map messages.
- The leader's queryable answers with an envelope whose payload is the global map as JSON
  (schema ``mrslam.global_map/1``, the ``global_map.json`` format), tagged like any message.

Decoding checks everything (version, types, shapes, dtypes, finite values, positive-definite
covariances, sizes, the tag) and raises :class:`BadMessage` with a reason code and a readable
message; it never lets a NumPy or MessagePack error escape.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam.errors import InputError, NetworkError
from mrslam.maps import LandmarkMap

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 16 * 2**20
MAX_LANDMARKS = 100_000
_TAG_DOMAIN = b"mrslam/1"

FloatArray = NDArray[np.float64]


class BadMessage(NetworkError):
    """A message was rejected. ``reason`` is a short code used for counting."""

    def __init__(self, reason: str, message: str):
        super().__init__(f"{reason}: {message}")
        self.reason = reason


@dataclass(frozen=True, eq=False)
class MapMessage:
    """A follower's rendezvous message (see the module docstring)."""

    sender: int
    seq: int
    time_s: float
    rendezvous: int
    map: LandmarkMap
    pose: FloatArray
    pose_cov: FloatArray
    z_other_self: FloatArray

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MapMessage):
            return NotImplemented
        return (self.sender == other.sender and self.seq == other.seq
                and self.time_s == other.time_s and self.rendezvous == other.rendezvous
                and self.map == other.map and np.array_equal(self.pose, other.pose)
                and np.array_equal(self.pose_cov, other.pose_cov)
                and np.array_equal(self.z_other_self, other.z_other_self))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class PoseMessage:
    sender: int
    seq: int
    time_s: float
    pose: FloatArray
    pose_cov: FloatArray

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PoseMessage):
            return NotImplemented
        return (self.sender == other.sender and self.seq == other.seq
                and self.time_s == other.time_s and np.array_equal(self.pose, other.pose)
                and np.array_equal(self.pose_cov, other.pose_cov))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class AckMessage:
    """Leader -> follower: the follower's rendezvous the leader has merged."""

    sender: int
    seq: int
    time_s: float
    robot: int
    done: tuple[int, ...]


Message = MapMessage | PoseMessage | AckMessage


def _msgpack() -> Any:
    try:
        import msgpack
    except ImportError:  # pragma: no cover - declared dependency of the net extra
        raise NetworkError("team messages need msgpack, a dependency of mrslam: "
                           "pip install msgpack") from None
    return msgpack


# ------------------------------------------------------------------------ arrays
def _arr(a: NDArray[Any], dtype: str) -> dict[str, Any]:
    x = np.ascontiguousarray(a, dtype=np.dtype(dtype))
    return {"dtype": dtype, "shape": list(x.shape), "data": x.tobytes()}


def _unarr(obj: Any, field: str, dtype: str, shape: tuple[int | None, ...]) -> NDArray[Any]:
    if not isinstance(obj, dict) or set(obj) != {"dtype", "shape", "data"}:
        raise BadMessage("bad_field", f"{field}: expected an array object")
    if obj["dtype"] != dtype:
        raise BadMessage("bad_dtype", f"{field}: dtype {obj['dtype']!r}, expected {dtype!r}")
    sh = obj["shape"]
    if (not isinstance(sh, list) or len(sh) != len(shape)
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in sh)):
        raise BadMessage("bad_shape", f"{field}: shape {sh!r}, expected {len(shape)} dims")
    for got, want in zip(sh, shape, strict=True):
        if want is not None and got != want:
            raise BadMessage("bad_shape", f"{field}: shape {sh}, expected {list(shape)}")
    data = obj["data"]
    itemsize = np.dtype(dtype).itemsize
    if not isinstance(data, bytes) or len(data) != itemsize * math.prod(sh):
        raise BadMessage("bad_shape", f"{field}: {len(data) if isinstance(data, bytes) else '?'} "
                         f"bytes do not fit shape {sh}")
    out = np.frombuffer(data, dtype=np.dtype(dtype)).reshape(sh).copy()
    if out.dtype.kind == "f" and not np.all(np.isfinite(out)):
        raise BadMessage("not_finite", f"{field}: NaN or infinite values")
    return out


def _pd(covs: FloatArray, field: str) -> None:
    sym = np.allclose(covs, np.swapaxes(covs, -1, -2), rtol=1e-9, atol=1e-12)
    if not sym:
        raise BadMessage("not_pd", f"{field}: not symmetric")
    try:
        np.linalg.cholesky(covs)
    except np.linalg.LinAlgError:
        raise BadMessage("not_pd", f"{field}: not positive definite") from None


def _pose_fields(body: dict[str, Any]) -> tuple[FloatArray, FloatArray]:
    pose = _unarr(body.get("pose"), "pose", "<f8", (3,))
    cov = _unarr(body.get("pose_cov"), "pose_cov", "<f8", (3, 3))
    # a pose covariance may be singular (a robot at its exactly known start): PSD is enough
    if not np.allclose(cov, cov.T, atol=1e-12) or np.min(np.linalg.eigvalsh(cov)) < -1e-9:
        raise BadMessage("not_pd", "pose_cov: not symmetric positive semi-definite")
    return pose, cov


# ------------------------------------------------------------------------ encode
def _payload(msg: Message) -> dict[str, Any]:
    if isinstance(msg, MapMessage):
        m = msg.map
        return {"type": "map", "time_s": float(msg.time_s), "rendezvous": int(msg.rendezvous),
                "robot_id": int(m.robot_id),
                "map": {"ids": _arr(m.ids, "<i8"), "means": _arr(m.means, "<f8"),
                        "covs": _arr(m.covs, "<f8"), "signatures": _arr(m.signatures, "<f8"),
                        "counts": _arr(m.counts, "<i8")},
                "pose": _arr(msg.pose, "<f8"), "pose_cov": _arr(msg.pose_cov, "<f8"),
                "z_other_self": _arr(msg.z_other_self, "<f8")}
    if isinstance(msg, AckMessage):
        return {"type": "ack", "time_s": float(msg.time_s), "robot": int(msg.robot),
                "done": [int(k) for k in msg.done]}
    return {"type": "pose", "time_s": float(msg.time_s), "pose": _arr(msg.pose, "<f8"),
            "pose_cov": _arr(msg.pose_cov, "<f8")}


def compute_tag(key: bytes, sender: int, seq: int, payload: bytes) -> bytes:
    head = _TAG_DOMAIN + struct.pack("<qq", sender, seq)
    return hmac.new(key, head + payload, hashlib.sha256).digest()


def encode(msg: Message, key: bytes) -> bytes:
    """The wire bytes of ``msg``, authenticated with the team ``key``."""
    mp = _msgpack()
    payload = mp.packb(_payload(msg), use_bin_type=True)
    env = {"v": SCHEMA_VERSION, "sender": int(msg.sender), "seq": int(msg.seq),
           "payload": payload, "tag": compute_tag(key, int(msg.sender), int(msg.seq), payload)}
    out: bytes = mp.packb(env, use_bin_type=True)
    return out


# ------------------------------------------------------------------------ decode
def _int(v: Any, field: str, minimum: int = 0) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < minimum or v >= 2**62:
        raise BadMessage("bad_field", f"{field}: expected an integer >= {minimum}, got {v!r}")
    return v


def decode(raw: bytes, key: bytes) -> Message:
    """Parse, authenticate and validate a message; :class:`BadMessage` says why not."""
    mp = _msgpack()
    if not isinstance(raw, bytes | bytearray | memoryview):
        raise BadMessage("bad_encoding", "not bytes")
    if len(raw) > MAX_MESSAGE_BYTES:
        raise BadMessage("oversized", f"{len(raw)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        env = mp.unpackb(bytes(raw), raw=False, strict_map_key=True,
                         max_bin_len=MAX_MESSAGE_BYTES, max_str_len=1024,
                         max_array_len=10_000, max_map_len=64)
    except Exception as exc:  # msgpack raises many types on garbage
        raise BadMessage("bad_encoding", f"not a MessagePack envelope ({type(exc).__name__})"
                         ) from None
    if not isinstance(env, dict) or set(env) != {"v", "sender", "seq", "payload", "tag"}:
        raise BadMessage("bad_envelope", "envelope must have exactly v, sender, seq, payload, tag")
    if env["v"] != SCHEMA_VERSION:
        raise BadMessage("bad_version", f"schema version {env['v']!r}, expected {SCHEMA_VERSION}")
    sender = _int(env["sender"], "sender", 1)
    seq = _int(env["seq"], "seq", 0)
    payload, tag = env["payload"], env["tag"]
    if not isinstance(payload, bytes) or not isinstance(tag, bytes):
        raise BadMessage("bad_envelope", "payload and tag must be bytes")
    if not hmac.compare_digest(tag, compute_tag(key, sender, seq, payload)):
        raise BadMessage("bad_tag", f"authentication failed for sender {sender} seq {seq}")
    try:
        body = mp.unpackb(payload, raw=False, strict_map_key=True,
                          max_bin_len=MAX_MESSAGE_BYTES, max_str_len=1024,
                          max_array_len=10_000, max_map_len=64)
    except Exception as exc:
        raise BadMessage("bad_encoding", f"payload is not MessagePack ({type(exc).__name__})"
                         ) from None
    if not isinstance(body, dict):
        raise BadMessage("bad_payload", "payload must be a map")
    t = body.get("time_s")
    if not isinstance(t, float | int) or isinstance(t, bool) or not math.isfinite(t) or t < 0:
        raise BadMessage("bad_field", f"time_s: expected a finite time >= 0, got {t!r}")
    kind = body.get("type")
    if kind == "ack":
        done = body.get("done")
        if (set(body) != {"type", "time_s", "robot", "done"} or not isinstance(done, list)
                or len(done) > 10_000):
            raise BadMessage("bad_payload", "ack message fields: type, time_s, robot, done")
        return AckMessage(sender, seq, float(t), _int(body["robot"], "robot", 1),
                          tuple(_int(k, "done[]") for k in done))
    if kind == "pose":
        if set(body) != {"type", "time_s", "pose", "pose_cov"}:
            raise BadMessage("bad_payload", "pose message fields: type, time_s, pose, pose_cov")
        pose, cov = _pose_fields(body)
        return PoseMessage(sender, seq, float(t), pose, cov)
    if kind != "map":
        raise BadMessage("bad_type", f"unknown message type {kind!r}")
    want = {"type", "time_s", "rendezvous", "robot_id", "map", "pose", "pose_cov", "z_other_self"}
    if set(body) != want:
        raise BadMessage("bad_payload", f"map message fields: {sorted(want)}")
    if _int(body["robot_id"], "robot_id", 1) != sender:
        raise BadMessage("bad_field", "robot_id differs from the sender")
    mb = body["map"]
    if not isinstance(mb, dict) or set(mb) != {"ids", "means", "covs", "signatures", "counts"}:
        raise BadMessage("bad_payload", "map: fields ids, means, covs, signatures, counts")
    ids = _unarr(mb["ids"], "map.ids", "<i8", (None,))
    n = ids.shape[0]
    if n > MAX_LANDMARKS:
        raise BadMessage("oversized", f"map: {n} landmarks > {MAX_LANDMARKS}")
    means = _unarr(mb["means"], "map.means", "<f8", (n, 2))
    covs = _unarr(mb["covs"], "map.covs", "<f8", (n, 2, 2))
    sigs = _unarr(mb["signatures"], "map.signatures", "<f8", (n, 2))
    counts = _unarr(mb["counts"], "map.counts", "<i8", (n,))
    if n:
        _pd(covs, "map.covs")
    if len(np.unique(ids)) != n:
        raise BadMessage("bad_field", "map.ids: ids must be unique")
    if np.any(counts < 0):
        raise BadMessage("bad_field", "map.counts: negative count")
    pose, cov = _pose_fields(body)
    z = _unarr(body["z_other_self"], "z_other_self", "<f8", (2,))
    if z[0] < 0:
        raise BadMessage("bad_field", "z_other_self: negative range")
    try:
        lm = LandmarkMap(ids=ids, means=means, covs=covs, signatures=sigs, counts=counts,
                         robot_id=sender)
    except InputError as exc:
        raise BadMessage("bad_map", str(exc)) from None
    return MapMessage(sender, seq, float(t), _int(body["rendezvous"], "rendezvous"), lm, pose,
                      cov, z)


def team_key(path: str | None = None, env: str = "MRSLAM_TEAM_KEY") -> bytes:
    """The team key: from the file ``path`` (its stripped bytes) or the environment variable.

    Never from the command line, where other users could read it.
    """
    import os
    from pathlib import Path

    if path is not None:
        try:
            key = Path(path).read_bytes().strip()
        except OSError as exc:
            raise NetworkError(f"team key file {path}: {exc.strerror or exc}") from None
    else:
        value = os.environ.get(env)
        if not value:
            raise NetworkError(f"no team key: set {env} or pass --key-file FILE")
        key = value.encode()
    if len(key) < 16:
        raise NetworkError("team key: use at least 16 bytes")
    return key
