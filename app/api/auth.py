"""Operator sessions: a PIN login gives a bearer token (also set as a cookie); repeated
wrong PINs from one client are refused with 429 for the rest of the window."""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

COOKIE = "tflex_session"


@dataclass
class Sessions:
    """Session tokens and the wrong-PIN counter. ``clock`` is injectable for tests."""

    pin: str
    ttl_s: float
    max_failures: int
    window_s: float
    clock: Callable[[], float] = time.monotonic
    _tokens: dict[str, float] = field(default_factory=dict)
    _failures: dict[str, list[float]] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def locked_for(self, client: str) -> float:
        """Seconds until ``client`` may try again (0: it may)."""
        with self._lock:
            return self._locked_for(client)

    def _locked_for(self, client: str) -> float:
        now = self.clock()
        recent = [t for t in self._failures.get(client, []) if now - t < self.window_s]
        self._failures[client] = recent
        if len(recent) < self.max_failures:
            return 0.0
        return self.window_s - (now - recent[0])

    def login(self, client: str, pin: str) -> str | None:
        """A new token for the right PIN; None (and one failure counted) otherwise."""
        with self._lock:
            return self._login(client, pin)

    def _login(self, client: str, pin: str) -> str | None:
        if secrets.compare_digest(pin.encode(), self.pin.encode()):
            self._failures.pop(client, None)
            token = secrets.token_urlsafe(32)
            self._tokens[token] = self.clock() + self.ttl_s
            return token
        self._failures.setdefault(client, []).append(self.clock())
        return None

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
