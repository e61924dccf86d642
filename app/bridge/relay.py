"""A fault-injecting UDP relay between station and target, for tests and benchmarks.

The station talks to the relay's address as if it were the target; the relay forwards
to the target from its own socket and back to the station (the address that sent to
it first, or last after 0.5 s of silence). Each direction has its own
:class:`LinkFaults`: loss, fixed delay and jitter, reordering (some datagrams held
back), duplicates, injected garbage, corrupted bytes (MAC failures), a rewritten protocol
version, and copies sent from a third socket (foreign address). The
randomness is a seeded ``random.Random``; the pending queue is bounded; the relay stops
by itself after ``lifetime`` seconds or ``idle_timeout`` without traffic.

``python -m app.bridge.relay --target HOST:PORT --loss 0.05 --delay 0.002`` runs one.
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import random
import select
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass

from app.bridge.clock import REAL_CLOCK, Clock, Periodic
from app.bridge.protocol import MAGIC, MAX_DATAGRAM, VERSION
from app.realtime import request_fifo


@dataclass(frozen=True, slots=True)
class LinkFaults:
    """Faults of one direction; probabilities per datagram, times in s."""

    loss: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    reorder: float = 0.0
    reorder_delay: float = 0.003
    duplicate: float = 0.0
    garbage: float = 0.0
    corrupt: float = 0.0
    wrong_version: float = 0.0
    foreign: float = 0.0

    def __post_init__(self) -> None:
        values = dataclasses.asdict(self)
        for name in ("loss", "reorder", "duplicate", "garbage", "corrupt", "wrong_version"):
            p = values[name]
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"relay {name} = {p}: a probability in [0, 1]")
        if not 0.0 <= self.foreign <= 1.0:
            raise ValueError(f"relay foreign = {self.foreign}: a probability in [0, 1]")
        for name in ("delay", "jitter", "reorder_delay"):
            v = values[name]
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"relay {name} = {v} s: in [0, 1] s")


@dataclass(frozen=True, slots=True)
class RelayConfig:
    to_target: LinkFaults = LinkFaults()
    to_station: LinkFaults = LinkFaults()
    seed: int = 0
    max_pending: int = 4096
    lifetime: float = 120.0
    idle_timeout: float = 10.0
    station_silence: float = 0.5
    """s a station must be silent before another address becomes the station."""


@dataclass(frozen=True, slots=True)
class RelayStats:
    forwarded: int
    dropped: int
    delayed: int
    reordered: int
    duplicated: int
    garbage: int
    corrupted: int
    wrong_version: int
    foreign: int
    overflow: int
    ignored: int


def _wrong_version(data: bytes) -> bytes:
    """The same datagram with another protocol version (its MAC no longer fits, but a
    receiver sees the version first)."""
    if len(data) < 8 or data[:4] != MAGIC:
        return data
    return data[:4] + struct.pack("<H", VERSION + 1) + data[6:]


class FaultRelay:
    """Relays between a station and ``target``, injecting ``config``'s faults."""

    def __init__(
        self,
        target: tuple[str, int],
        listen: tuple[str, int] = ("127.0.0.1", 0),
        config: RelayConfig | None = None,
        clock: Clock = REAL_CLOCK,
        record: bool = False,
    ) -> None:
        self.config = config or RelayConfig()
        self._clock = clock
        self._task: Periodic | None = None
        self.captured: list[tuple[str, bytes]] | None = [] if record else None
        """With ``record``: every datagram relayed, as ("t", to the target) or ("s", to
        the station), before any fault: what someone on the wire could record."""
        self._last_rx = -1.0
        self.target = (socket.gethostbyname(target[0]), int(target[1]))
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(listen)
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.bind((listen[0], 0))
        self._third = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._third.bind((listen[0], 0))
        for s in (self._front, self._back, self._third):
            s.setblocking(False)
        self._names = {s: _name(s) for s in (self._front, self._back, self._third)}
        self._faults = {"t": self.config.to_target, "s": self.config.to_station}
        self._rng = random.Random(self.config.seed)
        self._station: tuple[str, int] | None = None
        self._station_rx = 0.0
        self._heap: list[tuple[float, int, socket.socket, bytes, tuple[str, int]]] = []
        self._n = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._c = dict.fromkeys([f.name for f in dataclasses.fields(RelayStats)], 0)

    @property
    def address(self) -> tuple[str, int]:
        h, p = self._front.getsockname()[:2]
        return str(h), int(p)

    def set_faults(
        self, to_target: LinkFaults | None = None, to_station: LinkFaults | None = None
    ) -> None:
        """Change the faults mid-run (e.g. a phase of wrong-version datagrams)."""
        if to_target is not None:
            self._faults["t"] = to_target
        if to_station is not None:
            self._faults["s"] = to_station

    def stats(self) -> RelayStats:
        return RelayStats(**self._c)

    def start(self) -> FaultRelay:
        """Relay in a daemon thread, or on a simulated clock: datagrams forwarded as
        they arrive, delayed ones released every 0.5 ms of its time."""
        if self._clock.simulated:
            if self._task is None:
                self._clock.attach(self._front, lambda: self._drain(self._front))
                self._clock.attach(self._back, lambda: self._drain(self._back))
                self._task = self._clock.every(
                    0.0005, lambda: self._release(self._clock.now()), "fault-relay"
                )
        elif self._thread is None:
            self._thread = threading.Thread(target=self.run, name="fault-relay", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._task is not None:
            self._task.cancel()
            for s in (self._front, self._back):
                self._clock.detach(s)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        for s in (self._front, self._back, self._third):
            s.close()

    def __enter__(self) -> FaultRelay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def run(self) -> None:
        cfg = self.config
        t_end = time.monotonic() + cfg.lifetime
        last_rx = time.monotonic()
        socks = [self._front, self._back]
        while not self._stop.is_set():
            now = time.monotonic()
            if now > t_end or now - last_rx > cfg.idle_timeout:
                return
            self._release(now)
            wait = 0.05 if not self._heap else max(0.0, self._heap[0][0] - now)
            try:
                r, _, _ = select.select(socks, [], [], min(wait, 0.05))
            except (OSError, ValueError):
                return
            for s in r:
                self._drain(s)
            last_rx = max(last_rx, self._last_rx)

    def _drain(self, s: socket.socket) -> None:
        """Relay what waits on ``s`` (at most 64 datagrams)."""
        for _ in range(64):
            try:
                data, addr = s.recvfrom(MAX_DATAGRAM + 64)
            except OSError:  # nothing waiting (BlockingIOError), interrupted, closed
                break
            self._clock.received(self._names[s])
            self._last_rx = now = self._clock.now()
            self._on(s, data, (str(addr[0]), int(addr[1])), now)

    def _on(self, s: socket.socket, data: bytes, addr: tuple[str, int], now: float) -> None:
        if s is self._front:
            if self._station is None or now - self._station_rx > self.config.station_silence:
                self._station = addr  # the first station, or a new one after silence
            if addr != self._station:
                self._c["ignored"] += 1
                return
            self._station_rx = now
            if self.captured is not None:
                self.captured.append(("t", data))
            self._relay(data, "t", self._back, self.target, now)
        else:
            if addr != self.target or self._station is None:
                self._c["ignored"] += 1
                return
            if self.captured is not None:
                self.captured.append(("s", data))
            self._relay(data, "s", self._front, self._station, now)

    def inject(self, to: str, data: bytes) -> None:
        """Send ``data`` to the target (``to`` "t", from the address the target knows as
        the station's) or to the station ("s", from the address it knows as the
        target's): a datagram forged or replayed on the wire with its peer's source."""
        if to == "t":
            self._send(self._back, data, self.target)
        elif self._station is not None:
            self._send(self._front, data, self._station)

    def _relay(
        self, data: bytes, way: str, out: socket.socket, dest: tuple[str, int], now: float
    ) -> None:
        f, r, c = self._faults[way], self._rng, self._c
        if r.random() < f.loss:
            c["dropped"] += 1
            return
        if r.random() < f.wrong_version:
            data = _wrong_version(data)
            c["wrong_version"] += 1
        if r.random() < f.corrupt and data:
            i = r.randrange(len(data))
            data = data[:i] + bytes([data[i] ^ (1 << r.randrange(8))]) + data[i + 1 :]
            c["corrupted"] += 1
        delay = f.delay + (r.uniform(0.0, f.jitter) if f.jitter else 0.0)
        if r.random() < f.reorder:
            delay += f.reorder_delay
            c["reordered"] += 1
        if delay > 0:
            c["delayed"] += 1
        self._schedule(now + delay, out, data, dest)
        if r.random() < f.duplicate:
            c["duplicated"] += 1
            self._schedule(now + delay + 0.0002, out, data, dest)
        if r.random() < f.garbage:
            c["garbage"] += 1
            junk = bytes(r.randrange(256) for _ in range(r.randrange(1, 200)))
            if r.random() < 0.5:
                junk = MAGIC + struct.pack("<H", VERSION) + junk  # plausible header, bad rest
            self._schedule(now + delay, out, junk, dest)
        if r.random() < f.foreign:
            c["foreign"] += 1
            self._schedule(now + delay, self._third, data, dest)

    def _schedule(self, at: float, out: socket.socket, data: bytes, dest: tuple[str, int]) -> None:
        if at <= self._clock.now() and not self._heap:
            self._send(out, data, dest)
            return
        if len(self._heap) >= self.config.max_pending:
            self._c["overflow"] += 1
            return
        self._n += 1
        heapq.heappush(self._heap, (at, self._n, out, data, dest))

    def _release(self, now: float) -> None:
        while self._heap and self._heap[0][0] <= now:
            _, _, out, data, dest = heapq.heappop(self._heap)
            self._send(out, data, dest)

    def _send(self, out: socket.socket, data: bytes, dest: tuple[str, int]) -> None:
        try:
            out.sendto(data, dest)
        except OSError:
            self._c["overflow"] += 1
            return
        self._clock.sent(dest)
        self._c["forwarded"] += 1


def _name(s: socket.socket) -> tuple[str, int]:
    h, p = s.getsockname()[:2]
    return str(h), int(p)


def _hostport(s: str) -> tuple[str, int]:
    host, _, port = s.rpartition(":")
    if not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{s!r}: expected HOST:PORT")
    return host, int(port)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.bridge.relay", description=__doc__)
    ap.add_argument("--target", type=_hostport, required=True)
    ap.add_argument("--listen", type=_hostport, default=("127.0.0.1", 0))
    for name in ("loss", "delay", "jitter", "reorder", "duplicate", "garbage", "corrupt"):
        ap.add_argument(f"--{name}", type=float, default=0.0)
    ap.add_argument("--wrong-version", type=float, default=0.0)
    defaults = RelayConfig()
    ap.add_argument("--seed", type=int, default=defaults.seed)
    ap.add_argument("--lifetime", type=float, default=defaults.lifetime, help="s before it stops")
    ap.add_argument(
        "--idle", type=float, default=defaults.idle_timeout, help="s without traffic: it stops"
    )
    ap.add_argument("--realtime-priority", type=int, default=None, help="SCHED_FIFO priority")
    a = ap.parse_args(argv)
    if a.realtime_priority:
        request_fifo(a.realtime_priority, reset_on_fork=True)
    try:
        lf = LinkFaults(
            loss=a.loss,
            delay=a.delay,
            jitter=a.jitter,
            reorder=a.reorder,
            duplicate=a.duplicate,
            garbage=a.garbage,
            corrupt=a.corrupt,
            wrong_version=a.wrong_version,
        )
    except ValueError as e:
        ap.error(str(e))
    cfg = RelayConfig(lf, lf, a.seed, lifetime=a.lifetime, idle_timeout=a.idle)
    relay = FaultRelay(a.target, a.listen, cfg)
    h, p = relay.address
    print(f"relay: udp://{h}:{p} -> {a.target[0]}:{a.target[1]}", file=sys.stderr, flush=True)
    try:
        relay.run()
    except KeyboardInterrupt:
        pass
    finally:
        print(f"relay: {relay.stats()}", file=sys.stderr, flush=True)
        relay.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
