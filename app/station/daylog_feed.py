"""The day log fed from the station's event records, in a thread of the server, off the
loop's path: it reads what the telemetry already carries (``events_since``) and turns it
into runs, bounces, faults and settings changes (:class:`app.recording.daylog.DayLog`)."""

from __future__ import annotations

import dataclasses
import json
import threading
from collections.abc import Iterable
from typing import Any, Protocol

from app.recording.daylog import RUN_ENDINGS, DayLog
from app.station.state import StationState

POLL_S = 0.25
"""How often the feed reads the new event records (the ring holds far more than this)."""

ALIVE_S = 30.0
"""How often the uptime's last sign is written."""


class EventSource(Protocol):
    """What the feed reads of a runtime (:class:`app.station.contracts.RuntimeView`)."""

    def events_since(self, seq: int) -> tuple[list[dict[str, Any]], int]: ...
    def snapshot(self) -> Any: ...


class DayLogFeed:
    """Turns event records into the day log's rows; :meth:`take` is the whole logic,
    :meth:`start` runs it in a thread that polls ``source``."""

    def __init__(self, log: DayLog, source: EventSource) -> None:
        self.log = log
        self._source = source
        self._attract = False
        self._bouncing = False
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def take(self, records: Iterable[dict[str, Any]]) -> None:
        for rec in records:
            match rec.get("kind"):
                case "state":
                    self._state(str(rec.get("from")), str(rec.get("to")))
                case "impact" if self._bouncing:
                    self.log.bounce()
                case "fault":
                    self.log.fault(
                        str(rec.get("code")), str(rec.get("message", "")), str(rec.get("severity"))
                    )
                case "settings" if not self._attract:
                    new = rec.get("settings") or {}
                    self.log.action("settings", json.dumps(new, sort_keys=True))
                case "attract":
                    self._attract = bool(rec.get("active"))

    def _state(self, old: str, new: str) -> None:
        if new == StationState.BOUNCING:
            self._bouncing = True
            settings = self._source.snapshot().settings
            self.log.run_started(dataclasses.asdict(settings), attract=self._attract)
        elif old == StationState.BOUNCING:
            self._bouncing = False
            self.log.run_ended(new if new in RUN_ENDINGS else "idle")

    def poll(self) -> None:
        records, self._seq = self._source.events_since(self._seq)
        self.take(records)

    def _run(self) -> None:
        since_alive = 0.0
        while not self._stop.wait(POLL_S):
            self.poll()
            since_alive += POLL_S
            if since_alive >= ALIVE_S:
                self.log.alive()
                since_alive = 0.0

    def start(self) -> None:
        self._seq = 0
        self._thread = threading.Thread(target=self._run, name="day-log", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.poll()  # the last records before the station stopped
        self.log.alive()
