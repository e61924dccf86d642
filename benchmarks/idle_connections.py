"""The operator against 2,000 idle connections: is Stop still served, and how fast.

    python -m benchmarks.idle_connections [--idle 2000] [--requests 60] [--nofile 1024]

Starts the station, logs the operator in, then opens ``--idle`` connections that send
nothing (each one the server closes is opened again at once, so that that many stay
open or pending), and meanwhile times the operator's Arm / Stop / Reset, each on a new
connection as a tablet's browser may open one. Prints the operator's latency and
failures beside the floor (the same requests with no idle connection), the connections
the server closed, and its open connections; then how long ``--slow`` connections that
send their header a byte a second stay open. ``--nofile`` runs the server with that
file-descriptor limit, as a service unit without ``LimitNOFILE`` would (1024); the
default is the unit's 65536 (or this machine's hard limit, if lower). ``--json FILE``
writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import contextlib
import http.client
import resource
import socket
import threading
import time

from benchmarks._common import latency, write_json
from benchmarks._station import HOST, RunningStation, station, summary

ACTIONS = ("arm", "stop", "reset")


def operator(st: RunningStation, token: str, n: int) -> tuple[list[float], int]:
    times: list[float] = []
    failures = 0
    for k in range(n):
        t0 = time.perf_counter()
        try:
            c = http.client.HTTPConnection(HOST, st.port, timeout=10)
            bearer = {"authorization": f"Bearer {token}"}
            c.request("POST", f"/api/{ACTIONS[k % 3]}", headers=bearer)
            ok = c.getresponse().status in (200, 409)  # 409: not allowed in that state
            c.close()
        except OSError:
            ok = False
        times.append((time.perf_counter() - t0) * 1e3)
        failures += not ok
        time.sleep(0.05)
    return times, failures


class Idlers:
    """``n`` connections that send nothing, reopened when the server closes one."""

    def __init__(self, port: int, n: int) -> None:
        self.port, self.n = port, n
        self.socks: list[socket.socket] = []
        self.reopened = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._keep, daemon=True)

    def _open(self) -> socket.socket:
        s = socket.socket()
        s.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            s.connect((HOST, self.port))
        return s

    def _keep(self) -> None:
        self.socks = [self._open() for _ in range(self.n)]
        while not self.stop.wait(0.2):
            for i, s in enumerate(self.socks):
                try:
                    if s.recv(1) == b"":
                        raise ConnectionResetError
                except BlockingIOError:
                    continue  # still open, nothing said
                except OSError:
                    pass
                s.close()
                self.socks[i] = self._open()
                self.reopened += 1

    def __enter__(self) -> Idlers:
        self.thread.start()
        time.sleep(2.0)
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=10)
        for s in self.socks:
            s.close()


def slow_headers(port: int, n: int, cap_s: float = 30.0) -> list[float]:
    """``n`` connections sending a request header a byte a second: seconds until the
    server closes each (``cap_s`` for one still open then)."""
    socks = [socket.create_connection((HOST, port)) for _ in range(n)]
    for s in socks:
        s.setblocking(False)
    header = b"GET /api/status HTTP/1.1\r\nhost: station\r\nx-slow: " + b"a" * 100
    t0 = time.monotonic()
    closed: dict[int, float] = {}
    k = 0
    while len(closed) < n and time.monotonic() - t0 < cap_s:
        for i, s in enumerate(socks):
            if i in closed:
                continue
            try:
                if s.recv(1) == b"":
                    raise ConnectionResetError
            except BlockingIOError:
                try:
                    s.send(header[k % len(header) : k % len(header) + 1])
                    continue
                except OSError:
                    pass
            except OSError:
                pass
            closed[i] = time.monotonic() - t0
        k += 1
        time.sleep(1.0)
    for s in socks:
        s.close()
    return [closed.get(i, cap_s) for i in range(n)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--idle", type=int, default=2000)
    ap.add_argument("--requests", type=int, default=60)
    ap.add_argument("--nofile", type=int, default=65536)
    ap.add_argument("--slow", type=int, default=20, help="slow-header connections")
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    nofile = min(args.nofile, resource.getrlimit(resource.RLIMIT_NOFILE)[1])
    figures: dict[str, object] = {"idle": args.idle, "server_fd_limit": nofile}
    with station(nofile=nofile) as st:
        token = st.login()
        floor, floor_failed = operator(st, token, args.requests)
        print(f"floor: no idle connections: {summary(floor)}, {floor_failed} failed")
        figures["floor"] = latency(floor) | {"failed": floor_failed}
        with Idlers(st.port, args.idle) as idlers:
            times, failed = operator(st, token, args.requests)
            try:
                _, info = st.request("/api/info")
            except OSError as exc:  # a station out of descriptors answers nobody
                info = {"http": f"GET /api/info failed: {exc}"}
        print(
            f"{args.idle} idle connections (server fd limit {nofile}): operator "
            f"Arm/Stop/Reset {summary(times)}, {failed} of {len(times)} failed; "
            f"idle ones closed by the server and reopened: {idlers.reopened}; "
            f"server's connections then: {info.get('http')}"
        )
        figures["operator"] = latency(times) | {"failed": failed, "of": len(times)}
        figures |= {"idle_reopened": idlers.reopened, "server_connections": info.get("http")}
        if args.slow:
            ages = sorted(slow_headers(st.port, args.slow))
            print(
                f"{args.slow} connections sending a header a byte a second: closed after "
                f"{ages[0]:.0f} to {ages[-1]:.0f} s (request timeout 10 s; 30 s: still open)"
            )
            figures["slow_headers_closed_s"] = {"n": args.slow, "min": ages[0], "max": ages[-1]}
    if args.json:
        write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
