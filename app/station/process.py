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
import signal
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import Future
from typing import Any

import numpy as np

from app.plant import Fault, PlantSpec
from app.recording.live import RecordingPlan
from app.station.attract import AttractPlan
from app.station.framing import Inbox, Outbox, frame
from app.station.limits import OperatorLimits
from app.station.ring import FrameRing
from app.station.runtime import StationRuntime
from app.station.state import Action, OperatorSettings, Outcome, Request, StationState
from app.station.telemetry import Snapshot, Telemetry, snapshot_from_wire, snapshot_to_wire
from app.station.timing import PeriodStats

PUBLISH_S = 0.01
"""Time between frames (100 Hz): adds at most 10 ms to the telemetry latency (a frame is
also sent at once with every answer to a request)."""


def publish_every(period_s: float) -> int:
    """Ticks between frames for a loop period: every tick for a period of ``PUBLISH_S``
    or longer (the hexapod simulator's 10 ms ticks), 10 at 1 kHz."""
    return max(1, round(PUBLISH_S / period_s))


STATS_S = 0.5  # time between period statistics in the frames
POLL_S = 0.004
"""How often the server process takes the frames from the ring: adds at most 4 ms to
the telemetry latency (budget 50 ms), 250 wake-ups a second of the server process."""
RING_BYTES = 1 << 22
"""4 MiB: a minute of frames (about 600 bytes at 100 Hz) if the server stops reading."""


class _Publisher:
    """The child's side, called by the loop at the end of every tick."""

    def __init__(self, sock: socket.socket, ring: FrameRing, period_s: float) -> None:
        self.inbox = Inbox(sock)
        self.outbox = Outbox(sock)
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
    first = Inbox(sock).read_blocking()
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
        sock.sendall(frame(("error", f"{type(exc).__name__}: {exc}")))
        return
    sock.sendall(frame(("hello", spec, rt.snapshot())))
    inbox = pub.inbox
    while True:
        msgs = inbox.read_blocking()
        if inbox.eof or any(m[0] == "close" for m in msgs):
            rt.close()
            return
        kinds = [m[0] for m in msgs]
        if "start" in kinds:
            at = kinds.index("start")
            pub.backlog = msgs[at + 1 :]  # requests right behind it
            if msgs[at][1:] == ("reset",):  # a loop after one that died: its plant anew
                loop.reset()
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


@dataclasses.dataclass
class _Child:
    """One loop process, as its hello found it."""

    proc: subprocess.Popen[bytes]
    sock: socket.socket
    inbox: Inbox
    ring: FrameRing
    spec: PlantSpec
    snapshot: Snapshot
    closed: bool = False

    def close(self, ring: bool = True) -> None:
        """Its socket (and its ring, unless a reader may still be taking frames), once."""
        if not self.closed:
            self.sock.close()
            if ring:
                self.ring.close()
                self.closed = True

    def wait(self, timeout: float) -> bool:
        """Wait for the process to end (and reap it); whether it did."""
        try:
            self.proc.wait(timeout=timeout)
            return True
        except subprocess.TimeoutExpired:
            return False

    def reap(self) -> int:
        """The process's exit status, once it is gone (killed if it lingers): no zombie."""
        if not self.wait(2.0):
            self.proc.kill()
            self.proc.wait()
        return int(self.proc.returncode)


def _spawn(
    plant: str, loop_kwargs: dict[str, Any], rt_kwargs: dict[str, Any], timeout: float
) -> _Child:
    """A loop process built on ``plant`` and waiting for ``start``; RuntimeError naming
    why when it does not say hello within ``timeout`` s."""
    parent, child = socket.socketpair()
    ring = FrameRing.create(RING_BYTES)
    # A fresh interpreter (not fork: no copy of the server's threads; not
    # multiprocessing's spawn: that re-runs the server's __main__), the socket as fd.
    fd, ring_fd = child.fileno(), ring.fd
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.station.process", str(fd), str(ring_fd)],
        pass_fds=(fd, ring_fd),
    )
    child.close()
    parent.sendall(frame(("config", plant, loop_kwargs, rt_kwargs)))
    inbox = Inbox(parent)
    parent.settimeout(timeout)
    try:
        msgs = inbox.read_blocking()
    except (TimeoutError, OSError) as exc:
        proc.kill()
        proc.wait()
        parent.close()
        ring.close()
        raise RuntimeError(f"the loop process did not start within {timeout} s") from exc
    parent.settimeout(None)
    if not msgs or msgs[0][0] != "hello":
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(5.0)
        parent.close()
        ring.close()
        why = msgs[0][1] if msgs and msgs[0][0] == "error" else "it ended"
        raise RuntimeError(f"the loop process failed to start: {why}")
    _, spec, snap = msgs[0]
    return _Child(proc, parent, inbox, ring, spec, snap)


QUIET_S = 3 * PUBLISH_S
"""Without a frame for this long, the reader asks the kernel whether the loop process is
exiting: a killed process's socket closes only once its memory is freed, which took
60-140 ms for a loop process on a loaded machine here."""
_PF_EXITING = 0x4  # include/linux/sched.h


def _exiting(pid: int) -> bool:
    """Whether process ``pid`` is exiting (Linux: PF_EXITING in /proc/PID/stat's flags;
    elsewhere never: the socket's end tells)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rpartition(b")")[2].split()
        return bool(int(fields[6]) & _PF_EXITING)
    except (OSError, IndexError, ValueError):
        return False


RESPAWN_S = 1.0
"""Between two attempts to build a new loop process after one ended (a robot target
takes a new session only after the dead one's has been silent for its 1 s)."""


class LoopProcess:
    """The station runtime in a child process, seen from the server process.

    Offers what the API and the scene read of :class:`StationRuntime`: ``spec``,
    ``limits``, ``snapshot()``, ``submit()``, ``events_since()``, ``event_seq``,
    ``force_trace``, ``apex_history()``, ``period_stats()``, ``reset_stats()``,
    ``scheduling``, ``running``, ``start()``, ``close()``.

    A loop process that ends by itself (a crash, ``kill -9``) is seen at once (its end
    of the socket pair closes): it is reaped, the snapshot shows ``fault`` with
    ``loop.ended`` and no action allowed, every request but a reset is refused as
    unavailable (503), and a supervisor (the reader thread) builds a new loop process at
    once, retrying every ``RESPAWN_S``. A reset starts it (its plant reset: a robot's
    latched faults cleared) and is answered from its first frame, ``idle``.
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
        recording: RecordingPlan | None = None,
    ) -> None:
        self._plant = plant
        self._loop_kwargs = loop_kwargs or {}
        self._rt_kwargs: dict[str, Any] = {
            "period_s": period_s,
            "realtime": realtime,
            "realtime_priority": realtime_priority,
            "cpu_idle_poll": cpu_idle_poll,
            "attract": attract,
            "initial": initial,
            "recording": recording,  # the recorder runs in the loop process, off its loop thread
        }
        self._startup_timeout = startup_timeout
        self._child = _spawn(plant, self._loop_kwargs, self._rt_kwargs, startup_timeout)
        self.spec: PlantSpec = self._child.spec
        self.limits = OperatorLimits.from_spec(self.spec)
        self.period_s = period_s
        self.telemetry = Telemetry(max(16, int(4.0 / period_s)))
        self.force_trace = self.telemetry.force_trace
        self._snapshot: Snapshot = self._child.snapshot
        self._stats = PeriodStats(0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, "not started")
        self._send_lock = threading.Lock()
        self._futures: dict[int, Future[Outcome]] = {}
        self._next_id = 0
        self._running = False  # the current loop process runs
        self._closing = False
        self._reader: threading.Thread | None = None
        self._wake = threading.Event()  # a reset asks for the new loop, or close
        self._stop = threading.Event()  # close
        self._restart: Future[Outcome] | None = None  # that reset's answer
        self._event_base = 0  # the new loop numbers its events from 1 again
        self.ended_at: float | None = None
        """time.monotonic() when the server saw the last loop process end by itself."""
        self.exit_codes: list[int] = []
        """Exit status of each loop process that ended by itself, reaped (-9: SIGKILL)."""
        self.restarts = 0

    # ---- the runtime's reading side ----------------------------------------------
    @property
    def running(self) -> bool:
        """Serving requests: the loop runs, or it ended and a reset starts a new one."""
        return self._reader is not None and not self._closing

    @property
    def pid(self) -> int:
        """The current loop process."""
        return int(self._child.proc.pid)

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
        if self._reader is None or self._closing:
            fut.set_result(Outcome(False, self._snapshot.state, "the loop process is not running"))
            return fut
        with self._send_lock:
            if not self._running:
                return self._while_ended(request, fut)
            self._next_id += 1
            rid = self._next_id
            self._futures[rid] = fut
            self._send(("request", rid, request))
        return fut

    def _while_ended(self, request: Request, fut: Future[Outcome]) -> Future[Outcome]:
        """The loop process ended: a reset starts the new one (answered once it runs),
        anything else is unavailable."""
        if request.action is not Action.RESET:
            why = "the control loop process ended; reset starts a new one"
            fut.set_result(Outcome(False, self._snapshot.state, why, unavailable=True))
            return fut
        if self._restart is None:
            self._restart = fut
            self._wake.set()
        return self._restart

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
        self._reader = threading.Thread(target=self._serve, name="station-loop-link", daemon=True)
        self._reader.start()
        with self._send_lock:
            self._send(("start",))

    def close(self, timeout: float = 10.0) -> None:
        """Ask the loop to stop (platform to neutral, plant closed) and wait for it."""
        self._closing = True
        self._stop.set()
        self._wake.set()
        with self._send_lock, contextlib.suppress(OSError):
            self._send(("close",))
        if self._reader is not None:
            self._reader.join(timeout=timeout)
        child = self._child
        if not child.wait(timeout):
            child.proc.kill()
            child.wait(2.0)
        self._running = False
        child.close(ring=self._reader is None or not self._reader.is_alive())
        self._fail_waiting("the loop process ended")

    @property
    def alive(self) -> bool:
        """The current loop process has not ended."""
        return self._child.proc.poll() is None

    def _send(self, msg: object) -> None:
        try:
            self._child.sock.sendall(frame(msg))
        except OSError:
            self._running = False

    # ---- the reader and supervisor thread -------------------------------------------
    def _serve(self) -> None:
        """Read the loop process; when it ends by itself, reap it, show the fault,
        build the next one and start it at a reset."""
        while True:
            self._read(self._child)
            self._running = False
            if self._closing:
                break
            self._ended()
            nxt = self._prepare()
            if nxt is None:
                break
            self._wake.wait()
            if self._closing:  # the new one was never started: it ends at its socket's close
                nxt.close()
                nxt.reap()
                break
            self._swap(nxt)
        self._fail_waiting("the loop process ended")
        if self._restart is not None and not self._restart.done():
            self._restart.set_result(Outcome(False, self._snapshot.state, "the station closed"))

    def _read(self, child: _Child) -> None:
        quiet_since = time.monotonic()
        while True:
            try:
                ready, _, _ = select.select([child.sock], [], [], POLL_S)
                msgs = child.inbox.read_once() if ready else []
                frames = child.ring.take()
                for data in frames:  # before the answers that follow them
                    self._take_frame(pickle.loads(data))
            except (OSError, ValueError):
                break
            except Exception as exc:  # a frame that does not unpickle: a bug, say so
                print(f"station: loop link failed: {type(exc).__name__}: {exc}", file=sys.stderr)
                break
            now = time.monotonic()
            if frames:
                quiet_since = now
            elif now - quiet_since > QUIET_S and _exiting(child.proc.pid):
                break  # killed: its memory is still being freed, its socket not yet closed
            if frames and self._restart is not None:
                restart, self._restart = self._restart, None
                restart.set_result(Outcome(True, self._snapshot.state))
            for msg in msgs:
                self._take(msg)
            if child.inbox.eof:
                break

    def _ended(self) -> None:
        """The loop process ended by itself: reaped, and said where the operator looks."""
        self.ended_at = time.monotonic()
        snap = self._snapshot
        ended = Fault("loop.ended", "the control loop process ended unexpectedly; reset")
        self._snapshot = dataclasses.replace(
            snap,
            state=StationState.FAULT,
            faults=(*(f for f in snap.faults if f.code != "loop.ended"), ended),
            allowed=(str(Action.RESET),),
            wall_time=time.time(),
        )
        rec: dict[str, Any] = {"kind": "fault", "code": ended.code, "message": ended.message}
        rec |= {"severity": ended.severity, "plant_time": snap.plant_time, "wall_time": time.time()}
        self._event_base = self.telemetry.event_seq + 1
        self.telemetry.add_events([(self._event_base, rec)])
        self._fail_waiting("the loop process ended")
        child = self._child
        self.exit_codes.append(child.reap())
        child.close()

    def _prepare(self) -> _Child | None:
        """The next loop process, built and waiting for its start (None: closing)."""
        rt_kwargs = {**self._rt_kwargs, "initial": self._snapshot.settings}
        while not self._closing:
            try:
                return _spawn(self._plant, self._loop_kwargs, rt_kwargs, self._startup_timeout)
            except RuntimeError as exc:
                print(f"station: {exc}; trying again", file=sys.stderr)
                self._stop.wait(RESPAWN_S)
        return None

    def _swap(self, nxt: _Child) -> None:
        """The new loop process takes over, its plant reset first."""
        with self._send_lock:
            self._wake.clear()
            self._child = nxt
            self.restarts += 1
            self._running = True
            self._send(("start", "reset"))

    def _take_frame(self, wire: tuple[Any, ...]) -> None:
        snap, events, force_t, force_f, apexes, stats = wire
        if force_t:
            self.force_trace.extend(np.asarray(force_t), np.asarray(force_f))
        base = self._event_base
        self.telemetry.add_events([(s + base, rec) for s, rec in events] if base else events)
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
                fut.set_result(Outcome(False, self._snapshot.state, why, unavailable=True))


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

    # Ctrl-C at the terminal reaches the whole process group: the server closes this loop
    # as it stops (platform to neutral first), so the loop does not die on it mid-tick.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    process._child_main(socket.socket(fileno=int(sys.argv[1])), FrameRing.attach(int(sys.argv[2])))
    # The start-up objects were frozen (gc.freeze): collected now, before the interpreter
    # shuts down, the controller's ruckig objects are released (no nanobind leak report).
    gc.unfreeze()
    gc.collect()
