"""What authenticating a datagram costs: ``python -m benchmarks.bridge_mac``.

For the robot link's two typical datagrams (a sample batch of 3 samples, 560 B; a
setpoint horizon of 13 points with twist, 1416 B), in microseconds per datagram:

- the MAC alone: HMAC-SHA256-128 over header and payload (what a sender adds), and its
  check (a receiver: the MAC again and a constant-time compare); keyed BLAKE2b beside it,
  the other choice the standard library offers;
- the whole of each end's work: encode + MAC (``StationSession.seal``), and parse + MAC
  check + replay window + decode (``StationSession.open``);
- the floor, measured in the same run: one datagram through loopback UDP, sent and
  received (half an echo's round trip between two sockets in this process), the least
  the link costs per datagram whatever it carries.

Each figure is the median of ``--repeats`` timings of ``--number`` calls. ``--json FILE``
writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import os
import socket
import statistics
import time
from collections.abc import Callable

import numpy as np

from app.bridge import protocol as pr
from app.bridge.auth import DEVELOPMENT_KEY
from app.bridge.kinematic import KinematicPlant
from app.bridge.session import Opened, StationSession, TargetSessions
from benchmarks._common import write_json


def _us(fn: Callable[[], object], number: int, repeats: int) -> float:
    """Median µs per call."""
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for _ in range(number):
            fn()
        runs.append((time.perf_counter_ns() - t0) / number / 1e3)
    return statistics.median(runs)


def _messages() -> dict[str, pr.Message]:
    n = 3
    z = np.zeros((n, 6))
    t = np.arange(n, dtype=np.float64) * 1e-3
    batch = pr.SampleBatchMsg(1.0, 1.0, 7, 1, 1, 3, t, z, z, z, np.zeros(n, np.uint32))
    m = pr.MAX_POINTS_TWIST
    w = np.zeros((m, 6))
    horizon = pr.SetpointHorizonMsg(1.0, 1, 0, 1, np.arange(m, dtype=np.float64) * 1e-3, w, w)
    return {"sample batch": batch, "setpoint horizon": horizon}


PEER = ("127.0.0.1", 1)


def _session() -> tuple[StationSession, TargetSessions]:
    """A station and a target in one session, the handshake done without sockets."""
    station, target = StationSession(DEVELOPMENT_KEY), TargetSessions(DEVELOPMENT_KEY)
    got = target.open(station.hello(0.0), PEER, 0.0)
    assert isinstance(got, Opened) and isinstance(got.message, pr.Hello)
    peer, n_t = target.offer(got.message, PEER, 0.0)
    spec = pr.Spec(KinematicPlant().spec, 7, 0.0, True, got.message.nonce, n_t)
    data = target.seal(spec, peer)
    assert data is not None and isinstance(station.open(data), Opened)
    sealed = station.seal(pr.Heartbeat(0.0))
    assert sealed is not None and isinstance(target.open(sealed[1], PEER, 0.0), Opened)
    return station, target


def _ends(msg: pr.Message, n: int, r: int) -> tuple[float, float]:
    """µs to seal ``msg`` at its sender and to open it at its receiver."""
    station, target = _session()
    if isinstance(msg, pr.SetpointHorizonMsg):  # station -> target

        def seal() -> object:
            return station.seal(msg)

        frames = iter([s[1] for _ in range(n * r) if (s := station.seal(msg)) is not None])

        def open_() -> object:
            return target.open(next(frames), PEER, 0.0)

    else:  # target -> station

        def seal() -> object:
            return target.seal(msg)

        frames = iter([d for _ in range(n * r) if (d := target.seal(msg)) is not None])

        def open_() -> object:
            return station.open(next(frames))

    t_open = _us(open_, n, r)  # first: each opens a datagram sealed once, in order
    return _us(seal, n, r), t_open


def _macs(data: bytes, key: bytes, n: int, r: int) -> tuple[float, float, float]:
    """µs for the HMAC, its check, and keyed BLAKE2b over ``data``'s header and payload."""
    body, tag = data[:-16], data[-16:]

    def mac() -> bytes:
        return hmac.digest(key, body, "sha256")[:16]

    def check() -> bool:
        return hmac.compare_digest(hmac.digest(key, body, "sha256")[:16], tag)

    def blake() -> bytes:
        return hashlib.blake2b(body, key=key, digest_size=16).digest()

    return _us(mac, n, r), _us(check, n, r), _us(blake, n, r)


def _echo_us(size: int, number: int, repeats: int) -> float:
    """One datagram of ``size`` B through loopback UDP: half an echo's round trip."""
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    to_a, to_b = a.getsockname(), b.getsockname()
    payload = os.urandom(size)

    def echo() -> None:
        a.sendto(payload, to_b)
        b.sendto(b.recv(2048), to_a)
        a.recv(2048)

    try:
        return _us(echo, number, repeats) / 2.0
    finally:
        a.close()
        b.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bridge_mac", description=__doc__)
    ap.add_argument("--number", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    a = ap.parse_args(argv)
    n, r = a.number, a.repeats
    key = hashlib.sha256(b"a session key").digest()
    figures: dict[str, object] = {"load_average": os.getloadavg()[0], "cpus": os.cpu_count()}
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; µs per datagram")
    print(
        f"{'':18s} {'size':>6s} {'HMAC':>6s} {'check':>6s} {'BLAKE2b':>8s} "
        f"{'seal':>6s} {'open':>6s} {'UDP floor':>10s}"
    )
    for name, msg in _messages().items():
        data = pr.encode(msg, 5, key, 1)
        mac, check, blake = _macs(data, key, n, r)
        seal, open_ = _ends(msg, n, r)
        floor = _echo_us(len(data), n, r)
        us = {"hmac": mac, "check": check, "blake2b": blake, "seal": seal, "open": open_}
        figures[name] = {"size_b": len(data), "us": us, "udp_floor_us": floor}
        print(
            f"{name:18s} {len(data):5d}B {mac:6.2f} {check:6.2f} {blake:8.2f} "
            f"{seal:6.2f} {open_:6.2f} {floor:10.2f}"
        )
    if a.json:
        write_json(a.json, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
