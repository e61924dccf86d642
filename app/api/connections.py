"""The station's HTTP connections: none may hold the server, and the operator always
gets one.

uvicorn has no header timeout and no bound on idle connections: sockets that send
nothing, or a header a byte at a time, stay open until the process runs out of file
descriptors, and then nobody is served, not even the operator's Stop. The station's
HTTP protocol (uvicorn's httptools protocol with two additions, :func:`protocol_for`)

- closes a connection whose request (headers and body) is not complete
  ``read_timeout_s`` after the connection opened or the request began;
- keeps at most ``max_connections`` open: a new connection beyond it closes the oldest
  one that is waiting for a request, one that never carried an operator's session
  first, never one with a request in progress or a WebSocket. A new connection, the
  operator's among them, is therefore always accepted and served.

The book's counts (open, evicted, timed out) are for the status and the benchmarks.
"""

from __future__ import annotations

import asyncio
import resource
import threading
from collections import OrderedDict
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

FD_RESERVE = 256
"""File descriptors left for everything but HTTP connections (viser's sockets, the loop
process's pipes, files)."""


def raise_fd_limit(wanted: int = 65536) -> int:
    """Raise this process's soft file-descriptor limit towards the hard one (a service
    starts at 1024 unless its unit says otherwise); returns the soft limit now."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
    if target > soft:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
            soft = target
        except (ValueError, OSError):
            pass
    return soft


class ConnectionBook:
    """The open HTTP connections of one server, oldest waiting ones first."""

    def __init__(self, max_connections: int, read_timeout_s: float) -> None:
        soft = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
        self.max_connections = max(16, min(max_connections, soft - FD_RESERVE))
        self.read_timeout_s = read_timeout_s
        self._open: set[Any] = set()
        self._waiting: OrderedDict[Any, None] = OrderedDict()
        self._by_client: dict[tuple[str, int], Any] = {}
        self._trusted: set[Any] = set()
        self._lock = threading.Lock()  # the middleware may run on another thread in tests
        self.evicted = 0
        self.timed_out = 0

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {
                "open": len(self._open),
                "waiting": len(self._waiting),
                "max": self.max_connections,
                "evicted": self.evicted,
                "timed_out": self.timed_out,
            }

    def opened(self, conn: Any) -> None:
        """A new connection; closes the oldest waiting ones beyond the limit."""
        with self._lock:
            self._open.add(conn)
            self._waiting[conn] = None
            if conn.client:
                self._by_client[conn.client] = conn
            victims = self._victims()
        for v in victims:
            v.transport.close()

    def _victims(self) -> list[Any]:
        over = len(self._open) - self.max_connections
        if over <= 0:
            return []
        out = [c for c in self._waiting if c not in self._trusted][:over]
        if len(out) < over:
            out += [c for c in self._waiting if c in self._trusted][: over - len(out)]
        for c in out:
            self._forget(c)
        self.evicted += len(out)
        return out

    def busy(self, conn: Any) -> None:
        with self._lock:
            self._waiting.pop(conn, None)

    def waiting(self, conn: Any) -> None:
        with self._lock:
            if conn in self._open:
                self._waiting[conn] = None
                self._waiting.move_to_end(conn)

    def closed(self, conn: Any) -> None:
        with self._lock:
            self._forget(conn)

    def _forget(self, conn: Any) -> None:
        self._open.discard(conn)
        self._waiting.pop(conn, None)
        self._trusted.discard(conn)
        client = conn.client
        if client and self._by_client.get(client) is conn:
            del self._by_client[client]

    def trust(self, client: tuple[str, int] | None) -> None:
        """The connection from ``client`` carried a valid operator session."""
        if client is None:
            return
        with self._lock:
            conn = self._by_client.get(tuple(client))  # type: ignore[arg-type]
            if conn is not None:
                self._trusted.add(conn)

    def timed_out_one(self) -> None:
        with self._lock:
            self.timed_out += 1


def protocol_for(book: ConnectionBook) -> type[asyncio.Protocol]:
    """uvicorn's httptools protocol, with the read deadline and the book."""

    class StationHttpProtocol(HttpToolsProtocol):
        _deadline: asyncio.TimerHandle | None = None

        def _arm(self) -> None:
            if self._deadline is None:
                self._deadline = self.loop.call_later(book.read_timeout_s, self._too_slow)

        def _disarm(self) -> None:
            if self._deadline is not None:
                self._deadline.cancel()
                self._deadline = None

        def _too_slow(self) -> None:
            self._deadline = None
            if not self.transport.is_closing():
                book.timed_out_one()
                self.transport.close()

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._arm()
            book.opened(self)

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            book.closed(self)
            super().connection_lost(exc)

        def on_message_begin(self) -> None:
            super().on_message_begin()
            self._arm()
            book.busy(self)

        def on_message_complete(self) -> None:
            self._disarm()
            super().on_message_complete()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing():
                book.waiting(self)

        def handle_websocket_upgrade(self) -> None:
            self._disarm()
            book.closed(self)  # a WebSocket now; its own protocol pings it
            super().handle_websocket_upgrade()

    return StationHttpProtocol
