"""Simulated time for the whole bridge, in one thread, over real UDP on loopback.

:class:`Lockstep` is a :class:`~app.bridge.clock.Clock`. The virtual target, the fault
relay and the station's bridge plant all run on it: the target reads its plant one tick
every ``spec.tick`` of simulated time, the relay delays datagrams in simulated time, and
the station's ``read`` waits for the target's batch while time moves on. Nothing runs
while the station computes, so the station's loop and the target's plant advance in
lockstep, whatever the machine's load: a run is the same run every time.

Time moves only inside :meth:`Lockstep.wait` (the station waiting on its socket) and
:meth:`Lockstep.advance` (the station busy elsewhere, e.g. a long planning step): the
clock runs the scheduled work in time order (ticks, releases, re-sends), and before each
step it lets every attached party read what has been sent to it. The datagrams are real
and go through the kernel; the clock counts what each party sent to each address and
what each read, and waits (in real time, up to ``grace``) for any still on their way, so
that no datagram lands a tick late because the machine is busy.
"""

from __future__ import annotations

import contextlib
import heapq
import select
import socket
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from app.bridge.clock import Address


class LockstepError(RuntimeError):
    """A datagram the lockstep counted as sent did not arrive within the grace time, or
    the parties keep answering each other without time going on."""


class _Task:
    __slots__ = ("alive",)

    def __init__(self) -> None:
        self.alive = True

    def cancel(self) -> None:
        self.alive = False


@dataclass(order=True)
class _Event:
    t: float
    n: int
    fn: Callable[[], None] = field(compare=False)
    task: _Task = field(compare=False)
    period: float = field(compare=False, default=0.0)
    k: int = field(compare=False, default=0)
    t0: float = field(compare=False, default=0.0)


def _name(sock: socket.socket) -> Address:
    h, p = sock.getsockname()[:2]
    return str(h), int(p)


class Lockstep:
    """Simulated time shared by station, target and relay (see the module doc)."""

    kernel_stamps = False
    simulated = True

    def __init__(self, start: float = 0.0, grace: float = 10.0) -> None:
        self._t = start
        self.grace = grace
        """Real seconds a datagram already sent may take to arrive before it is an error."""
        self._heap: list[_Event] = []
        self._n = 0
        self._sent: Counter[Address] = Counter()
        self._got: Counter[Address] = Counter()
        self._parties: dict[Address, tuple[socket.socket, Callable[[], None]]] = {}
        self._running = False

    # ------------------------------------------------------------------ the Clock
    def now(self) -> float:
        return self._t

    def ns(self) -> int:
        return round(self._t * 1e9)

    def sent(self, to: Address) -> None:
        self._sent[to] += 1

    def received(self, at: Address) -> None:
        self._got[at] += 1

    def every(self, period: float, fn: Callable[[], None], name: str = "") -> _Task:
        """``fn`` at ``now + k * period``, k = 1, 2, ... until cancelled."""
        if not period > 0:
            raise ValueError(f"period {period} s")
        task = _Task()
        self._push(_Event(self._t + period, 0, fn, task, period, 1, self._t))
        return task

    def after(self, delay: float, fn: Callable[[], None]) -> _Task:
        """``fn`` once, ``delay`` s from now."""
        task = _Task()
        self._push(_Event(self._t + max(0.0, delay), 0, fn, task))
        return task

    def attach(self, sock: socket.socket, drain: Callable[[], None]) -> None:
        addr = _name(sock)
        self._sent[addr] = self._got[addr] = 0  # a new socket on this address
        self._parties[addr] = (sock, drain)

    def detach(self, sock: socket.socket) -> None:
        with contextlib.suppress(OSError):  # closed already: nothing to detach
            self._parties.pop(_name(sock), None)

    def wait(self, sock: socket.socket, timeout: float) -> bool:
        """Let time run up to ``timeout`` s until ``sock`` is readable."""
        return self._run(self._t + max(0.0, timeout), sock)

    # ----------------------------------------------------------------- for tests
    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of time pass without the station reading (it is busy)."""
        self._run(self._t + seconds, None)

    def in_flight(self, to: Address) -> int:
        """Datagrams counted as sent to ``to`` and not yet read there."""
        return max(0, self._sent[to] - self._got[to])

    # ------------------------------------------------------------------ the engine
    def _push(self, ev: _Event) -> None:
        self._n += 1
        ev.n = self._n
        heapq.heappush(self._heap, ev)

    def _run(self, deadline: float, sock: socket.socket | None) -> bool:
        if self._running:
            raise LockstepError("a party waited on the clock from within scheduled work")
        self._running = True
        try:
            addr = None if sock is None else _name(sock)
            while True:
                self._settle()
                if sock is not None and addr is not None and self._readable(sock, addr):
                    return True
                if not self._heap or self._heap[0].t > deadline:
                    self._t = max(self._t, deadline)
                    return False
                self._fire(heapq.heappop(self._heap))
        finally:
            self._running = False

    def _fire(self, ev: _Event) -> None:
        if not ev.task.alive:
            return
        self._t = max(self._t, ev.t)
        if ev.period:  # next one first: fn may cancel it
            nxt = ev.t0 + (ev.k + 1) * ev.period
            self._push(_Event(nxt, 0, ev.fn, ev.task, ev.period, ev.k + 1, ev.t0))
        ev.fn()

    def _readable(self, sock: socket.socket, addr: Address) -> bool:
        if self.in_flight(addr):
            if not _select(sock, self.grace):
                raise LockstepError(
                    f"{self.in_flight(addr)} datagrams to {addr} not there after {self.grace} s"
                )
            return True
        return _select(sock, 0.0)  # anything not counted (a test's raw socket)

    def _settle(self) -> None:
        """Every attached party reads what was sent to it, until none is waiting."""
        for _ in range(100_000):
            busy = [(a, p) for a, p in self._parties.items() if self.in_flight(a)]
            if not busy:
                return
            for addr, (sock, drain) in busy:
                if not _select(sock, 0.0) and not _select(sock, self.grace):
                    raise LockstepError(
                        f"{self.in_flight(addr)} datagrams to {addr} not there after {self.grace} s"
                    )
                before = self._got[addr]
                drain()
                if self._got[addr] == before:
                    raise LockstepError(f"the party at {addr} reads nothing of what waits")
        raise LockstepError("the parties keep answering each other without time going on")


def _select(sock: socket.socket, timeout: float) -> bool:
    try:
        r, _, _ = select.select([sock], [], [], timeout)
    except (OSError, ValueError):
        return False
    return bool(r)
