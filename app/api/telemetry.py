"""WS /api/telemetry: the station's state at ``telemetry_hz`` (>= 20 Hz), with the events,
the contact-force samples and the apexes since the previous message.

Message (JSON): ``{"type": "telemetry", "n" (frame number), "boot_id" (new at every
station start), "seq", "wall_time" (loop publish time, s since the epoch), "sent_time"
(when the frame was built), "plant_time", "state", "mode", "drop_height",
"reference_height", "x_target", "bounces", "last_apexes", "allowed", "attract",
"next_demo_s" (attract mode's next run, s; null if none is coming), "awaiting_pin",
"faults", "platform_pose", "ball", "contact_force",
"force": {"t": [...], "f": [...]}, "apexes": [[t, apex, reference], ...],
"events": [{"kind": ...}, ...]}``. The first message also carries recent history.

**Latest frame only.** One hub builds each frame once, whatever the number of clients,
and every client is sent the newest frame when it is ready for one; frames it was not
ready for are never queued for it (their force samples, events and apexes are merged
into the next message it gets, so nothing is lost while it stays within
``HISTORY_FRAMES``). A client is ready when its previous message has left (the socket
took it). A client that connects with ``?ack=1`` (the station's pages do) sends back
each message's ``n`` once it has handled it, and is ready only when its previous
message is acknowledged: a page busy rendering, or a slow reader, then reads fresh data
and never a backlog in the sockets' buffers. The kiosk's and a logged-in operator's
connections are woken first each frame; other clients are limited to
``telemetry_max_clients`` at a time.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import anyio
from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app.api.auth import COOKIE
from app.api.deps import Station
from app.station.contracts import RuntimeView

router = APIRouter(prefix="/api", tags=["telemetry"])

HISTORY_FRAMES = 100
"""Frames kept for clients that skipped some (2 s at 50 Hz)."""
FIRST_FORCE_SAMPLES = 1000
"""Force samples in a new client's first message (1 s at 1 kHz)."""
MAX_FORCE_SAMPLES = 4000
"""At most this many force samples in one message (a client far behind)."""
SEND_TIMEOUT_S = 10.0
"""A client that takes no message for this long is dropped."""


@dataclass(frozen=True)
class Frame:
    """One built frame: its state, what happened since the previous frame, its text."""

    n: int
    state: dict[str, Any]
    force_t: list[float]
    force_f: list[float]
    events: list[dict[str, Any]]
    apexes: list[list[float]]
    text: str
    end_force: int
    end_event: int
    end_apex_t: float


def _state(rt: RuntimeView, boot_id: str, n: int) -> dict[str, Any]:
    snap = rt.snapshot()
    s = snap.settings
    return {
        "type": "telemetry",
        "n": n,
        "boot_id": boot_id,
        "seq": snap.seq,
        "wall_time": snap.wall_time,
        "sent_time": time.time(),
        "plant_time": snap.plant_time,
        "state": str(snap.state),
        "mode": s.mode,
        "drop_height": s.drop_height,
        "reference_height": s.reference_height,
        "x_target": s.x_target,
        "bounces": snap.bounces,
        "last_apexes": list(snap.last_apexes),
        "allowed": list(snap.allowed),
        "attract": snap.attract,
        "next_demo_s": snap.next_demo_s,
        "awaiting_pin": snap.awaiting_pin,
        "faults": [
            {"code": x.code, "message": x.message, "severity": x.severity} for x in snap.faults
        ],
        "platform_pose": list(snap.platform_pose),
        "ball": None if snap.ball_position is None else list(snap.ball_position),
        "contact_force": snap.contact_force,
    }


def _text(
    state: dict[str, Any],
    force_t: list[float],
    force_f: list[float],
    events: list[dict[str, Any]],
    apexes: list[list[float]],
) -> str:
    cut = max(0, len(force_t) - MAX_FORCE_SAMPLES)
    # every sample (1 kHz): a contact's peak is one sample wide at 1 ms
    force = {"t": force_t[cut:], "f": force_f[cut:]}
    return json.dumps(state | {"force": force, "apexes": apexes, "events": events})


@dataclass(eq=False)
class Client:
    ws: WebSocket
    priority: bool
    acks: bool = False
    """It acknowledges each message (``?ack=1``)."""
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    last_n: int = -1
    acked: int = -1

    @property
    def ready(self) -> bool:
        return not self.acks or self.acked >= self.last_n


class TelemetryHub:
    """Builds the frames at ``rate_hz`` while clients are connected, and wakes them."""

    def __init__(self, rt: RuntimeView, boot_id: str, rate_hz: float, max_others: int) -> None:
        self.rt = rt
        self.boot_id = boot_id
        self.period = 1.0 / rate_hz
        self.max_others = max_others
        self.clients: list[Client] = []
        self.frames: deque[Frame] = deque(maxlen=HISTORY_FRAMES)
        self._task: asyncio.Task[None] | None = None
        self._n = 0
        self._force = max(0, rt.force_trace.cursor - FIRST_FORCE_SAMPLES)
        self._event = rt.event_seq
        self._apex_t = -1.0

    def admit(self, client: Client) -> bool:
        others = sum(not c.priority for c in self.clients)
        if not client.priority and others >= self.max_others:
            return False
        # the kiosk and operators first: they are woken first every frame
        self.clients.insert(0, client) if client.priority else self.clients.append(client)
        loop = asyncio.get_running_loop()
        if self._task is None or self._task.done() or self._task.get_loop() is not loop:
            self._task = loop.create_task(self._run())
        return True

    def leave(self, client: Client) -> None:
        with contextlib.suppress(ValueError):
            self.clients.remove(client)

    def build(self) -> Frame:
        """The next frame: the state now and what happened since the previous one."""
        rt = self.rt
        t, f, end_force = rt.force_trace.since(self._force)
        events, end_event = rt.events_since(self._event)
        apexes = [list(a) for a in rt.apex_history() if a[0] > self._apex_t]
        end_apex = apexes[-1][0] if apexes else self._apex_t
        ft = [round(x, 4) for x in t.tolist()]
        ff = [round(x, 3) for x in f.tolist()]
        state = _state(rt, self.boot_id, self._n)
        frame = Frame(
            self._n,
            state,
            ft,
            ff,
            events,
            apexes,
            _text(state, ft, ff, events, apexes),
            end_force,
            end_event,
            end_apex,
        )
        self._n += 1
        self._force, self._event, self._apex_t = end_force, end_event, end_apex
        self.frames.append(frame)
        return frame

    def text_for(self, client: Client) -> str | None:
        """The newest frame's text for ``client``: shared when it had the previous frame,
        else merged from the frames it missed (or from history, for a new client)."""
        if not self.frames:
            return None
        frame = self.frames[-1]
        if frame.n == client.last_n:
            return None
        if client.last_n < 0:
            return self._first(frame, list(self.frames))
        if client.last_n == frame.n - 1:
            return frame.text
        missed = [fr for fr in self.frames if fr.n > client.last_n]
        ft = [x for fr in missed for x in fr.force_t]
        ff = [x for fr in missed for x in fr.force_f]
        events = [e for fr in missed for e in fr.events]
        apexes = [a for fr in missed for a in fr.apexes]
        return _text(frame.state, ft, ff, events, apexes)

    def _first(self, frame: Frame, history: list[Frame]) -> str:
        """A new client's first message: 1 s of force, the recent events and apexes."""
        ft = [x for fr in history for x in fr.force_t][-FIRST_FORCE_SAMPLES:]
        ff = [x for fr in history for x in fr.force_f][-FIRST_FORCE_SAMPLES:]
        start = max(0, frame.end_event - 20)
        events, _ = self.rt.events_since(start)
        events = events[: frame.end_event - start]
        apexes = [list(a) for a in self.rt.apex_history() if a[0] <= frame.end_apex_t]
        return _text(frame.state, ft, ff, events, apexes)

    async def _run(self) -> None:
        next_t = time.monotonic()
        while self.clients:
            self.build()
            for c in list(self.clients):  # priority clients sit first
                c.wake.set()
            next_t += self.period
            delay = next_t - time.monotonic()
            if delay < -self.period:  # the server fell behind: skip, do not burst
                next_t = time.monotonic()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))


def _hub(station: Station) -> TelemetryHub:
    hub = station.telemetry_hub
    if hub is None:
        s = station.settings
        hub = TelemetryHub(
            station.runtime, station.boot_id, s.telemetry_hz, s.telemetry_max_clients
        )
        station.telemetry_hub = hub
    return hub


def _priority(ws: WebSocket, station: Station) -> bool:
    """The kiosk (its address) or a logged-in operator (the session cookie)."""
    host = ws.client.host if ws.client else ""
    if host in station.settings.priority_addresses():
        return True
    return station.sessions.valid(ws.cookies.get(COOKIE))


async def _send(hub: TelemetryHub, client: Client) -> None:
    while True:
        await client.wake.wait()
        client.wake.clear()
        if not client.ready:
            continue  # its acknowledgement wakes it again
        text = hub.text_for(client)
        if text is None:
            continue
        n = hub.frames[-1].n
        await asyncio.wait_for(client.ws.send_text(text), SEND_TIMEOUT_S)
        client.last_n = n


async def _receive(client: Client) -> None:
    """Acknowledgements (a frame's ``n``); anything else is ignored."""
    while True:
        message = await client.ws.receive()
        if message["type"] == "websocket.disconnect":
            return
        text = message.get("text") or ""
        if text.isdigit() and len(text) < 12:
            client.acked = max(client.acked, int(text))
            client.wake.set()


@router.websocket("/telemetry")
async def telemetry(ws: WebSocket) -> None:
    station: Station = ws.app.state.station
    hub = _hub(station)
    client = Client(ws, _priority(ws, station), acks=ws.query_params.get("ack") == "1")
    if not hub.admit(client):
        await ws.close(code=1013, reason="too many telemetry clients; try again later")
        return
    try:
        await ws.accept()
        async with anyio.create_task_group() as tg:

            async def receive() -> None:
                await _receive(client)
                tg.cancel_scope.cancel()  # the client left

            tg.start_soon(receive)
            await _send(hub, client)
    except* (WebSocketDisconnect, RuntimeError, TimeoutError, OSError):
        pass  # the client left, or took no message for SEND_TIMEOUT_S
    finally:
        hub.leave(client)
