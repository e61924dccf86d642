"""WS /api/telemetry: the station's state at ``telemetry_hz`` (>= 20 Hz), with the events,
the contact-force samples and the apexes since the previous message.

Message (JSON): ``{"type": "telemetry", "boot_id" (new at every station start), "seq",
"wall_time" (loop publish time, s since the epoch), "sent_time", "plant_time", "state",
"mode", "drop_height", "reference_height", "x_target", "bounces", "last_apexes",
"allowed", "attract", "awaiting_pin", "faults", "platform_pose", "ball", "contact_force",
"force": {"t": [...], "f": [...]}, "apexes": [[t, apex, reference], ...],
"events": [{"kind": ...}, ...]}``. The first message also carries all recent apexes.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app.api.deps import Station
from app.station.runtime import RuntimeView

router = APIRouter(prefix="/api", tags=["telemetry"])


def telemetry_message(
    rt: RuntimeView, boot_id: str, force_cursor: int, event_seq: int, apex_t: float
) -> tuple[dict[str, Any], int, int, float]:
    snap = rt.snapshot()
    t, f, force_cursor = rt.force_trace.since(force_cursor)
    events, event_seq = rt.events_since(event_seq)
    apexes = [a for a in rt.apex_history() if a[0] > apex_t]
    if apexes:
        apex_t = apexes[-1][0]
    s = snap.settings
    msg = {
        "type": "telemetry",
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
        "awaiting_pin": snap.awaiting_pin,
        "faults": [
            {"code": x.code, "message": x.message, "severity": x.severity} for x in snap.faults
        ],
        "platform_pose": list(snap.platform_pose),
        "ball": None if snap.ball_position is None else list(snap.ball_position),
        "contact_force": snap.contact_force,
        "force": {
            # every sample (1 kHz): a contact's peak is one sample wide at 1 ms
            "t": [round(x, 4) for x in t.tolist()],
            "f": [round(x, 3) for x in f.tolist()],
        },
        "apexes": [list(a) for a in apexes],
        "events": events,
    }
    return msg, force_cursor, event_seq, apex_t


@router.websocket("/telemetry")
async def telemetry(ws: WebSocket) -> None:
    station: Station = ws.app.state.station
    rt = station.runtime
    period = 1.0 / station.settings.telemetry_hz
    await ws.accept()
    force_cursor = max(0, rt.force_trace.cursor - 1000)
    event_seq = max(0, rt.event_seq - 20)
    apex_t = -1.0
    next_t = time.monotonic()
    try:
        while True:
            msg, force_cursor, event_seq, apex_t = telemetry_message(
                rt, station.boot_id, force_cursor, event_seq, apex_t
            )
            await ws.send_json(msg)
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # a slow client: skip, do not burst
                next_t = time.monotonic()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))
    except (WebSocketDisconnect, RuntimeError):
        return
