"""The station loop in a process of its own.

Why: in one Python process the loop thread shares the GIL with uvicorn, the telemetry
WebSocket and viser. On a loaded 2-core machine a thread holding the GIL is descheduled
by other processes, and the SCHED_FIFO loop thread waits for it (priority inversion):
loop period p99 2.8-3.5 ms, max 10-100 ms measured with ``python -m benchmarks.station_loop``.
In its own process the loop is the only Python thread there; it talks to the server
process over a socket pair, never blocking on it.

Child (loop process, main thread = the loop thread, SCHED_FIFO when permitted)::

    tick: StationRuntime.tick_once() -> Publisher.on_tick():
          take queued requests -> runtime.submit
          every ``PUBLISH_S`` (``publish_every`` ticks), and with every answer:
              frame (snapshot, events, force, apexes, stats) -> the shared ring
          finished requests -> ("outcome", id, Outcome) -> the socket
          write what the socket takes now; keep the rest for the next tick

Parent (server process): :class:`LoopProcess`, with the reading side of
:class:`~app.station.runtime.StationRuntime` (snapshot, events, force trace, apexes,
period statistics, submit) that the API and the scene use. Its reader thread polls the
ring every ``POLL_S`` and takes the socket's messages as they come; the frames in the
ring are taken before an answer, so a caller sees the effect of its request.

A frame is a tuple of plain values (the snapshot through :func:`snapshot_to_wire`, one
value a field of :class:`~app.station.telemetry.Snapshot`): pickling the dataclasses
themselves cost 20 us a frame here, the tuple 5 us. Both sides keep the buffers in a
:class:`~app.station.telemetry.Telemetry`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import pickle
import select
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from concurrent.futures import Future
from typing import Any

import numpy as np

from app.plant import Fault, PlantSpec
from app.station.attract import AttractPlan
from app.station.limits import OperatorLimits
from app.station.ring import FrameRing
from app.station.runtime import StationRuntime
from app.station.state import OperatorSettings, Outcome, Request, StationState
from app.station.telemetry import Snapshot, Telemetry
from app.station.telemetry import snapshot_from_wire as snapshot_from_wire
from app.station.telemetry import snapshot_to_wire as snapshot_to_wire
from app.station.timing import PeriodStats

_HEADER = struct.Struct("!I")
PUBLISH_S = 0.01
"""Time between frames (100 Hz): adds at most 10 ms to the telemetry latency (a frame is
also sent at once with every answer to a request)."""


def publish_every(period_s: float) -> int:
    """Ticks between frames for a loop period: every tick for a period of ``PUBLISH_S``
    or longer (the hexapod simulator's 10 ms ticks), 10 at 1 kHz."""
    return max(1, round(PUBLISH_S / period_s))


STATS_S = 0.5  # time between period statistics in the frames
PENDING_CAP = 1 << 20
"""Bytes of answers the child keeps for a parent that does not read (frozen): beyond
it, answers not yet started are dropped; the loop never waits for the server. Frames go
through the ring, which drops what does not fit in the same way."""
POLL_S = 0.004
"""How often the server process takes the frames from the ring: adds at most 4 ms to
the telemetry latency (budget 50 ms), 250 wake-ups a second of the server process."""
RING_BYTES = 1 << 22
"""4 MiB: a minute of frames (about 600 bytes at 100 Hz) if the server stops reading."""


def _frame(obj: object) -> bytes:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return _HEADER.pack(len(data)) + data


class _Outbox:
    """Non-blocking framed writer: whole frames queue, the socket takes what it can."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.frames: deque[bytes] = deque()
        self.offset = 0  # bytes of frames[0] already written
        self.size = 0
        self.dropped = 0

    def put(self, obj: object) -> None:
        f = _frame(obj)
        self.frames.append(f)
        self.size += len(f)
        while self.size > PENDING_CAP and len(self.frames) > 2:
            old = self.frames[1]  # frames[0] may be half written: keep it
            del self.frames[1]
            self.size -= len(old)
            self.dropped += 1

    def flush(self) -> None:
        while self.frames:
            head = self.frames[0]
            try:
                n = self.sock.send(memoryview(head)[self.offset :])
            except BlockingIOError:
                return
            self.offset += n
            if self.offset < len(head):
                return
            self.frames.popleft()
            self.size -= len(head)
            self.offset = 0


class _Inbox:
    """Framed reader over a socket (blocking or not)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.buf = bytearray()
        self.eof = False

    def _parse(self) -> list[Any]:
        out = []
        while len(self.buf) >= _HEADER.size:
            (n,) = _HEADER.unpack_from(self.buf)
            if len(self.buf) < _HEADER.size + n:
                break
            out.append(pickle.loads(bytes(self.buf[_HEADER.size : _HEADER.size + n])))
            del self.buf[: _HEADER.size + n]
        return out

    def read_available(self) -> list[Any]:
        while True:
            try:
                chunk = self.sock.recv(1 << 16)
            except BlockingIOError:
                break
            if not chunk:
                self.eof = True
                break
            self.buf += chunk
        return self._parse()

    def read_once(self) -> list[Any]:
        """One receive (the socket is readable), then the complete messages."""
        chunk = self.sock.recv(1 << 16)
        if not chunk:
            self.eof = True
        self.buf += chunk
        return self._parse()

    def read_blocking(self) -> list[Any]:
        while True:
            out = self._parse()
            if out:
                return out
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                self.eof = True
                return []
            self.buf += chunk


class _Publisher:
    """The child's side, called by the loop at the end of every tick."""

    def __init__(self, sock: socket.socket, ring: FrameRing, period_s: float) -> None:
        self.inbox = _Inbox(sock)
        self.outbox = _Outbox(sock)
        self.ring = ring
        self.every = publish_every(period_s)
        # a multiple of ``every``, so that a regular frame carries them
        self.stats_every = self.every * max(1, round(STATS_S / (self.every * period_s)))
        self.waiting: dict[int, Future[Outcome]] = {}
        self.force_cursor = 0
        self.event_seq = 0
        self.apex_t = -1.0
        self.k = 0
        self.backlog: list[Any] = []

    def on_tick(self, rt: StationRuntime) -> None:
        msgs = self.inbox.read_available()
        if self.backlog:
            msgs, self.backlog = self.backlog + msgs, []
        for msg in msgs:
            kind = msg[0]
            if kind == "request":
                self.waiting[msg[1]] = rt.submit(msg[2])
            elif kind == "reset_stats":
                rt.reset_stats()
            elif kind == "close":
                rt.request_stop()
        if self.inbox.eof:  # the server process is gone
            rt.request_stop()
        done = [r for r, f in self.waiting.items() if f.done()] if self.waiting else []
        self.k += 1
        if done or self.k % self.every == 0:
            # the frame first: a caller whose request is answered sees its effect
            self.ring.put(self.frame(rt))
        for rid in done:
            self.outbox.put(("outcome", rid, self.waiting.pop(rid).result()))
        self.outbox.flush()

    def frame(self, rt: StationRuntime) -> bytes:
        """The frame since the last one, pickled: (snapshot wire tuple, events, force
        times, forces, apexes, period statistics or None)."""
        t, f, self.force_cursor = rt.force_trace.since(self.force_cursor)
        events = rt.telemetry.numbered_since(self.event_seq)
        if events:
            self.event_seq = events[-1][0]
        apexes = [a for a in rt.apex_history() if a[0] > self.apex_t]
        if apexes:
            self.apex_t = apexes[-1][0]
        stats = rt.period_stats() if self.k % self.stats_every == 0 else None
        wire = (snapshot_to_wire(rt.snapshot()), events, t.tolist(), f.tolist(), apexes, stats)
        return pickle.dumps(wire, protocol=pickle.HIGHEST_PROTOCOL)


def _child_main(sock: socket.socket, ring: FrameRing) -> None:
    """The loop process: take the configuration, build the loop, say hello, wait for
    start, run, close."""
    first = _Inbox(sock).read_blocking()
    if not first or first[0][0] != "config":
        return
    _, plant, loop_kwargs, rt_kwargs = first[0]
    try:
        from app.station.loop import build_loop

        loop = build_loop(plant, **loop_kwargs)
        spec = loop.plant.spec
        pub = _Publisher(sock, ring, rt_kwargs["period_s"])
        rt = StationRuntime(
            loop,
            spec,
            on_close=loop.plant.close,
            on_tick=pub.on_tick,
            snapshot_every=pub.every,
            **rt_kwargs,
        )
    except Exception as exc:
        sock.sendall(_frame(("error", f"{type(exc).__name__}: {exc}")))
        return
    sock.sendall(_frame(("hello", spec, rt.snapshot())))
    inbox = pub.inbox
    while True:
        msgs = inbox.read_blocking()
        if inbox.eof or any(m[0] == "close" for m in msgs):
            rt.close()
            return
        kinds = [m[0] for m in msgs]
        if "start" in kinds:
            pub.backlog = msgs[kinds.index("start") + 1 :]  # requests right behind it
            break
    gc.collect()
    gc.freeze()  # the start-up objects are never collected: shorter collections later
    sock.setblocking(False)
    try:
        rt.run_here()
    finally:
        rt.close()
        pub.ring.put(pub.frame(rt))
        pub.outbox.put(("closed", rt.period_stats()))
        sock.setblocking(True)
        with contextlib.suppress(OSError):
            while pub.outbox.frames:
                head = pub.outbox.frames.popleft()
                sock.sendall(memoryview(head)[pub.outbox.offset :])
                pub.outbox.offset = 0


class LoopProcess:
    """The station runtime in a child process, seen from the server process.

    Offers what the API and the scene read of :class:`StationRuntime`: ``spec``,
    ``limits``, ``snapshot()``, ``submit()``, ``events_since()``, ``event_seq``,
    ``force_trace``, ``apex_history()``, ``period_stats()``, ``reset_stats()``,
    ``scheduling``, ``running``, ``start()``, ``close()``.
    """

    def __init__(
        self,
        plant: str,
        *,
        period_s: float = 0.001,
        realtime: bool = True,
        realtime_priority: int = 50,
        cpu_idle_poll: bool = False,
        attract: AttractPlan | None = None,
        initial: OperatorSettings | None = None,
        loop_kwargs: dict[str, Any] | None = None,
        startup_timeout: float = 60.0,
    ) -> None:
        parent, child = socket.socketpair()
        self._ring = FrameRing.create(RING_BYTES)
        rt_kwargs = {
            "period_s": period_s,
            "realtime": realtime,
            "realtime_priority": realtime_priority,
            "cpu_idle_poll": cpu_idle_poll,
            "attract": attract,
            "initial": initial,
        }
        # A fresh interpreter (not fork: no copy of the server's threads; not
        # multiprocessing's spawn: that re-runs the server's __main__), the socket as fd.
        fd, ring_fd = child.fileno(), self._ring.fd
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "app.station.process", str(fd), str(ring_fd)],
            pass_fds=(fd, ring_fd),
        )
        child.close()
        parent.sendall(_frame(("config", plant, loop_kwargs or {}, rt_kwargs)))
        self._sock = parent
        self._inbox = _Inbox(parent)
        parent.settimeout(startup_timeout)
        try:
            msgs = self._inbox.read_blocking()
        except TimeoutError as exc:
            self._proc.kill()
            parent.close()
            self._ring.close()
            raise RuntimeError(
                f"the loop process did not start within {startup_timeout} s"
            ) from exc
        parent.settimeout(None)
        if not msgs or msgs[0][0] != "hello":
            self._wait(5.0)
            parent.close()
            self._ring.close()
            why = msgs[0][1] if msgs and msgs[0][0] == "error" else "it ended"
            raise RuntimeError(f"the loop process failed to start: {why}")
        _, spec, snap = msgs[0]
        self.spec: PlantSpec = spec
        self.limits = OperatorLimits.from_spec(spec)
        self.period_s = period_s
        self.telemetry = Telemetry(max(16, int(4.0 / period_s)))
        self.force_trace = self.telemetry.force_trace
        self._snapshot: Snapshot = snap
        self._stats = PeriodStats(0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, "not started")
        self._send_lock = threading.Lock()
        self._futures: dict[int, Future[Outcome]] = {}
        self._next_id = 0
        self._running = False
        self._closing = False
        self._reader: threading.Thread | None = None

    # ---- the runtime's reading side ----------------------------------------------
    @property
    def running(self) -> bool:
        return self._running

    @property
    def scheduling(self) -> str:
        return self._stats.scheduling

    def snapshot(self) -> Snapshot:
        return self._snapshot

    @property
    def event_seq(self) -> int:
        return self.telemetry.event_seq

    def events_since(self, seq: int) -> tuple[list[dict[str, Any]], int]:
        return self.telemetry.events_since(seq)

    def apex_history(self) -> list[tuple[float, float, float]]:
        return self.telemetry.apex_history()

    def period_stats(self) -> PeriodStats:
        return self._stats

    def submit(self, request: Request) -> Future[Outcome]:
        fut: Future[Outcome] = Future()
        if not self._running:
            fut.set_result(Outcome(False, self._snapshot.state, "the loop process is not running"))
            return fut
        with self._send_lock:
            self._next_id += 1
            rid = self._next_id
            self._futures[rid] = fut
            self._send(("request", rid, request))
        return fut

    def reset_stats(self) -> None:
        """Restart the period statistics; the next frames carry the new window."""
        with self._send_lock:
            self._send(("reset_stats",))
        self._stats = PeriodStats(0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, self._stats.scheduling)

    # ---- life ----------------------------------------------------------------------
    def start(self) -> None:
        if self._reader is not None:
            return
        self._running = True
        self._reader = threading.Thread(target=self._read, name="station-loop-link", daemon=True)
        self._reader.start()
        with self._send_lock:
            self._send(("start",))

    def close(self, timeout: float = 10.0) -> None:
        """Ask the loop to stop (platform to neutral, plant closed) and wait for it."""
        self._closing = True
        with self._send_lock, contextlib.suppress(OSError):
            self._send(("close",))
        if self._reader is not None:
            self._reader.join(timeout=timeout)
        if not self._wait(timeout):
            self._proc.kill()
            self._wait(2.0)
        self._running = False
        self._sock.close()
        if self._reader is None or not self._reader.is_alive():
            self._ring.close()
        self._fail_waiting("the loop process ended")

    @property
    def alive(self) -> bool:
        """The loop process has not ended."""
        return self._proc.poll() is None

    def _wait(self, timeout: float) -> bool:
        try:
            self._proc.wait(timeout=timeout)
            return True
        except subprocess.TimeoutExpired:
            return False

    def _send(self, msg: object) -> None:
        try:
            self._sock.sendall(_frame(msg))
        except OSError:
            self._running = False

    def _read(self) -> None:
        while True:
            try:
                ready, _, _ = select.select([self._sock], [], [], POLL_S)
                msgs = self._inbox.read_once() if ready else []
                for data in self._ring.take():  # before the answers that follow them
                    self._take_frame(pickle.loads(data))
            except (OSError, ValueError):
                break
            except Exception as exc:  # a frame that does not unpickle: a bug, say so
                print(f"station: loop link failed: {type(exc).__name__}: {exc}", file=sys.stderr)
                break
            for msg in msgs:
                self._take(msg)
            if self._inbox.eof:
                break
        self._running = False
        if not self._closing:  # it ended by itself: say so where the operator looks
            snap = self._snapshot
            ended = Fault("loop.ended", "the control loop process ended unexpectedly")
            self._snapshot = dataclasses.replace(
                snap,
                state=StationState.FAULT,
                faults=(*snap.faults, ended),
                allowed=(),
                wall_time=time.time(),
            )
        self._fail_waiting("the loop process ended")

    def _take_frame(self, frame: tuple[Any, ...]) -> None:
        snap, events, force_t, force_f, apexes, stats = frame
        if force_t:
            self.force_trace.extend(np.asarray(force_t), np.asarray(force_f))
        self.telemetry.add_events(events)
        self.telemetry.add_apexes(apexes)
        if stats is not None:
            self._stats = stats
        self._snapshot = snapshot_from_wire(snap)

    def _take(self, msg: tuple[Any, ...]) -> None:
        kind = msg[0]
        if kind == "outcome":
            fut = self._futures.pop(msg[1], None)
            if fut is not None and not fut.done():
                fut.set_result(msg[2])
        elif kind == "closed":
            self._stats = msg[1]

    def _fail_waiting(self, why: str) -> None:
        futures, self._futures = self._futures, {}
        for fut in futures.values():
            if not fut.done():
                fut.set_result(Outcome(False, self._snapshot.state, why))


def wait_for_state(rt: LoopProcess | StationRuntime, state: StationState, timeout: float) -> bool:
    """Poll the snapshot until ``state`` (tests, the benchmark)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if rt.snapshot().state is state:
            return True
        time.sleep(0.01)
    return False


if __name__ == "__main__":  # the loop process: python -m app.station.process FD
    # through the imported module, so that what it pickles names app.station.process
    from app.station import process

    process._child_main(socket.socket(fileno=int(sys.argv[1])), FrameRing.attach(int(sys.argv[2])))
