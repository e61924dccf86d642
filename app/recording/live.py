"""The live station's flight recorder: a size-capped ring of recent hours and a black-box
file for every lost ball, fault and e-stop.

Off the loop's critical path: the loop thread only appends each tick to a queue
(:meth:`LiveRecorder.offer`, a deque append); a writer thread of its own encodes and
writes. Messages are logged on the station's clock (Unix time), so that a plant clock
restarted by a Reset does not run a recording backwards: a tick's samples are placed so
that its last sample is the moment the tick was offered.

- **Ring:** segment files ``ring-<time>.mcap`` of ``segment_s`` each; when the folder's
  segments pass ``cap_bytes`` the oldest are deleted.
- **Black box:** on a trigger (the controller's :class:`~app.bounce.events.Lost`, a fault
  of severity error or estop, the station entering ``estop``) the ``pre_s`` before it
  and the ``post_s`` after it go to ``blackbox-<time>-<reason>.mcap``, kept apart from
  the ring (never deleted by it). The file is opened at the trigger, in the writer's next
  pass (50 ms), with the ``pre_s`` in it, and closed once the ``post_s`` is over.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from app.bounce.events import Lost
from app.recording.recorder import RecordedTick, Recorder


@dataclass(frozen=True, slots=True)
class RecordingPlan:
    """Where and how much the live station records (settings ``record_dir``,
    ``record_cap_mb``)."""

    folder: Path
    plant: str = ""
    """The plant recorded (its registry name, for the replay)."""
    cap_bytes: int = 4_200_000_000  # about 4 h at 1 kHz (settings.record_cap_mb)
    segment_s: float = 600.0
    pre_s: float = 30.0
    post_s: float = 5.0


@dataclass(frozen=True, slots=True)
class _Item:
    wall: float
    tick: RecordedTick | None = None
    state: dict[str, Any] | None = None
    action: dict[str, Any] | None = None


@dataclass(slots=True)
class _BlackBox:
    path: Path
    recorder: Recorder
    until: float  # the station's time its post_s ends


def _stamp(wall: float) -> str:
    return datetime.fromtimestamp(wall).strftime("%Y%m%d-%H%M%S")


def trigger_of(item: _Item) -> str | None:
    """Why this item starts a black-box file, or None."""
    if item.tick is not None:
        if any(isinstance(ev, Lost) for ev in item.tick.events):
            return "lost"
        for f in item.tick.faults:
            if f.severity in ("error", "estop"):
                return f.code.replace("/", "_")
    if item.state is not None and item.state.get("to") == "estop":
        return "estop"
    return None


class LiveRecorder:
    """The ring and the black box of one station (see the module's docstring)."""

    def __init__(self, plan: RecordingPlan, clock: Callable[[], float] = time.time) -> None:
        self.plan = plan
        plan.folder.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self._queue: collections.deque[_Item] = collections.deque(maxlen=200_000)
        self._recent: collections.deque[_Item] = collections.deque()
        self._segment: Recorder | None = None
        self._segment_start = 0.0
        self._open: list[_BlackBox] = []  # being written: until their post_s is over
        self.black_boxes: list[Path] = []
        self.dropped = 0
        self.messages = 0
        """Messages written to the ring so far."""
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ---- the loop thread's side: O(1), no encoding -----------------------------------
    def offer(self, tick: RecordedTick) -> None:
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
        self._queue.append(_Item(self._clock(), tick=tick))

    def state(self, **fields: Any) -> None:
        self._queue.append(_Item(self._clock(), state=fields))

    def action(self, **fields: Any) -> None:
        self._queue.append(_Item(self._clock(), action=fields))

    # ---- the writer's side ---------------------------------------------------------
    def drain(self) -> None:
        """Write what is queued (the writer thread calls it; tests may, instead)."""
        while self._queue:
            item = self._queue.popleft()
            self._write_ring(item)
            time.sleep(0)  # hand the GIL to the loop thread between items, not every 5 ms
            self._recent.append(item)
            for box in self._open:
                if item.wall <= box.until:
                    _write_item(box.recorder, item)
            reason = trigger_of(item)
            if reason is not None:
                self._open_black_box(item.wall, reason)
        now = self._clock()
        for box in [b for b in self._open if b.until <= now]:
            self._open.remove(box)
            box.recorder.close()
            self.black_boxes.append(box.path)
        while self._recent and self._recent[0].wall < now - self.plan.pre_s:
            self._recent.popleft()

    def _write_ring(self, item: _Item) -> None:
        if self._segment is None or item.wall - self._segment_start >= self.plan.segment_s:
            self._rotate(item.wall)
        assert self._segment is not None
        before = self._segment.messages
        _write_item(self._segment, item)
        self.messages += self._segment.messages - before

    def _rotate(self, wall: float) -> None:
        if self._segment is not None:
            self._segment.close()
        path = self.plan.folder / f"ring-{_stamp(wall)}-{int(wall * 1000) % 1000:03d}.mcap"
        self._segment = Recorder(path, metadata={"kind": "ring", "plant": self.plan.plant})
        self._segment_start = wall
        self._enforce_cap(keep=path)

    def _enforce_cap(self, keep: Path) -> None:
        segments = sorted(self.plan.folder.glob("ring-*.mcap"))
        total = sum(p.stat().st_size for p in segments)
        for old in segments:
            if total <= self.plan.cap_bytes or old == keep:
                break
            total -= old.stat().st_size
            with contextlib.suppress(FileNotFoundError):
                old.unlink()

    def _open_black_box(self, t: float, reason: str) -> None:
        """A black box opened at its trigger, at once (the file exists within the writer's
        next pass): the pre_s before it now, the post_s after it as they come."""
        path = self.plan.folder / f"blackbox-{_stamp(t)}-{reason}.mcap"
        if any(b.path == path for b in self._open):
            path = path.with_name(f"{path.stem}-{int(t * 1000) % 1000:03d}.mcap")
        meta = {"kind": "blackbox", "reason": reason, "plant": self.plan.plant}
        box = _BlackBox(path, Recorder(path, metadata=meta), t + self.plan.post_s)
        for item in self._recent:
            if item.wall >= t - self.plan.pre_s:
                _write_item(box.recorder, item)
        self._open.append(box)

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.drain()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Write what is queued, any black box still waiting for its ``post_s``, and close."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.drain()
        for box in self._open:
            box.recorder.close()
            self.black_boxes.append(box.path)
        self._open.clear()
        if self._segment is not None:
            self._segment.close()
            self._segment = None


def _write_item(rec: Recorder, item: _Item) -> None:
    if item.tick is not None:
        batch = item.tick.batch
        offset = item.wall - float(batch.t[-1]) if len(batch) else item.wall
        rec.tick(item.tick, log_offset=offset)
    elif item.state is not None:
        rec.state(item.wall, **item.state)
    elif item.action is not None:
        rec.action(item.wall, **item.action)
