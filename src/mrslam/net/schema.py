"""Team messages: a versioned, documented, authenticated wire format bound to one mission.

Every message on the wire is a MessagePack map, the *envelope* (schema version 2)::

    {"v": 2, "kind": <str>, "sender": <int>, "link": <int>, "mission": <16 bytes or b"">,
     "seq": <int>, "sent_at": <float, Unix time [s]>, "payload": <bytes>, "tag": <32 bytes>}

``tag = HMAC-SHA256(k_link, b"mrslam/2" | msgpack([kind, sender, link, mission, seq, sent_at])
| payload)`` where ``k_link`` is the link key of robot ``link`` (:mod:`mrslam.net.keys`): a
follower's messages (``map``, ``pose``, ``query``) have ``sender == link``; the leader's
(``ack``, ``reply``) are signed with the recipient's link key (``link`` = the recipient). The
``mission`` is the leader's random mission id (a nonce of 16 bytes, announced in reply to a
``query`` for ``"mission"``); a message of another mission, or with ``sent_at`` outside the
freshness window, is refused. Checks run cheapest first: size, envelope, key, tag, mission,
freshness, and only then the payload.

The payload is a MessagePack map ``{"type": <kind>, "time_s": <float, mission clock>, ...}``;
arrays are ``{"dtype": "<f8" | "<i8", "shape": [...], "data": <bytes, little-endian, C order>}``.

- ``"map"`` (follower -> leader at a rendezvous, section III.B): ``rendezvous`` (int, the
  follower's rendezvous counter; the map's identity is (sender, rendezvous), deduplicated by the
  digest of the payload), ``map`` {``ids`` i8 (N,), ``means`` f8 (N, 2) [m], ``covs`` f8
  (N, 2, 2) [m^2], ``signatures`` f8 (N, 2) [m], ``counts`` i8 (N,), optionally
  ``shape_covs`` f8 (N, 2, 2) [m^2] (the gauge-free covariances)}, ``pose`` f8 (3,) and
  ``pose_cov`` f8 (3, 3) in the follower's frame, ``z_other_self`` f8 (2,) (range [m], bearing
  [rad]) of the leader, or nil for a map sent on a timer (no encounter).
- ``"pose"`` (any robot, heartbeat): ``pose`` f8 (3,), ``pose_cov`` f8 (3, 3); ``seq`` strictly
  increasing per sender (heartbeats only: maps never shadow them).
- ``"ack"`` (leader -> follower): ``robot`` (int), ``done`` (list of the follower's rendezvous
  counters the leader has merged); followers resend un-acknowledged map messages.
- ``"query"`` (robot or operator -> leader): ``what`` (``"mission"`` | ``"global_map"``),
  ``nonce`` (16 bytes); ``"reply"`` (leader -> the querier): ``what``, ``nonce`` (the
  request's), ``body`` (AES-GCM sealed with the querier's link key, bound to the nonce: the
  mission id, or the global map as JSON, schema ``mrslam.global_map/1``).

Decoding checks everything (version, types, shapes, dtypes, finite values within the physical
limits of :mod:`mrslam.limits`, positive-definite covariances, sizes, the tag) and raises
:class:`BadMessage` with a reason code and a readable
message; it never lets a NumPy or MessagePack error escape.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam import limits
from mrslam.arrays import FloatArray
from mrslam.errors import InputError, NetworkError
from mrslam.maps import LandmarkMap
from mrslam.net.keys import Keys, TeamSecret, as_keyring, load_keys

SCHEMA_VERSION = 2
MAX_MESSAGE_BYTES = 16 * 2**20
MAX_LANDMARKS = limits.LANDMARKS
MISSION_BYTES = 16
NONCE_BYTES = 16
#: messages whose ``sent_at`` is further than this from the receiver's clock are refused
FRESHNESS_S = 120.0
_TAG_DOMAIN = b"mrslam/2"
KINDS = ("map", "pose", "ack", "query", "reply")
FOLLOWER_KINDS = ("map", "pose", "query")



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
    #: None: a map sent on a timer, with no encounter (a real-data source's periodic map)
    z_other_self: FloatArray | None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MapMessage):
            return NotImplemented
        return (self.sender == other.sender and self.seq == other.seq
                and self.time_s == other.time_s and self.rendezvous == other.rendezvous
                and self.map == other.map and np.array_equal(self.pose, other.pose)
                and np.array_equal(self.pose_cov, other.pose_cov)
                and ((self.z_other_self is None) == (other.z_other_self is None))
                and (self.z_other_self is None or other.z_other_self is None
                     or np.array_equal(self.z_other_self, other.z_other_self)))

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


@dataclass(frozen=True)
class QueryMessage:
    """A request to the leader (``what``: ``"mission"`` or ``"global_map"``)."""

    sender: int
    seq: int
    time_s: float
    what: str
    nonce: bytes


@dataclass(frozen=True)
class ReplyMessage:
    """The leader's answer to the query with ``nonce``; ``body`` is sealed for ``robot``."""

    sender: int
    seq: int
    time_s: float
    robot: int
    what: str
    nonce: bytes
    body: bytes


Message = MapMessage | PoseMessage | AckMessage | QueryMessage | ReplyMessage


@dataclass(frozen=True)
class Envelope:
    """An authenticated envelope whose payload is not parsed yet."""

    kind: str
    sender: int
    link: int
    mission: bytes
    seq: int
    sent_at: float
    payload: bytes
    #: the verified tag: unique per message, so an exact copy is recognised by it
    tag: bytes = b""


def _msgpack() -> Any:
    try:
        import msgpack
    except ImportError:  # pragma: no cover - a base dependency of mrslam
        raise NetworkError("team messages need msgpack: pip install msgpack") from None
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


def _bounded(values: Any, quantity: str, field: str) -> None:
    """The physical limits (:mod:`mrslam.limits`): finite is not enough."""
    why = limits.violation(values, quantity)
    if why is not None:
        raise BadMessage("out_of_bounds", f"{field}: {why}")


def _pose_fields(body: dict[str, Any]) -> tuple[FloatArray, FloatArray]:
    pose = _unarr(body.get("pose"), "pose", "<f8", (3,))
    cov = _unarr(body.get("pose_cov"), "pose_cov", "<f8", (3, 3))
    _bounded(pose[:2], "coordinate", "pose")
    _bounded(pose[2], "angle", "pose")
    # a pose covariance may be singular (a robot at its exactly known start): PSD is enough
    if not np.allclose(cov, cov.T, atol=1e-12) or np.min(np.linalg.eigvalsh(cov)) < -1e-9:
        raise BadMessage("not_pd", "pose_cov: not symmetric positive semi-definite")
    why = limits.covariance_violation(cov)
    if why is not None:
        raise BadMessage("out_of_bounds", f"pose_cov: {why}")
    return pose, cov


# ------------------------------------------------------------------------ encode
def _payload(msg: Message) -> dict[str, Any]:
    if isinstance(msg, MapMessage):
        m = msg.map
        return {"type": "map", "time_s": float(msg.time_s), "rendezvous": int(msg.rendezvous),
                "robot_id": int(m.robot_id),
                "map": {"ids": _arr(m.ids, "<i8"), "means": _arr(m.means, "<f8"),
                        "covs": _arr(m.covs, "<f8"), "signatures": _arr(m.signatures, "<f8"),
                        "counts": _arr(m.counts, "<i8"),
                        **({} if m.shape_covs is None else
                           {"shape_covs": _arr(m.shape_covs, "<f8")})},
                "pose": _arr(msg.pose, "<f8"), "pose_cov": _arr(msg.pose_cov, "<f8"),
                "z_other_self": (None if msg.z_other_self is None
                                 else _arr(msg.z_other_self, "<f8"))}
    if isinstance(msg, AckMessage):
        return {"type": "ack", "time_s": float(msg.time_s), "robot": int(msg.robot),
                "done": [int(k) for k in msg.done]}
    if isinstance(msg, QueryMessage):
        return {"type": "query", "time_s": float(msg.time_s), "what": msg.what,
                "nonce": bytes(msg.nonce)}
    if isinstance(msg, ReplyMessage):
        return {"type": "reply", "time_s": float(msg.time_s), "robot": int(msg.robot),
                "what": msg.what, "nonce": bytes(msg.nonce), "body": bytes(msg.body)}
    return {"type": "pose", "time_s": float(msg.time_s), "pose": _arr(msg.pose, "<f8"),
            "pose_cov": _arr(msg.pose_cov, "<f8")}


def _kind(msg: Message) -> str:
    return {MapMessage: "map", PoseMessage: "pose", AckMessage: "ack", QueryMessage: "query",
            ReplyMessage: "reply"}[type(msg)]


def compute_tag(key: bytes, kind: str, sender: int, link: int, mission: bytes, seq: int,
                sent_at: float, payload: bytes) -> bytes:
    head = _msgpack().packb([kind, sender, link, mission, seq, sent_at], use_bin_type=True)
    return hmac.new(key, _TAG_DOMAIN + head + payload, hashlib.sha256).digest()


def map_digest(msg: MapMessage) -> str:
    """SHA-256 (hex) of a map message's content (not its sequence number or envelope): equal
    for every resend of one rendezvous, so the leader deduplicates by it."""
    body = _payload(msg)
    packed: bytes = _msgpack().packb(body, use_bin_type=True)
    return hashlib.sha256(packed).hexdigest()


def encode(msg: Message, key: bytes | Keys, mission: bytes = b"", link: int | None = None,
           sent_at: float | None = None) -> bytes:
    """The wire bytes of ``msg`` for ``mission``, signed with the link key of ``link`` (by
    default the sender's: a follower speaks for itself; an ack or reply, the recipient's)."""
    mp = _msgpack()
    if link is None:
        link = msg.robot if isinstance(msg, AckMessage | ReplyMessage) else msg.sender
    link = int(link)
    k = as_keyring(key).link_key(link)
    if k is None:
        raise NetworkError(f"this key cannot sign for robot {link}")
    sent_at = time.time() if sent_at is None else float(sent_at)
    kind = _kind(msg)
    payload = mp.packb(_payload(msg), use_bin_type=True)
    env = {"v": SCHEMA_VERSION, "kind": kind, "sender": int(msg.sender), "link": link,
           "mission": bytes(mission), "seq": int(msg.seq), "sent_at": sent_at,
           "payload": payload,
           "tag": compute_tag(k, kind, int(msg.sender), link, bytes(mission), int(msg.seq),
                              sent_at, payload)}
    out: bytes = mp.packb(env, use_bin_type=True)
    return out


# ------------------------------------------------------------------------ decode
def _int(v: Any, field: str, minimum: int = 0) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < minimum or v >= 2**62:
        raise BadMessage("bad_field", f"{field}: expected an integer >= {minimum}, got {v!r}")
    return v


_ENVELOPE = {"v", "kind", "sender", "link", "mission", "seq", "sent_at", "payload", "tag"}


def authenticate(raw: bytes, key: bytes | Keys, mission: bytes | None = None,
                 now: float | None = None, window_s: float = FRESHNESS_S) -> Envelope:
    """The cheap checks, before any work on the payload: size, envelope, a key for the link,
    the tag, then (if given) the ``mission`` and freshness against the clock ``now``."""
    mp = _msgpack()
    if not isinstance(raw, bytes | bytearray | memoryview):
        raise BadMessage("bad_encoding", "not bytes")
    if len(raw) > MAX_MESSAGE_BYTES:
        raise BadMessage("oversized", f"{len(raw)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        env = mp.unpackb(bytes(raw), raw=False, strict_map_key=True,
                         max_bin_len=MAX_MESSAGE_BYTES, max_str_len=64,
                         max_array_len=16, max_map_len=16)
    except Exception as exc:  # msgpack raises many types on garbage
        raise BadMessage("bad_encoding", f"not a MessagePack envelope ({type(exc).__name__})"
                         ) from None
    if not isinstance(env, dict) or set(env) != _ENVELOPE:
        if isinstance(env, dict) and "v" in env and env["v"] != SCHEMA_VERSION:
            raise BadMessage("bad_version", f"schema version {env['v']!r}, "
                             f"expected {SCHEMA_VERSION}")
        raise BadMessage("bad_envelope", f"envelope must have exactly {sorted(_ENVELOPE)}")
    if env["v"] != SCHEMA_VERSION:
        raise BadMessage("bad_version", f"schema version {env['v']!r}, expected {SCHEMA_VERSION}")
    kind = env["kind"]
    if kind not in KINDS:
        raise BadMessage("bad_type", f"unknown message kind {kind!r}")
    sender = _int(env["sender"], "sender", 0)
    link = _int(env["link"], "link", 0)
    seq = _int(env["seq"], "seq", 0)
    payload, tag, env_mission, sent_at = env["payload"], env["tag"], env["mission"], env["sent_at"]
    if (not isinstance(payload, bytes) or not isinstance(tag, bytes)
            or not isinstance(env_mission, bytes) or len(env_mission) not in (0, MISSION_BYTES)):
        raise BadMessage("bad_envelope", "payload, tag and mission must be bytes")
    if not isinstance(sent_at, float) or not math.isfinite(sent_at):
        raise BadMessage("bad_envelope", "sent_at must be a finite float")
    if kind in FOLLOWER_KINDS and sender != link:
        raise BadMessage("forged_sender", f"a {kind} message from {sender} signed for {link}")
    k = as_keyring(key).link_key(link)
    if k is None:
        raise BadMessage("unknown_sender", f"no key for robot {link}")
    if not hmac.compare_digest(tag, compute_tag(k, kind, sender, link, env_mission, seq, sent_at,
                                                payload)):
        raise BadMessage("bad_tag", f"authentication failed for sender {sender} seq {seq}")
    if mission is not None and env_mission != mission:
        raise BadMessage("wrong_mission", f"robot {link}: a message of mission "
                         f"{env_mission.hex() or '(none)'}, not {mission.hex()}")
    if now is not None and abs(now - sent_at) > window_s:
        raise BadMessage("stale", f"robot {link}: sent {now - sent_at:+.0f} s ago, outside the "
                         f"{window_s:g} s freshness window")
    return Envelope(kind, sender, link, env_mission, seq, sent_at, payload, tag)


def decode(raw: bytes, key: bytes | Keys, mission: bytes | None = None,
           now: float | None = None, window_s: float = FRESHNESS_S) -> Message:
    """Parse, authenticate and validate a message; :class:`BadMessage` says why not."""
    return open_envelope(authenticate(raw, key, mission, now, window_s))


def _nonce(v: Any) -> bytes:
    if not isinstance(v, bytes) or len(v) != NONCE_BYTES:
        raise BadMessage("bad_field", f"nonce: expected {NONCE_BYTES} bytes")
    return v


def open_envelope(env: Envelope) -> Message:
    """Parse and validate an authenticated envelope's payload."""
    mp = _msgpack()
    sender, seq, payload = env.sender, env.seq, env.payload
    try:
        body = mp.unpackb(payload, raw=False, strict_map_key=True,
                          max_bin_len=MAX_MESSAGE_BYTES, max_str_len=1024,
                          max_array_len=10_000, max_map_len=64)
    except Exception as exc:
        raise BadMessage("bad_encoding", f"payload is not MessagePack ({type(exc).__name__})"
                         ) from None
    if not isinstance(body, dict):
        raise BadMessage("bad_payload", "payload must be a map")
    if body.get("type") != env.kind:
        raise BadMessage("bad_type", f"payload type {body.get('type')!r} in a {env.kind!r} "
                         "envelope")
    t = body.get("time_s")
    if (not isinstance(t, float | int) or isinstance(t, bool) or not math.isfinite(t) or t < 0
            or t > limits.TIME_S):
        raise BadMessage("bad_field", f"time_s: expected a finite time in [0, "
                         f"{limits.TIME_S:g}] s, got {t!r}")
    kind = body.get("type")
    if kind == "query":
        what = body.get("what")
        if set(body) != {"type", "time_s", "what", "nonce"} or what not in ("mission",
                                                                            "global_map"):
            raise BadMessage("bad_payload", "query fields: type, time_s, what, nonce")
        return QueryMessage(sender, seq, float(t), what, _nonce(body["nonce"]))
    if kind == "reply":
        what, rbody = body.get("what"), body.get("body")
        if (set(body) != {"type", "time_s", "robot", "what", "nonce", "body"}
                or what not in ("mission", "global_map") or not isinstance(rbody, bytes)):
            raise BadMessage("bad_payload", "reply fields: type, time_s, robot, what, nonce, body")
        robot = _int(body["robot"], "robot", 0)
        if robot != env.link:
            raise BadMessage("bad_field", "reply robot differs from the link")
        return ReplyMessage(sender, seq, float(t), robot, what, _nonce(body["nonce"]), rbody)
    if kind == "ack":
        done = body.get("done")
        if (set(body) != {"type", "time_s", "robot", "done"} or not isinstance(done, list)
                or len(done) > 10_000):
            raise BadMessage("bad_payload", "ack message fields: type, time_s, robot, done")
        if _int(body["robot"], "robot", 1) != env.link:
            raise BadMessage("bad_field", "ack robot differs from the link")
        return AckMessage(sender, seq, float(t), _int(body["robot"], "robot", 1),
                          tuple(_int(k, "done[]") for k in done))
    if kind == "pose":
        if set(body) != {"type", "time_s", "pose", "pose_cov"}:
            raise BadMessage("bad_payload", "pose message fields: type, time_s, pose, pose_cov")
        pose, cov = _pose_fields(body)
        return PoseMessage(sender, seq, float(t), pose, cov)
    if kind != "map":
        raise BadMessage("bad_type", f"unknown message type {kind!r}")
    return _map_message(sender, seq, float(t), body)


def _landmark_map(mb: object, sender: int) -> LandmarkMap:
    """A map message's ``map`` field, decoded and checked (shapes, bounds, covariances, ids)."""
    fields = {"ids", "means", "covs", "signatures", "counts"}
    if not isinstance(mb, dict) or not fields <= set(mb) <= fields | {"shape_covs"}:
        raise BadMessage("bad_payload", "map: fields ids, means, covs, signatures, counts "
                                        "(and optionally shape_covs)")
    shape = mb["ids"].get("shape") if isinstance(mb["ids"], dict) else None
    if (isinstance(shape, list) and len(shape) == 1 and isinstance(shape[0], int)
            and shape[0] > MAX_LANDMARKS):  # before any array is decoded
        raise BadMessage("oversized", f"map.ids: {shape[0]} landmarks > {MAX_LANDMARKS}")
    ids = _unarr(mb["ids"], "map.ids", "<i8", (None,))
    n = ids.shape[0]
    means = _unarr(mb["means"], "map.means", "<f8", (n, 2))
    covs = _unarr(mb["covs"], "map.covs", "<f8", (n, 2, 2))
    sigs = _unarr(mb["signatures"], "map.signatures", "<f8", (n, 2))
    counts = _unarr(mb["counts"], "map.counts", "<i8", (n,))
    shape_covs = (_unarr(mb["shape_covs"], "map.shape_covs", "<f8", (n, 2, 2))
                  if "shape_covs" in mb else None)
    _bounded(means, "coordinate", "map.means")
    _bounded(sigs, "signature", "map.signatures")
    _bounded(counts, "count", "map.counts")
    if n:
        _pd(covs, "map.covs")
        if shape_covs is not None:
            _pd(shape_covs, "map.shape_covs")
    why = limits.covariance_violation(covs, landmark=True)
    if why is None and shape_covs is not None:
        why = limits.covariance_violation(shape_covs, landmark=True)
    if why is not None:
        raise BadMessage("out_of_bounds", f"map.covs: {why}")
    if len(np.unique(ids)) != n:
        raise BadMessage("bad_field", "map.ids: ids must be unique")
    if np.any(counts < 0):
        raise BadMessage("bad_field", "map.counts: negative count")
    try:
        return LandmarkMap(ids=ids, means=means, covs=covs, signatures=sigs, counts=counts,
                           robot_id=sender, shape_covs=shape_covs)
    except InputError as exc:
        raise BadMessage("bad_map", str(exc)) from None


def _map_message(sender: int, seq: int, t: float, body: dict[str, object]) -> MapMessage:
    """A map message's body, checked field by field (:func:`_landmark_map` for its map)."""
    want = {"type", "time_s", "rendezvous", "robot_id", "map", "pose", "pose_cov", "z_other_self"}
    if set(body) != want:
        raise BadMessage("bad_payload", f"map message fields: {sorted(want)}")
    if _int(body["robot_id"], "robot_id", 1) != sender:
        raise BadMessage("bad_field", "robot_id differs from the sender")
    lm = _landmark_map(body["map"], sender)
    pose, cov = _pose_fields(body)
    z = None
    if body["z_other_self"] is not None:
        z = _unarr(body["z_other_self"], "z_other_self", "<f8", (2,))
        if z[0] < 0:
            raise BadMessage("bad_field", "z_other_self: negative range")
        _bounded(z[0], "range", "z_other_self")
        _bounded(z[1], "angle", "z_other_self")
    return MapMessage(sender, seq, t, _int(body["rendezvous"], "rendezvous"), lm, pose, cov, z)


def team_key(path: str | None = None, env: str = "MRSLAM_TEAM_KEY") -> bytes:
    """The team secret from the file ``path`` or the environment variable (never the command
    line, where other users could read it); see :func:`mrslam.net.keys.load_keys`."""
    keys = load_keys(path, env)
    if not isinstance(keys, TeamSecret):
        raise NetworkError("this needs the team secret, not one robot's key")
    return keys.secret
