"""What the scene's websocket takes from a visitor: nothing that opens a door.

The viser page is view-only, but its websocket is open to anyone who reaches the port.
:func:`guard_scene` makes the station's viser server

- **refuse the share tunnel:** viser still answers a client's ``ShareUrlRequest`` (it
  opens a public tunnel through viser's share server) when the share button is only
  hidden. The handlers are removed, the request is dropped before any handler sees it
  and counted, and :meth:`viser.ViserServer.request_share_url` returns None;
- **drop malformed messages:** viser ends the connection with a full traceback in the
  log for each message it cannot decode. A malformed message (not msgpack, an unknown
  type, fields of the wrong kind) is dropped and counted; the first from each client is
  logged, in one line, and the connection carries on.

viser (1.1, locked) has no hook for incoming messages: the guard takes the place of
its per-connection receive loop, ``viser.infra._infra._message_consumer``.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import threading
import types
import typing
from collections.abc import Callable
from typing import Any

import viser
import viser._messages as vmsg
import viser.infra._infra as vinfra

log = logging.getLogger("tflex.scene")

REFUSED: tuple[type, ...] = (vmsg.ShareUrlRequest, vmsg.ShareUrlDisconnect)


class SceneInputGuard:
    """Counts of what the scene's clients sent and the guard dropped."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.malformed = 0
        self.refused = 0
        self.clients_logged = 0

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {
                "malformed": self.malformed,
                "refused": self.refused,
                "clients_logged": self.clients_logged,
            }

    def drop(self, kind: str, client: str, why: str, first: bool) -> None:
        with self._lock:
            if kind == "refused":
                self.refused += 1
            else:
                self.malformed += 1
            if first:
                self.clients_logged += 1
        if first:
            log.warning(
                "scene: %s message from %s dropped (%s); further ones from this client "
                "are counted, not logged",
                kind,
                client,
                why,
            )


_GUARDS: dict[int, SceneInputGuard] = {}
"""The guard of each guarded viser server, by its port."""
_FALLBACK = SceneInputGuard()


def _number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _fits(value: object, hint: Any) -> bool:
    """``value`` matches a simple annotation (numbers, text, flags, fixed tuples of
    them, optional); other annotations are taken as they come."""
    origin = typing.get_origin(hint)
    if hint is float or hint is int:
        return _number(value)
    if hint is bool:
        return isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, tuple | list):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_fits(v, args[0]) for v in value)
        if len(value) != len(args):
            return False
        return all(_fits(v, a) for v, a in zip(value, args, strict=True))
    if origin is typing.Union or origin is types.UnionType:
        return any(_fits(value, a) for a in typing.get_args(hint))
    if hint is type(None):
        return value is None
    return True


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except Exception:
        return {}  # annotations that do not resolve: nothing to check against


def well_formed(message: object) -> bool:
    """Every field of a decoded message matches its simple annotation."""
    if not dataclasses.is_dataclass(message) or isinstance(message, type):
        return False
    hints = _hints(type(message))
    return all(
        _fits(getattr(message, f.name, None), hints.get(f.name, Any))
        for f in dataclasses.fields(message)
    )


def judge(raw: object, message_class: Any) -> tuple[Any, str, str]:
    """``(message, "", "")`` for a message to hand on, else ``(None, kind, why)`` with
    kind ``"malformed"`` or ``"refused"``."""
    if not isinstance(raw, bytes):
        return None, "malformed", "a text frame"
    try:
        message = message_class.deserialize(raw)
    except Exception as exc:  # anything viser cannot decode
        return None, "malformed", f"{type(exc).__name__}: {str(exc)[:120]}"
    name = type(message).__name__
    if isinstance(message, REFUSED):
        return None, "refused", f"{name}: the station opens no share tunnel"
    if not well_formed(message):
        return None, "malformed", f"{name} with fields of the wrong kind"
    return message, "", ""


async def _guarded_consumer(
    websocket: Any,
    handle_message: Callable[[Any], None],
    message_class: Any,
) -> None:
    """viser's receive loop, dropping what :func:`judge` refuses."""
    local = getattr(websocket, "local_address", None)
    guard = _GUARDS.get(local[1] if local else -1, _FALLBACK)
    remote = getattr(websocket, "remote_address", None)
    client = f"{remote[0]}:{remote[1]}" if remote else "a client"
    logged = False
    while True:
        message, kind, why = judge(await websocket.recv(), message_class)
        if kind:
            guard.drop(kind, client, why, first=not logged)
            logged = True
            continue
        handle_message(message)


def _no_share_url(verbose: bool = True) -> str | None:
    log.warning("scene: a share URL was asked for and refused (the station opens no tunnel)")
    return None


def guard_scene(server: viser.ViserServer) -> SceneInputGuard:
    """Install the guard on ``server`` (listening already); returns its counters."""
    guard = SceneInputGuard()
    _GUARDS[server.get_port()] = guard
    vinfra._message_consumer = _guarded_consumer
    ws = server._websock_server
    for cls in REFUSED:
        if cls in ws._incoming_handlers:
            ws.unregister_handler(cls)
    server.request_share_url = _no_share_url  # type: ignore[method-assign]
    server.disconnect_share_url = lambda: None  # type: ignore[method-assign]
    return guard
