"""What every request passes before a route sees it (one pure ASGI middleware).

- **Body limit:** a body over ``max_body`` bytes is refused with 413 and the connection
  closed: by its ``Content-Length`` before a byte of it is read, or, sent in chunks,
  as soon as the bytes read pass the limit (never more than that is buffered).
- **Cross-site requests:** a request that changes state (POST, PUT, PATCH, DELETE) and
  a WebSocket handshake must come from the station's own origin: an ``Origin`` (or,
  without one, a ``Referer``) naming another site is refused (403; a handshake is
  closed with 1008). A state-changing request with neither that rides on the session
  cookie alone is refused too; scripts and tools (a bearer token, or no credentials)
  pass. This is on top of the cookie's ``SameSite=Strict``.
- **A reserve for the operator:** at most ``max_anonymous`` requests at a time from
  clients with no operator session (and not the kiosk's address) are served; beyond
  that they get 503 at once. A request with a valid session is never limited, and its
  connection is marked so that the connection limit (:mod:`app.api.connections`)
  closes other idle connections before it.
- **Security headers** on every answer: ``X-Content-Type-Options: nosniff``, framing
  by the station only (``frame-ancestors 'self'``, ``X-Frame-Options``), a
  Content-Security-Policy per page (the station's pages load nothing from elsewhere;
  the scene page may reach viser's websocket on its own port; the API docs load
  Swagger UI from its CDN) and ``Referrer-Policy: same-origin``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import urlsplit

from app.api.auth import COOKIE

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


def header(scope: Scope, name: bytes) -> bytes | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return bytes(value)
    return None


async def send_json(
    send: Send,
    status: int,
    detail: str,
    headers: list[tuple[bytes, bytes]] | None = None,
    close: bool = False,
) -> None:
    """A plain JSON error answer (``{"detail": ...}``), optionally closing the connection."""
    body = json.dumps({"detail": detail}).encode()
    hs = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if close:
        hs.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": hs + (headers or [])})
    await send({"type": "http.response.body", "body": body})


UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
HOST_RE = re.compile(r"^[A-Za-z0-9.-]+(:[0-9]{1,5})?$|^\[[0-9A-Fa-f:.]+\](:[0-9]{1,5})?$")
"""A Host header fit to be compared and written into a policy (no spaces, quotes, ;)."""
DEFAULT_PORTS = {"http": "80", "https": "443", "ws": "80", "wss": "443"}

_COMMON = "object-src 'none'; base-uri 'none'; frame-ancestors 'self'; form-action 'self'"
PAGE_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; connect-src 'self' {ws}; frame-src 'self'; " + _COMMON
)
"""The operator page, the files and the API: nothing from elsewhere, no inline or
evaluated script; the telemetry websocket on the page's own host."""
KIOSK_CSP = PAGE_CSP.replace("script-src 'self';", "script-src 'self' 'unsafe-eval';")
"""The kiosk as the operator page, but evaluated script allowed: its same-origin scene
frame (viser's client) needs it anyway, so it grants the page nothing that frame could
not reach, and it lets browser automation poll the page (the booth's browser tests)."""
SCENE_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval' "
    "'wasm-unsafe-eval' blob:; worker-src 'self' blob:; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; font-src 'self' data:; connect-src 'self' data: blob: {ws}; "
    + _COMMON
)
"""viser's self-contained client (inline, compressed scripts that unpack themselves and
WebAssembly): its websocket on the scene's own port, nothing from other hosts."""
DOCS_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
    "style-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
    "img-src 'self' data: https://fastapi.tiangolo.com; connect-src 'self'; " + _COMMON
)


def split_host(host: str, scheme: str) -> tuple[str, str]:
    """``(hostname, port)`` of a Host header or an origin's netloc, port filled in."""
    if host.startswith("["):
        name, _, rest = host[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ""
        name = f"[{name}]"
    else:
        name, _, port = host.partition(":")
    return name.lower(), port or DEFAULT_PORTS.get(scheme, "")


def same_origin(url: str, scheme: str, host: str) -> bool:
    """``url`` (an Origin or a Referer) is the station's own origin ``scheme://host``."""
    try:
        parts = urlsplit(url)
    except ValueError:
        return False
    if parts.scheme != scheme or not parts.netloc or "@" in parts.netloc:
        return False
    return split_host(parts.netloc, parts.scheme) == split_host(host, scheme)


def session_token(scope: Scope) -> str | None:
    """The bearer token, else the session cookie's value."""
    auth = header(scope, b"authorization")
    if auth is not None and auth[:7].lower() == b"bearer ":
        return auth[7:].strip().decode("latin-1")
    cookie = (header(scope, b"cookie") or b"").decode("latin-1")
    for part in cookie.split(";"):
        name, _, value = part.strip().partition("=")
        if name == COOKIE:
            return value
    return None


class StationGuard:
    """The middleware; ``max_body`` in bytes, ``viser_port`` the scene's websocket,
    ``max_anonymous`` the requests served at a time to clients without a session."""

    def __init__(
        self,
        app: ASGIApp,
        *,
        max_body: int,
        viser_port: int | None = None,
        max_anonymous: int = 32,
    ) -> None:
        self.app = app
        self.max_body = max_body
        self.viser_port = viser_port
        self.max_anonymous = max_anonymous
        self.anonymous = 0
        self.refused_busy = 0

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        refused = self.cross_site(scope)
        if refused is not None:
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008, "reason": refused})
            else:
                await send_json(send, 403, refused)
            return
        if scope["type"] == "websocket":
            await self.app(scope, receive, send)
            return
        if self._privileged(scope):
            await self._serve(scope, receive, send)
            return
        if self.anonymous >= self.max_anonymous:
            self.refused_busy += 1
            await send_json(send, 503, "the station is busy; try again", [(b"retry-after", b"1")])
            return
        self.anonymous += 1
        try:
            await self._serve(scope, receive, send)
        finally:
            self.anonymous -= 1

    def _privileged(self, scope: Scope) -> bool:
        """An operator's request (its connection marked), or the kiosk's."""
        state = getattr(scope.get("app"), "state", None)
        station = getattr(state, "station", None)
        if station is None:
            return False
        client: tuple[str, int] | None = scope.get("client")
        if station.sessions.valid(session_token(scope)):
            book = getattr(state, "connections", None)
            if book is not None:
                book.trust(client)
            return True
        return client is not None and client[0] in station.settings.priority_addresses()

    async def _serve(self, scope: Scope, receive: Receive, send: Send) -> None:
        limited = await self._limit_body(scope, receive, send)
        if limited is None:
            return
        await self.app(scope, limited, self._with_headers(scope, send))

    def cross_site(self, scope: Scope) -> str | None:
        """Why the request is refused as cross-site, or None."""
        if scope["type"] == "http" and scope["method"] not in UNSAFE_METHODS:
            return None
        scheme = str(scope.get("scheme", "http"))
        scheme = {"ws": "http", "wss": "https"}.get(scheme, scheme)
        host = (header(scope, b"host") or b"").decode("latin-1")
        origin = header(scope, b"origin")
        referer = header(scope, b"referer")
        if origin is not None:
            seen = origin.decode("latin-1")
            if same_origin(seen, scheme, host):
                return None
            return f"cross-site request refused: Origin {seen[:80]!r} is not this station"
        if referer is not None:
            if same_origin(referer.decode("latin-1"), scheme, host):
                return None
            return "cross-site request refused: the Referer is not this station"
        if scope["type"] == "websocket":
            return None  # browsers send an Origin with every handshake
        cookie = header(scope, b"cookie") or b""
        if f"{COOKIE}=".encode() in cookie and header(scope, b"authorization") is None:
            return "a request on the session cookie must carry the station's Origin"
        return None

    def _with_headers(self, scope: Scope, send: Send) -> Send:
        path = scope.get("path", "")
        host = (header(scope, b"host") or b"").decode("latin-1")
        good_host = bool(HOST_RE.match(host))
        if path.startswith("/viser/"):
            name = split_host(host, "http")[0] if good_host else ""
            ws = f"ws://{name}:{self.viser_port}" if name and self.viser_port else ""
            csp = SCENE_CSP.format(ws=ws)
        elif path in ("/docs", "/redoc") or path.startswith("/docs/"):
            csp = DOCS_CSP
        else:
            page = KIOSK_CSP if path == "/kiosk" else PAGE_CSP
            csp = page.format(ws=f"ws://{host} wss://{host}" if good_host else "")
        extra = [
            (b"x-content-type-options", b"nosniff"),
            (b"x-frame-options", b"SAMEORIGIN"),
            (b"referrer-policy", b"same-origin"),
            (b"content-security-policy", csp.encode()),
        ]

        async def sending(message: Message) -> None:
            if message["type"] == "http.response.start":
                message = dict(message)
                message["headers"] = list(message.get("headers", ())) + extra
            await send(message)

        return sending

    async def _limit_body(self, scope: Scope, receive: Receive, send: Send) -> Receive | None:
        """``receive`` for the app, or None when the body was refused (answer sent)."""
        too_big = f"the request body is limited to {self.max_body} bytes"
        length = header(scope, b"content-length")
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                await send_json(send, 400, "invalid Content-Length", close=True)
                return None
            if n > self.max_body:
                await send_json(send, 413, too_big, close=True)
                return None
            return receive
        # no length given (chunked): read it here, up to the limit, then hand it over
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return receive  # the client left; the app sees the disconnect
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body:
                await send_json(send, 413, too_big, close=True)
                return None
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return replay
