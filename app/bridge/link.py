"""Link accounting at the station's end of the bridge (pure bookkeeping: the caller owns
the socket and the clock, and hands in the times).

- :class:`LinkCounters`: every count of the link, one field each (BridgeStats shows them);
- :class:`LinkAccount`: the counters, plus what needs memory between datagrams: the
  departure of each datagram sent (a batch's ``ack_seq`` gives the round trip), loss and
  reordering of the target's datagrams (how far each moved the replay window on), runs
  of dropped datagrams (warnings), the batches' interarrival jitter, the response times
  from a sample's arrival to the next setpoint's departure.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from app.bridge.auth import DropRun
from app.bridge.session import Dropped, DropReason, Opened
from app.plant import Fault, FloatArray

SENT_REMEMBERED = 512
"""Departures kept for round trips: a batch acknowledges one of the last few sent."""


@dataclass(slots=True)
class LinkCounters:
    """The station's counts of its link to the target (since it opened it)."""

    garbage: int = 0
    wrong_version: int = 0
    unauthenticated: int = 0
    duplicates: int = 0
    replayed: int = 0
    foreign: int = 0
    """The six reasons a datagram is dropped (app.bridge.session.DROPS)."""
    datagrams_in: int = 0
    datagrams_out: int = 0
    samples_in: int = 0
    expected: int = 0
    """The target's datagrams in its sessions, as far as their sequence numbers show."""
    received: int = 0
    reordered: int = 0
    stale: int = 0
    """Samples not newer than the last delivered (the target's repeats, reordered)."""
    missing: int = 0
    """Samples never delivered (gaps in sample time that no repeat filled)."""
    overflow: int = 0
    restarts: int = 0
    watchdog_trips: int = 0
    setpoint_datagrams: int = 0
    commands_sent: int = 0
    target_errors: int = 0

    @property
    def lost(self) -> int:
        """The target's datagrams that never arrived."""
        return max(0, self.expected - self.received)

    def drop(self, reason: DropReason) -> None:
        """One datagram more dropped for ``reason``."""
        if reason == "garbage":
            self.garbage += 1
        elif reason == "wrong_version":
            self.wrong_version += 1
        elif reason == "unauthenticated":
            self.unauthenticated += 1
        elif reason == "duplicates":
            self.duplicates += 1
        elif reason == "replayed":
            self.replayed += 1
        else:
            self.foreign += 1


class LinkAccount:
    """The station's accounting of its link: counts, round trips, jitter, response times.

    Thread-safe only where two threads meet: the response times (the loop adds them, a
    reader of the statistics copies them)."""

    def __init__(self) -> None:
        self.counters = LinkCounters()
        self._sent_ns: dict[int, int] = {}
        self._sent_order: deque[int] = deque()
        self._bad_run = DropRun()
        self._version_run = DropRun()
        self._wrong_version = 0
        self._prev_arrival: tuple[int, float] | None = None
        self.jitter = 0.0
        """Interarrival jitter of sample batches (s), RFC 3550 sec. 6.4.1."""
        self.latency: float | None = None
        self.rtt_min: float | None = None
        self.stall_max = 0.0
        self._lock = threading.Lock()
        self._responses: deque[float] = deque(maxlen=20_000)

    # ------------------------------------------------------------------ sending

    def sent(self, seq: int, ns: int) -> None:
        """A datagram in the session left with sequence number ``seq`` at ``ns``."""
        self.counters.datagrams_out += 1
        self._sent_ns[seq] = ns
        self._sent_order.append(seq)
        if len(self._sent_order) > SENT_REMEMBERED:
            self._sent_ns.pop(self._sent_order.popleft(), None)

    def new_session(self) -> None:
        """A new session numbers its datagrams anew: forget the old one's."""
        self._sent_ns.clear()
        self._sent_order.clear()
        self._prev_arrival = None

    # ---------------------------------------------------------------- receiving

    def dropped(self, d: Dropped, now: float) -> None:
        """Counted, and changes nothing else; a run of them is a warning."""
        self.counters.drop(d.reason)
        if d.reason == "wrong_version":
            self._version_run.note(now)
            self._wrong_version = d.version
        elif d.reason in ("garbage", "unauthenticated", "replayed"):
            self._bad_run.note(now)

    def opened(self, got: Opened) -> None:
        """An accepted datagram of the target's: how far the replay window moved on is
        how many were sent; what arrives older is reordered."""
        c = self.counters
        c.received += 1
        if got.advance > 0:
            c.expected += got.advance
        else:
            c.reordered += 1

    def batch_arrived(self, arrival: int, target_time: float) -> None:
        """An in-order batch stamped ``target_time`` arrived at ``arrival`` (ns): the
        jitter, against the previous one's."""
        if self._prev_arrival is not None:
            a0, t0 = self._prev_arrival
            dev = (arrival - a0) * 1e-9 - (target_time - t0)
            self.jitter += (abs(dev) - self.jitter) / 16.0
        self._prev_arrival = (arrival, target_time)

    def restarted(self) -> None:
        """The target's clock started again: no interarrival across it."""
        self._prev_arrival = None

    def acknowledged(self, ack_seq: int, arrival: int, target_time: float, ack_time: float) -> None:
        """A batch acknowledged our datagram ``ack_seq`` (held by the target from
        ``ack_time`` to ``target_time``): the round trip, less that hold (NTP-style)."""
        sent = self._sent_ns.pop(ack_seq, None)
        if sent is None:
            return
        rtt = (arrival - sent) * 1e-9 - (target_time - ack_time)
        if rtt >= 0:
            self.latency = rtt / 2.0
            self.rtt_min = rtt if self.rtt_min is None else min(self.rtt_min, rtt)

    def faults(self, now: float) -> list[Fault]:
        """The link's warnings now: runs of datagrams in another protocol version, or
        failing authentication (a datagram changes no state unread)."""
        out: list[Fault] = []
        if self._version_run.active(now):
            out.append(
                Fault(
                    "bridge.version",
                    f"{self._version_run.in_window(now)} datagrams in protocol version "
                    f"{self._wrong_version} from the target's address in the last second, "
                    "ignored",
                    "warning",
                )
            )
        if self._bad_run.active(now):
            out.append(
                Fault(
                    "link.unauthenticated",
                    f"{self._bad_run.in_window(now)} datagrams from the target's address "
                    "failed authentication or were replayed in the last second, ignored",
                    "warning",
                )
            )
        return out

    # ----------------------------------------------------------- response times

    def response(self, seconds: float) -> None:
        """From a sample's arrival to the departure of the setpoint that answered it."""
        with self._lock:
            self._responses.append(seconds)

    def response_times(self) -> FloatArray:
        """The response times recorded (s), oldest first."""
        with self._lock:
            return np.array(self._responses, dtype=float)

    def woke(self, late: float) -> None:
        """A periodic wake-up ``late`` s after its time: the longest is the stall."""
        self.stall_max = max(self.stall_max, late)

    def clear_response_times(self) -> None:
        """Forget the response times and the longest stall (a benchmark's warm-up)."""
        with self._lock:
            self._responses.clear()
        self.stall_max = 0.0
