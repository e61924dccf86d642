"""The time both ends of the bridge live on.

Station (:mod:`app.bridge.client`), virtual target (:mod:`app.bridge.target`) and fault
relay (:mod:`app.bridge.relay`) read the time, wait on their UDP socket and run periodic
work only through a :class:`Clock`:

- :class:`RealClock` (the default): the monotonic clock, ``select`` and a daemon
  thread per periodic task: the booth, ``tflex target``, the benchmarks;
- :class:`app.bridge.lockstep.Lockstep`: simulated time shared by all ends in one
  thread, the target's plant advanced tick by tick in step with the station's loop,
  over the same real UDP sockets: the tests, whose outcome then no longer depends on how
  busy the machine is.

``sent`` and ``received`` are told of every datagram a party sends and reads (the
lockstep clock waits for datagrams still in the kernel before it lets time go on); the
real clock ignores them.
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Callable
from typing import Protocol

Address = tuple[str, int]


class Periodic(Protocol):
    def cancel(self) -> None:
        """Stop the task (no call starts after this returns)."""


class Clock(Protocol):
    def now(self) -> float:
        """Seconds, monotonic."""

    def ns(self) -> int:
        """Nanoseconds on the clock datagram arrival stamps use (wall clock for the real
        one: the kernel's SO_TIMESTAMPNS is CLOCK_REALTIME)."""

    @property
    def kernel_stamps(self) -> bool:
        """Whether the kernel's receive timestamps are on this clock."""

    @property
    def simulated(self) -> bool:
        """Simulated time: parties do not run threads or loops of their own but
        :meth:`attach` their sockets and run periodic work through :meth:`every`."""

    def wait(self, sock: socket.socket, timeout: float) -> bool:
        """Wait up to ``timeout`` s for ``sock`` to be readable; whether it is."""

    def every(self, period: float, fn: Callable[[], None], name: str) -> Periodic:
        """Call ``fn`` every ``period`` s until cancelled."""

    def attach(self, sock: socket.socket, drain: Callable[[], None]) -> None:
        """On a simulated clock: ``drain`` reads ``sock`` whenever datagrams are waiting."""

    def detach(self, sock: socket.socket) -> None:
        """Undo :meth:`attach` (before the socket closes)."""

    def sent(self, to: Address) -> None:
        """A datagram was sent to ``to``."""

    def received(self, at: Address) -> None:
        """A datagram was read from the socket bound to ``at``."""


class _Thread:
    def __init__(self, period: float, fn: Callable[[], None], name: str) -> None:
        self._stop = threading.Event()
        self._period = period
        self._fn = fn
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            self._fn()

    def cancel(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(1.0)


class RealClock:
    """The machine's clock: real time, real waits, threads."""

    kernel_stamps = True
    simulated = False

    def now(self) -> float:
        return time.monotonic()

    def ns(self) -> int:
        return time.time_ns()

    def wait(self, sock: socket.socket, timeout: float) -> bool:
        try:
            r, _, _ = select.select([sock], [], [], max(0.0, timeout))
        except (OSError, ValueError):
            return False
        return bool(r)

    def every(self, period: float, fn: Callable[[], None], name: str) -> Periodic:
        return _Thread(period, fn, name)

    def attach(self, sock: socket.socket, drain: Callable[[], None]) -> None:
        pass  # a party on the real clock waits on its socket in its own loop

    def detach(self, sock: socket.socket) -> None:
        pass

    def sent(self, to: Address) -> None:
        pass

    def received(self, at: Address) -> None:
        pass


REAL_CLOCK = RealClock()
