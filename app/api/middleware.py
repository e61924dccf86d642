"""What every request passes before a route sees it (one pure ASGI middleware).

- **Body limit:** a body over ``max_body`` bytes is refused with 413 and the connection
  closed: by its ``Content-Length`` before a byte of it is read, or, sent in chunks,
  as soon as the bytes read pass the limit (never more than that is buffered).
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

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


class StationGuard:
    """The middleware; ``max_body`` in bytes."""

    def __init__(self, app: ASGIApp, *, max_body: int) -> None:
        self.app = app
        self.max_body = max_body

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limited = await self._limit_body(scope, receive, send)
        if limited is None:
            return
        await self.app(scope, limited, send)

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
