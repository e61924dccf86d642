"""Operator sessions: a PIN login gives a bearer token (also set as a cookie).

Wrong PINs are limited twice, both over a sliding window:

- per client address: ``max_failures`` a ``window_s``, then 429 for that address;
- for the whole station, whatever the addresses: ``station_max_failures`` a
  ``station_window_s`` (10 a minute), then 429 for every new login until the oldest
  wrong PIN leaves the window. A 6-digit PIN then takes ~35 days on average to guess.

A session already logged in is never affected. The check and the count happen under
one lock, so concurrent guesses cannot slip past the budget.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

COOKIE = "tflex_session"
HOUR_S = 3600.0
HISTORY = 10_000
"""Wrong PINs and refused logins remembered for the hourly warning (the budget allows
at most 600 wrong PINs an hour; refused logins are counted up to this many)."""
MAX_CLIENTS = 256
"""Client addresses with wrong PINs kept before those past their window are dropped."""


def _recent(times: deque[float], now: float, window: float) -> list[float]:
    """The times of ``times`` (oldest first) within ``window`` of ``now``."""
    out = []
    for t in reversed(times):
        if now - t >= window:
            break
        out.append(t)
    out.reverse()
    return out


@dataclass(frozen=True)
class Attempt:
    """What a login attempt gave: a token, or the seconds to wait (429) and whose limit
    (``"client"`` or ``"station"``), or neither (a wrong PIN: 401)."""

    token: str | None = None
    wait_s: float = 0.0
    limit: str = ""


@dataclass(frozen=True)
class PinReport:
    """For the operator: wrong PINs and refused logins in the last hour."""

    wrong_pins_last_hour: int
    refused_last_hour: int
    logins_locked_for_s: float


@dataclass
class Sessions:
    """Session tokens and the wrong-PIN counters. ``clock`` is injectable for tests."""

    pin: str
    ttl_s: float
    max_failures: int
    window_s: float
    station_max_failures: int = 10
    station_window_s: float = 60.0
    clock: Callable[[], float] = time.monotonic
    _tokens: dict[str, float] = field(default_factory=dict)
    _failures: dict[str, list[float]] = field(default_factory=dict)
    _wrong: deque[float] = field(default_factory=lambda: deque(maxlen=HISTORY))
    _refused: deque[float] = field(default_factory=lambda: deque(maxlen=HISTORY))
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def _client_wait(self, client: str, now: float) -> float:
        recent = [t for t in self._failures.get(client, []) if now - t < self.window_s]
        if recent:
            self._failures[client] = recent
        else:
            self._failures.pop(client, None)
        if len(recent) < self.max_failures:
            return 0.0
        return self.window_s - (now - recent[-self.max_failures])

    def _station_wait(self, now: float) -> float:
        recent = _recent(self._wrong, now, self.station_window_s)
        if len(recent) < self.station_max_failures:
            return 0.0
        return self.station_window_s - (now - recent[-self.station_max_failures])

    def locked_for(self, client: str) -> float:
        """Seconds until ``client`` may try again (0: it may)."""
        with self._lock:
            now = self.clock()
            return max(self._client_wait(client, now), self._station_wait(now))

    def attempt(self, client: str, pin: str) -> Attempt:
        """One login: refused while a limit holds, else a token for the right PIN, else
        one wrong PIN counted for ``client`` and for the station."""
        with self._lock:
            now = self.clock()
            for limit, wait in (
                ("client", self._client_wait(client, now)),
                ("station", self._station_wait(now)),
            ):
                if wait > 0:
                    self._refused.append(now)
                    return Attempt(wait_s=wait, limit=limit)
            if secrets.compare_digest(pin.encode(), self.pin.encode()):
                self._failures.pop(client, None)
                token = secrets.token_urlsafe(32)
                self._tokens[token] = now + self.ttl_s
                return Attempt(token=token)
            if len(self._failures) > MAX_CLIENTS:
                self._forget_old_clients(now)
            self._failures.setdefault(client, []).append(now)
            self._wrong.append(now)
            return Attempt()

    def _forget_old_clients(self, now: float) -> None:
        for client in [c for c, ts in self._failures.items() if now - ts[-1] >= self.window_s]:
            del self._failures[client]

    def report(self) -> PinReport:
        with self._lock:
            now = self.clock()
            return PinReport(
                wrong_pins_last_hour=len(_recent(self._wrong, now, HOUR_S)),
                refused_last_hour=len(_recent(self._refused, now, HOUR_S)),
                logins_locked_for_s=self._station_wait(now),
            )

    def valid(self, token: str | None) -> bool:
        if not token:
            return False
        with self._lock:
            return self._valid(token)

    def _valid(self, token: str) -> bool:
        exp = self._tokens.get(token)
        if exp is None:
            return False
        if exp < self.clock():
            del self._tokens[token]
            return False
        return True

    def logout(self, token: str) -> None:
        with self._lock:
            self._tokens.pop(token, None)
