"""Transports for team messages: in-process (simulations, tests, the default) and Zenoh.

Key expressions per team and robot: ``mrslam/<team>/robot/<id>/map``, ``.../pose``,
``mrslam/<team>/ack/<id>``, and the leader's queryables ``mrslam/<team>/global_map`` and
``mrslam/<team>/mission``. Both transports offer the same interface, so a
leader or a robot runs unchanged on either.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from mrslam.errors import NetworkError

log = logging.getLogger(__name__)

Handler = Callable[[str, bytes], None]
QueryHandler = Callable[[str, bytes], bytes | None]  # (key, request payload) -> reply


def map_key(team: str, robot_id: int) -> str:
    return f"mrslam/{team}/robot/{robot_id}/map"


def pose_key(team: str, robot_id: int) -> str:
    return f"mrslam/{team}/robot/{robot_id}/pose"


def robots_key(team: str) -> str:
    return f"mrslam/{team}/robot/**"


def global_map_key(team: str) -> str:
    return f"mrslam/{team}/global_map"


def mission_key(team: str) -> str:
    return f"mrslam/{team}/mission"


def ack_key(team: str, robot_id: int) -> str:
    return f"mrslam/{team}/ack/{robot_id}"


class Transport(Protocol):
    def publish(self, key: str, payload: bytes) -> None: ...
    def subscribe(self, key_expr: str, handler: Handler) -> None: ...
    def serve(self, key: str, handler: QueryHandler) -> None: ...
    def query(self, key: str, payload: bytes = b"", timeout_s: float = 5.0
              ) -> bytes | None: ...
    def close(self) -> None: ...


def _matches(key_expr: str, key: str) -> bool:
    if key_expr.endswith("/**"):
        return key == key_expr[:-3] or key.startswith(key_expr[:-2])
    return key == key_expr


@dataclass
class InProcessBus:
    """A message bus inside one process; every :class:`InProcessTransport` on it sees it."""

    subscribers: list[tuple[str, Handler]] = field(default_factory=list)
    queryables: dict[str, QueryHandler] = field(default_factory=dict)
    lock: threading.RLock = field(default_factory=threading.RLock)


@dataclass
class InProcessTransport:
    """Synchronous delivery on an :class:`InProcessBus` (a publish returns after delivery)."""

    bus: InProcessBus = field(default_factory=InProcessBus)

    def publish(self, key: str, payload: bytes) -> None:
        with self.bus.lock:
            targets = [h for k, h in self.bus.subscribers if _matches(k, key)]
        for h in targets:
            h(key, bytes(payload))

    def subscribe(self, key_expr: str, handler: Handler) -> None:
        with self.bus.lock:
            self.bus.subscribers.append((key_expr, handler))

    def serve(self, key: str, handler: QueryHandler) -> None:
        with self.bus.lock:
            self.bus.queryables[key] = handler

    def query(self, key: str, payload: bytes = b"", timeout_s: float = 5.0) -> bytes | None:
        with self.bus.lock:
            h = self.bus.queryables.get(key)
        return None if h is None else h(key, bytes(payload))

    def close(self) -> None:
        pass


def check_endpoint(endpoint: str, option: str) -> str:
    """``<proto>/<host>:<port>`` (Zenoh's locator, e.g. ``tcp/127.0.0.1:7447``), checked here
    so that a typo gives one line naming the option, not Zenoh's internals."""
    ok = isinstance(endpoint, str) and len(endpoint) <= 256 and "/" in endpoint
    if ok:
        proto, _, rest = endpoint.partition("/")
        host, _, port = rest.split("#")[0].rpartition(":")
        ok = bool(proto) and bool(host) and port.isdigit() and 0 < int(port) < 65536
    if not ok:
        raise NetworkError(f"{option}: endpoint must look like tcp/127.0.0.1:7447 (a port in "
                           f"1..65535), got {endpoint!r}")
    return endpoint


def is_loopback(endpoint: str) -> bool:
    """The endpoint's host is 127.0.0.0/8, ::1 or localhost."""
    import ipaddress

    host = endpoint.partition("/")[2].split("#")[0].rpartition(":")[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_secure(endpoints: list[str], config_file: str | None, insecure: bool,
                 option: str) -> None:
    """Off loopback, only TLS (``tls/`` or ``quic/`` endpoints with a ``--zenoh-config`` holding
    the team's certificates): a plain TCP link would carry every map in plaintext. ``insecure``
    allows it on request."""
    for e in endpoints:
        proto = e.partition("/")[0]
        if is_loopback(e) or insecure:
            continue
        if proto not in ("tls", "quic"):
            raise NetworkError(
                f"{option} {e}: plain {proto} off loopback would send the maps in plaintext; "
                "use a tls/ endpoint with --zenoh-config from `mrslam team --tls` (mutual TLS "
                "and the leader's access control), or pass --insecure")
        if config_file is None:
            raise NetworkError(f"{option} {e}: a tls/ endpoint needs --zenoh-config with the "
                               "team's certificates (`mrslam team --tls` makes them)")


def zenoh_config(listen: list[str] | None = None, connect: list[str] | None = None,
                 config_file: str | None = None) -> Any:
    """A Zenoh peer config: explicit endpoints, multicast scouting off (and gossip off).

    ``config_file`` (JSON5, Zenoh's own format) is loaded first, so a deployment can add TLS
    (``transport/link/tls/...``) and ``tls/`` endpoints; the endpoints given here override it.
    """
    try:
        import zenoh
    except ImportError:
        raise NetworkError("networked robots need eclipse-zenoh: pip install 'mrslam[net]'"
                           ) from None
    cfg = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(
        [check_endpoint(e, "--listen") for e in (listen or [])]))
    cfg.insert_json5("connect/endpoints", json.dumps(
        [check_endpoint(e, "--connect") for e in (connect or [])]))
    return cfg


class ZenohTransport:
    """Team messages over Zenoh (peer mode, explicit endpoints, no multicast scouting)."""

    def __init__(self, listen: list[str] | None = None, connect: list[str] | None = None,
                 config_file: str | None = None):
        import zenoh

        try:
            self._session = zenoh.open(zenoh_config(listen, connect, config_file))
        except zenoh.ZError as exc:
            raise NetworkError(f"cannot open a Zenoh session ({exc})") from None
        self._keep: list[Any] = []
        self._publishers: dict[str, Any] = {}

    def publish(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self._session.declare_publisher(key)
        pub.put(payload)

    def subscribe(self, key_expr: str, handler: Handler) -> None:
        def cb(sample: Any) -> None:
            try:
                handler(str(sample.key_expr), bytes(sample.payload.to_bytes()))
            except Exception:  # a handler bug must not kill Zenoh's thread silently
                log.exception("handler for %s failed", key_expr)

        self._keep.append(self._session.declare_subscriber(key_expr, cb))

    def serve(self, key: str, handler: QueryHandler) -> None:
        def cb(query: Any) -> None:
            try:
                payload = b"" if query.payload is None else bytes(query.payload.to_bytes())
                data = handler(key, payload)
                if data is not None:
                    query.reply(key, data)
            except Exception:  # a handler bug must not kill Zenoh's thread silently
                log.exception("queryable %s failed", key)

        self._keep.append(self._session.declare_queryable(key, cb))

    def query(self, key: str, payload: bytes = b"", timeout_s: float = 5.0) -> bytes | None:
        for reply in self._session.get(key, payload=payload or None, timeout=timeout_s):
            if reply.ok is not None:
                return bytes(reply.ok.payload.to_bytes())
        return None

    def close(self) -> None:
        for k in self._keep:
            try:
                k.undeclare()
            except Exception:  # pragma: no cover - closing anyway
                pass
        self._session.close()
