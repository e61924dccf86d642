"""Slow and idle connections cannot hold the station: a request must arrive within the
read timeout, idle connections beyond the limit are closed for new ones (the operator's
last), and anonymous requests have a concurrency limit that the operator's do not."""

from __future__ import annotations

import asyncio
import http.client
import json
import socket
import time
from types import SimpleNamespace
from typing import Any

from app.api.auth import Sessions
from app.api.middleware import StationGuard
from app.station.settings import StationSettings
from tests.support.served import PIN, served


def closed_by_server(s: socket.socket, within: float = 10.0) -> bool:
    s.settimeout(within)
    try:
        return s.recv(1024) == b""
    except (ConnectionResetError, BrokenPipeError):
        return True
    except TimeoutError:
        return False


def test_a_slow_or_silent_request_is_closed_after_the_read_timeout() -> None:
    with served(request_timeout_s=0.5) as st:
        silent = socket.create_connection((st.host, st.port))
        slow = socket.create_connection((st.host, st.port))
        slow.sendall(b"GET /api/status HTTP/1.1\r\nHo")
        assert closed_by_server(silent) and closed_by_server(slow)
        book = st.station.app.state.connections
        assert book.counts()["timed_out"] == 2
        silent.close()
        slow.close()
        with socket.create_connection((st.host, st.port)) as ok:  # a whole request: served
            ok.sendall(b"GET /api/status HTTP/1.1\r\nhost: x\r\n\r\n")
            ok.settimeout(10)
            assert ok.recv(12) == b"HTTP/1.1 200"


def _token(c: http.client.HTTPConnection) -> str:
    c.request("POST", "/api/login", json.dumps({"pin": PIN}), {"content-type": "application/json"})
    r = c.getresponse()
    return str(json.loads(r.read())["token"])


def test_idle_connections_beyond_the_limit_make_room_and_the_operator_s_stays() -> None:
    with served(max_connections=20) as st:
        op = http.client.HTTPConnection(st.host, st.port, timeout=10)
        token = _token(op)
        bearer = {"authorization": f"Bearer {token}"}
        op.request("GET", "/api/status", headers=bearer)
        op.getresponse().read()  # the operator's connection, idle now, marked as such
        idle = [socket.create_connection((st.host, st.port)) for _ in range(60)]
        try:
            time.sleep(0.5)  # the server has accepted them all
            op.request("POST", "/api/arm", headers=bearer)  # the same connection
            assert op.getresponse().status == 200
            fresh = http.client.HTTPConnection(st.host, st.port, timeout=10)
            fresh.request("POST", "/api/stop", headers=bearer)  # a new one is served too
            assert fresh.getresponse().status == 200
            fresh.close()
            closed = sum(closed_by_server(s, 0.2) for s in idle)
            counts = st.station.app.state.connections.counts()
            assert closed >= 40 and counts["open"] <= 20 and counts["evicted"] >= 40
        finally:
            for s in idle:
                s.close()
            op.close()


def test_anonymous_requests_are_limited_and_the_operator_s_are_not() -> None:
    gate = asyncio.Event()
    answered: list[int] = []
    sessions = Sessions(pin=PIN, ttl_s=60.0, max_failures=5, window_s=60.0)
    token = sessions.attempt("10.0.0.1", PIN).token
    settings = StationSettings.without_env_file(priority_clients="127.0.0.9")
    app_state = SimpleNamespace(station=SimpleNamespace(sessions=sessions, settings=settings))

    async def slow_app(scope: Any, receive: Any, send: Any) -> None:
        await gate.wait()
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    guard = StationGuard(slow_app, max_body=4096, max_anonymous=2)

    async def request(headers: list[tuple[bytes, bytes]], client: str = "10.0.0.2") -> None:
        scope = {
            "type": "http",
            "method": "GET",
            "path": "/api/status",
            "headers": [(b"host", b"station"), *headers],
            "client": (client, 1234),
            "scheme": "http",
            "app": SimpleNamespace(state=app_state),
        }

        async def receive() -> dict[str, Any]:
            return {"type": "http.request", "body": b"", "more_body": False}

        async def send(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                answered.append(message["status"])

        await guard(scope, receive, send)

    async def scenario() -> None:
        anon = [asyncio.create_task(request([])) for _ in range(2)]
        await asyncio.sleep(0.05)  # both in flight, holding the limit
        await request([])  # a third anonymous one: refused at once
        assert answered == [503]
        op = asyncio.create_task(request([(b"authorization", f"Bearer {token}".encode())]))
        kiosk = asyncio.create_task(request([], client="127.0.0.9"))
        await asyncio.sleep(0.05)
        assert answered == [503]  # the operator's and the kiosk's are in, not refused
        gate.set()
        await asyncio.gather(*anon, op, kiosk)

    asyncio.run(scenario())
    assert sorted(answered) == [200, 200, 200, 200, 503] and guard.refused_busy == 1
