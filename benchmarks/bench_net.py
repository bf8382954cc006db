"""Team messaging on loopback: messages per second between two processes over Zenoh, and the
time from a follower sending a 200-landmark map to the leader's updated global map.

``python benchmarks/bench_net.py`` prints Markdown; ``run()`` returns rows. The other process is
this script with ``--role echo``.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

KEY = b"benchmark-team-key-0123456789abc"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _map_message(n: int, seq: int = 1):  # type: ignore[no-untyped-def]
    from mrslam.align import make_map_pair
    from mrslam.net.schema import MapMessage

    pair = make_map_pair(np.random.default_rng(0), int(0.6 * n), n - int(0.6 * n),
                         n - int(0.6 * n), (40.0, -40.0, 0.1))
    return pair, MapMessage(2, seq, 10.0, 0, pair.map_other, np.zeros(3), np.eye(3) * 1e-3,
                            np.array([10.0, 0.2]))


def echo(endpoint: str) -> None:
    """Republish every message of bench/ping on bench/pong; on bench/burst, send N pose
    messages back-to-back on bench/stream."""
    from mrslam.net.schema import PoseMessage, encode
    from mrslam.net.transport import ZenohTransport

    tr = ZenohTransport(connect=[endpoint])
    stop = threading.Event()

    def on_ping(_k: str, raw: bytes) -> None:
        tr.publish("bench/pong", raw)

    def on_burst(_k: str, raw: bytes) -> None:
        n = int(raw.decode())
        msgs = [encode(PoseMessage(3, i + 1, 0.0, np.zeros(3), np.eye(3)), KEY) for i in range(n)]
        for m in msgs:
            tr.publish("bench/stream", m)

    tr.subscribe("bench/ping", on_ping)
    tr.subscribe("bench/burst", on_burst)
    tr.subscribe("bench/stop", lambda _k, _r: stop.set())
    stop.wait(120)
    tr.close()


def run(n_landmarks: int = 200, burst: int = 20_000, pings: int = 50) -> list[dict[str, object]]:
    from mrslam.align import SelectionConfig, align_maps
    from mrslam.merge import MapMerger
    from mrslam.net.schema import decode, encode
    from mrslam.net.transport import ZenohTransport

    ep = f"tcp/127.0.0.1:{_free_port()}"
    tr = ZenohTransport(listen=[ep])
    proc = subprocess.Popen([sys.executable, str(Path(__file__)), "--role", "echo",
                             "--endpoint", ep])
    rows: list[dict[str, object]] = []
    try:
        pongs: list[tuple[float, bytes]] = []
        got_pong = threading.Event()
        stream: list[bytes] = []
        arrivals: list[float] = []
        done_stream = threading.Event()

        def on_pong(_k: str, raw: bytes) -> None:
            pongs.append((time.perf_counter(), raw))
            got_pong.set()

        def on_stream(_k: str, raw: bytes) -> None:
            decode(raw, KEY)  # the leader validates every message it receives
            stream.append(raw)
            arrivals.append(time.perf_counter())
            if len(stream) >= burst:
                done_stream.set()

        tr.subscribe("bench/pong", on_pong)
        tr.subscribe("bench/stream", on_stream)
        # wait for the echo process to be connected
        small = b"x"
        deadline = time.monotonic() + 30
        while not got_pong.is_set() and time.monotonic() < deadline:
            tr.publish("bench/ping", small)
            got_pong.wait(0.2)
        pair, msg = _map_message(n_landmarks)
        raw_map = encode(msg, KEY)
        for label, payload in (("pose (small)", small), (f"{n_landmarks}-landmark map", raw_map)):
            rtts = []
            for _ in range(pings):
                pongs.clear()
                got_pong.clear()
                t0 = time.perf_counter()
                tr.publish("bench/ping", payload)
                got_pong.wait(5)
                if pongs:
                    rtts.append(pongs[0][0] - t0)
            rows.append({"measure": f"round trip, {label}", "bytes": len(payload),
                         "median_ms": 1e3 * float(np.median(rtts)),
                         "p95_ms": 1e3 * float(np.percentile(rtts, 95))})
        tr.publish("bench/burst", str(burst).encode())
        while not done_stream.wait(2.0):  # until everything arrived or 2 s without news
            if arrivals and time.perf_counter() - arrivals[-1] > 2.0:
                break
        dt = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else float("nan")
        rows.append({"measure": "one-way burst of signed pose messages, decoded and validated "
                     "(first to last arrival)",
                     "bytes": len(stream[0]) if stream else 0,
                     "messages": f"{len(stream)} of {burst}",
                     "messages_per_s": (len(stream) - 1) / dt})
        # leader side of a 200-landmark map: decode + validate, align (Fig. 3), merge
        times = []
        for _ in range(20):
            t1 = time.perf_counter()
            m = decode(raw_map, KEY)
            sel = align_maps(pair.map_self, m.map, None, SelectionConfig())  # type: ignore[union-attr]
            merger = MapMerger(pair.map_self)
            merger.update_follower(m.map, sel.result.T, sel.result.cov)  # type: ignore[union-attr]
            times.append(time.perf_counter() - t1)
        rtt_map = next(r for r in rows if "landmark map" in str(r["measure"]))
        one_way = float(rtt_map["median_ms"]) / 2
        rows.append({"measure": f"leader: decode + align + merge a {n_landmarks}-landmark map",
                     "median_ms": 1e3 * float(np.median(times))})
        rows.append({"measure": f"follower sends {n_landmarks}-landmark map -> leader's global map"
                     " updated (one-way transit + processing)",
                     "median_ms": one_way + 1e3 * float(np.median(times))})
    finally:
        tr.publish("bench/stop", b"1")
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        tr.close()
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--role", default="bench")
    ap.add_argument("--endpoint")
    a = ap.parse_args()
    if a.role == "echo":
        echo(a.endpoint)
    else:
        sys.path.insert(0, str(Path(__file__).parent))
        from bench_fastslam import markdown

        print(markdown(run()))
