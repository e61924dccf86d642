"""The live station: the control loop in its own thread at 1 kHz and the operator state
machine around it (:mod:`app.station.state`), publishing the telemetry
(:mod:`app.station.telemetry`) that the API, the WebSocket and the scene read; attract mode
decides in :mod:`app.station.attract`, the real-time OS calls are :mod:`app.realtime`'s.

Threads (design.md "Blocks, contracts, threads"): the loop thread owns the control loop
and every piece of controller state. Everything else only *asks*: :meth:`StationRuntime.submit`
puts a request on a queue, the loop applies it at the next tick boundary and resolves
the returned future with an :class:`Outcome`. Readers take the latest
:class:`Snapshot` (one attribute read) and copy ring buffers under a short lock.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from typing import Any

from app.bounce.events import Apex, BounceEstimate, BouncerEvent, Impact, Lost
from app.plant import Fault, LinkStats, PacedPlant, PlantSpec
from app.realtime import (
    ChosenCollections,
    hold_cpu_wake_latency,
    lock_memory,
    quiet_collector,
    request_fifo,
)
from app.recording.live import LiveRecorder, RecordingPlan
from app.station.attract import AttractMode, AttractPlan
from app.station.contracts import (
    PhaseReportingLoop,
    PhaseTimedLoop,
    PlantLoop,
    ResettableLoop,
    SidewaysLoop,
    StationLoop,
    Tick,
)
from app.station.limits import OperatorLimits
from app.station.pacing import Pacer
from app.station.startup import StartUp, late_fault, skip_backlog
from app.station.state import (
    ALLOWED,
    Action,
    FaultBook,
    OperatorSettings,
    Outcome,
    Request,
    StationState,
)
from app.station.telemetry import LatestTick, Snapshot, Telemetry, event_record, jsonable, numbers
from app.station.timing import PUBLISH, REQUESTS, PeriodStats, TickRecord

RESET_ANSWER_S = 0.5
"""A reset is answered once the plant's next samples show no error; none this long after
it, and the reset did not take (a robot that does not answer)."""

NOTE_HOLD_S = 5.0
"""A warning (e.g. a setpoint limited by the guard) stays on the operator's list this long
after it last occurred: long enough to read, short enough not to look permanent."""


class StationRuntime:
    """The loop thread and state machine around one control loop.

    ``tick_once`` runs one tick (requests, step, events, snapshot): the paced thread
    started by :meth:`start` calls it every ``period_s`` on absolute deadlines; tests
    may call it directly.
    """

    def __init__(
        self,
        loop: StationLoop,
        spec: PlantSpec,
        *,
        period_s: float = 0.001,
        realtime: bool = True,
        realtime_priority: int = 50,
        cpu_idle_poll: bool = False,
        attract: AttractPlan | None = None,
        initial: OperatorSettings | None = None,
        force_trace_s: float = 4.0,
        on_close: Callable[[], None] | None = None,
        on_tick: Callable[[StationRuntime], None] | None = None,
        snapshot_every: int = 1,
        startup: StartUp | None = None,
        recording: RecordingPlan | None = None,
    ) -> None:
        self.loop = loop
        self._startup = startup if startup is not None else StartUp()
        """Until the plant's samples flow, its errors are shown, not latched."""
        self._plant = loop.plant if isinstance(loop, PlantLoop) else None
        self._plant_paces = isinstance(self._plant, PacedPlant) and bool(self._plant.paces_loop)
        """The bridge: ``read`` waits for the target's samples, which are the clock."""
        self._link_stats = self._plant if isinstance(self._plant, LinkStats) else None
        self._phase = loop if isinstance(loop, PhaseReportingLoop) else None
        self._link: tuple[tuple[str, float], ...] = ()
        self.spec = spec
        self.limits = OperatorLimits.from_spec(spec)
        self.period_s = period_s
        self._realtime = realtime
        self._priority = realtime_priority
        self._cpu_idle_poll = cpu_idle_poll
        self._cpu_latency_fd: int | None = None
        self._attract_mode = AttractMode(attract if spec.can_drop_ball else None)
        self._on_close = on_close
        self._on_tick = on_tick
        self.recorder = LiveRecorder(recording) if recording is not None else None
        """The flight recorder (``tflex serve --record-dir``): ticks, states, actions."""
        self._snapshot_every = max(1, snapshot_every)
        """Ticks between snapshots; the loop process publishes every few ticks anyway,
        so it makes one only for those (and at every state change)."""

        self._requests: queue.SimpleQueue[tuple[Request, Future[Outcome]]] = queue.SimpleQueue()
        self._resets: list[Future[Outcome]] = []
        self._reset_until = 0
        self._state = StationState.IDLE
        self._settings = initial or OperatorSettings()
        self._bounces = 0
        self._faults = FaultBook(max(1, round(NOTE_HOLD_S / period_s)))
        self._awaiting_pin = False
        self._ticks = 0
        self._idle_since = 0
        self._latest = LatestTick()
        self._flight: tuple[float, float, float] | None = None
        self.telemetry = Telemetry(max(16, int(force_trace_s / period_s)))
        self.force_trace = self.telemetry.force_trace

        self._times = TickRecord()
        if isinstance(loop, PhaseTimedLoop):  # the control loop's blocks and the runtime's
            self._times.phases = loop.phases
        self._work_ns = 0  # this tick's requests and control loop
        self._collections: ChosenCollections | None = None
        self.memory = "as the OS sets it"
        self.scheduling = "not started"

        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._dirty = False  # a state change since the last snapshot
        self._snapshot = self._make_snapshot()

    # ---- what other threads call -------------------------------------------------
    def submit(self, request: Request) -> Future[Outcome]:
        """Queue a request; the loop resolves the future at the next tick boundary."""
        fut: Future[Outcome] = Future()
        self._requests.put((request, fut))
        return fut

    def snapshot(self) -> Snapshot:
        return self._snapshot

    @property
    def running(self) -> bool:
        return self._running.is_set()

    def events_since(self, seq: int) -> tuple[list[dict[str, Any]], int]:
        """Events with a sequence number above ``seq`` (oldest first), and the newest."""
        return self.telemetry.events_since(seq)

    @property
    def event_seq(self) -> int:
        return self.telemetry.event_seq

    def apex_history(self) -> list[tuple[float, float, float]]:
        """(station time, apex, reference) of the recent bounces."""
        return self.telemetry.apex_history()

    def period_stats(self) -> PeriodStats:
        if self._collections is not None:
            return self._times.stats(
                self.scheduling, f"{self.memory}; {self._collections.describe()}"
            )
        return self._times.stats(self.scheduling, self.memory)

    def reset_stats(self) -> None:
        """Forget the recorded periods (a benchmark starts its window here)."""
        self._times.reset()

    def run_here(self) -> None:
        """Run the paced loop in the calling thread until :meth:`request_stop` (the loop
        process runs it in its main thread, so that no other Python thread shares it),
        its memory locked and the collector out of the ticks (:mod:`app.realtime`)."""
        _, locked = lock_memory() if self._realtime else (False, "memory not locked")
        self.memory = f"{locked}; {quiet_collector()}"
        self._collections = ChosenCollections()
        self._running.set()
        self._run()

    def request_stop(self) -> None:
        """Make the paced loop return after the current tick (from any thread)."""
        self._running.clear()

    def start(self) -> None:
        if self._thread is not None:
            return
        self._running.set()
        if self.recorder is not None:
            self.recorder.start()
        self._thread = threading.Thread(target=self._run, name="station-loop", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the thread, send the platform to neutral, release the plant."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with contextlib.suppress(Exception):
            self.loop.stop()
        if self._on_close is not None:
            self._on_close()
        if self.recorder is not None:
            self.recorder.close()
        if self._cpu_latency_fd is not None:
            os.close(self._cpu_latency_fd)  # the CPUs may sleep deeply again
            self._cpu_latency_fd = None
        # Anyone still waiting gets an answer.
        while True:
            try:
                _, fut = self._requests.get_nowait()
            except queue.Empty:
                break
            fut.set_result(Outcome(False, self._state, "the station is shutting down"))
        for fut in self._resets:
            if not fut.done():
                fut.set_result(Outcome(False, self._state, "the station is shutting down"))
        self._resets.clear()

    # ---- the loop thread ---------------------------------------------------------
    def _set_scheduling(self) -> None:
        if not self._realtime:
            self.scheduling = "normal (realtime disabled in settings)"
            return
        _, self.scheduling = request_fifo(self._priority)
        if self._cpu_idle_poll and self._cpu_latency_fd is None:
            self._cpu_latency_fd, how = hold_cpu_wake_latency(0)
            self.scheduling += f"; {how}"

    def _run(self) -> None:
        """The paced loop (:class:`Pacer`); the schedule starts when the station has
        (:class:`StartUp`): a start's first ticks are not late."""
        self._set_scheduling()
        self._skip_backlog()
        pacer = Pacer(round(self.period_s * 1e9), self._plant_paces, self._times)
        while self._running.is_set():
            pacer.begin()
            self.tick_once()
            mid = pacer.start + self._work_ns  # its requests and control loop done
            behind = pacer.end(mid, self._latest.plant_time, self._state, self._startup.active)
            if behind:
                self._note(late_fault(behind, self._plant_paces, self.period_s))
            if self._collections is not None and self._state is StationState.IDLE:
                self._collections.maybe()  # nothing at stake: the rare cycle freed
            pacer.wait()

    def _skip_backlog(self) -> None:
        """What a robot queued before the loop started is old (:func:`skip_backlog`)."""
        if self._plant_paces and self._plant is not None:
            skip_backlog(self._plant, self._plant_faults)

    def tick_once(self) -> None:
        """One tick: apply queued requests, step the control loop, take its events and
        faults, run attract mode, publish the snapshot (and ``on_tick``); each block's
        time goes to the tick's :class:`PhaseClock`."""
        phases = self._times.phases
        t0 = time.perf_counter_ns()
        self._apply_requests()
        phases.add(REQUESTS, time.perf_counter_ns() - t0)
        try:
            tick = self.loop.step()
        except Exception as exc:  # a bug below the loop: a fault, and the loop goes on
            tick = None
            if "loop.exception" not in self._faults.latched:
                traceback.print_exc()
            self._fault(Fault("loop.exception", f"control loop: {type(exc).__name__}: {exc}"))
        self._ticks += 1
        t1 = time.perf_counter_ns()
        if tick is not None:
            self._take_tick(tick)
            self._check_controller()
        self._answer_resets(tick)
        t2 = time.perf_counter_ns()
        self._attract()  # attract mode's actions are requests too
        t3 = time.perf_counter_ns()
        phases.add(REQUESTS, t3 - t2)
        self._work_ns = t3 - t0 - (t2 - t1)
        if self._ticks % self._snapshot_every == 0 or self._dirty:
            self._snapshot = self._make_snapshot()
            self._dirty = False
        if self._on_tick is not None:
            self._on_tick(self)
        phases.add(PUBLISH, time.perf_counter_ns() - t3 + t2 - t1)
        phases.end_tick()

    def _apply_requests(self) -> None:
        while True:
            try:
                req, fut = self._requests.get_nowait()
            except queue.Empty:
                return
            try:
                out = self._apply(req)
            except Exception as exc:  # a loop method failing must not kill the thread
                self._fault(Fault("station.request", f"{req.action} failed: {exc}"))
                out = Outcome(False, self._state, f"{req.action} failed: {exc}")
            self._dirty = True  # whoever asked sees the result in the next snapshot
            if self.recorder is not None:
                self.recorder.action(
                    action=str(req.action), operator=req.operator, accepted=out.accepted,
                    settings=jsonable(req.settings), reason=out.reason,
                )  # fmt: skip
            if req.action is Action.RESET and out.accepted:
                self._resets.append(fut)  # answered once the plant shows it came back
            elif not fut.done():
                fut.set_result(out)

    def _apply(self, req: Request) -> Outcome:
        if req.operator:
            # The operator takes over (any action or settings change): a demo run ends,
            # the operator's settings are back, and attract mode waits again.
            self._attract_mode.operator_acted(self._ticks)
            if req.action is not Action.SETTINGS:
                self._startup.end()  # from the operator's first action, errors latch
            if self._attract_mode.active:
                demo = self._settings
                self._end_attract()
                if req.action is Action.STOP:
                    return Outcome(True, self._state)  # stopping the demo is the handover
                if req.settings is not None:
                    s = AttractMode.handover(demo, req.settings, self._settings)
                    req = Request(req.action, s, req.operator)
        a = req.action
        if a not in ALLOWED[self._state]:
            return Outcome(False, self._state, f"{a} is not allowed in state {self._state}")
        if a is Action.SETTINGS:
            assert req.settings is not None
            return self._apply_settings(req.settings)
        if a is Action.ARM:
            self.loop.set_reference(self._settings.reference_height)
            self.loop.arm(self._settings.drop_height)
            self._bounces = 0
            self.telemetry.clear_apexes()
            self._set_state(StationState.ARMED)
        elif a is Action.DROP:
            released = self.loop.drop()
            self._awaiting_pin = not released
            if released:
                self._set_state(StationState.BOUNCING)
        elif a is Action.STOP:
            self.loop.stop()
            self._set_state(StationState.STOPPED)
        elif a is Action.ESTOP:
            self.loop.stop()
            self._set_state(StationState.ESTOP)
        elif a is Action.RESET:
            return self._reset()
        return Outcome(True, self._state)

    def _reset(self) -> Outcome:
        """Plant and controller back to the start; the answer waits for the plant's next
        samples (:meth:`_answer_resets`). A plant that fails to reset is a fault."""
        self._faults.latched.clear()
        self._awaiting_pin = False
        try:
            self._to_idle()
        except Exception as exc:
            f = Fault("station.reset", f"reset failed: {type(exc).__name__}: {exc}")
            self._fault(f)
            return Outcome(False, self._state, f.message, unavailable=True)
        self._reset_until = self._ticks + max(1, round(RESET_ANSWER_S / self.period_s))
        return Outcome(True, self._state)

    def _answer_resets(self, tick: Tick | None) -> None:
        """Answer the resets applied: refused with the reason when an error came back
        since (the plant still reports it), accepted once the plant delivered samples
        without one; no sample by ``RESET_ANSWER_S`` after the reset is a fault."""
        if not self._resets:
            return
        if not self._faults.latched and tick is not None and len(tick.batch):
            out = Outcome(True, self._state)
        elif not self._faults.latched and self._ticks < self._reset_until:
            return
        else:
            if not self._faults.latched:
                self._fault(
                    Fault("station.reset", f"no sample from the plant within {RESET_ANSWER_S:g} s")
                )
            why = "; ".join(f"{f.code}: {f.message}" for f in self._faults.latched.values())
            out = Outcome(False, self._state, f"the reset did not take: {why}", unavailable=True)
        for fut in self._resets:
            if not fut.done():
                fut.set_result(out)
        self._resets.clear()
        self._dirty = True

    def _check_controller(self) -> None:
        """The station shows armed or bouncing only while its controller is: one that went
        idle under it (it plans no more bounces) is a fault, never a silent state."""
        if self._state not in (StationState.ARMED, StationState.BOUNCING):
            return
        if self._phase is not None and self._phase.controller_phase == "idle":
            msg = f"the controller went idle while the station was {self._state}"
            self._fault(Fault("controller.idle", msg))

    def _apply_settings(self, s: OperatorSettings) -> Outcome:
        old = self._settings
        if (s.mode != old.mode or s.drop_height != old.drop_height) and (
            self._state is not StationState.IDLE
        ):
            return Outcome(
                False,
                self._state,
                f"mode and drop_height change only in state idle (now {self._state})",
            )
        if s.reference_height != old.reference_height:
            self.loop.set_reference(s.reference_height)
        if s.x_target != old.x_target and isinstance(self.loop, SidewaysLoop):
            self.loop.set_target(s.x_target)
        if s.mode != old.mode and isinstance(self.loop, SidewaysLoop):
            self.loop.set_mode(s.mode)
        self._settings = s
        self._event("settings", {"settings": jsonable(s)})
        return Outcome(True, self._state)

    def _set_state(self, new: StationState) -> None:
        if new is self._state:
            return
        if new is not StationState.BOUNCING:
            self._flight = None
        old = self._state
        self._state = new
        self._dirty = True
        if new is StationState.IDLE:
            self._idle_since = self._ticks
        self._event("state", {"from": str(old), "to": str(new)})
        if self.recorder is not None:
            self.recorder.state(**{"from": str(old), "to": str(new)})

    def _fault(self, f: Fault) -> None:
        first = f.code not in self._faults.latched
        self._faults.latched[f.code] = f
        if first:
            self._event("fault", {"code": f.code, "message": f.message, "severity": f.severity})
        if f.severity == "estop" and self._state is not StationState.ESTOP:
            self._stop_platform()
            self._set_state(StationState.ESTOP)
        elif f.severity == "error" and self._state not in (
            StationState.ESTOP,
            StationState.FAULT,
        ):
            self._stop_platform()
            self._set_state(StationState.FAULT)

    def _stop_platform(self) -> None:
        """Platform to neutral; a failure to do so is itself reported, never raised."""
        try:
            self.loop.stop()
        except Exception as exc:
            code = "loop.stop"
            if code not in self._faults.latched:
                self._faults.latched[code] = Fault(
                    code, f"stop failed: {type(exc).__name__}: {exc}"
                )
                self._event("fault", {"code": code, "message": str(exc), "severity": "error"})

    def _event(self, kind: str, data: dict[str, Any]) -> None:
        rec = {"kind": kind, "plant_time": self._latest.plant_time, **data}
        self._push(rec)

    def _push(self, rec: dict[str, Any]) -> None:
        rec["wall_time"] = time.time()  # loop-to-client latency of events (benchmark)
        self.telemetry.push_event(rec)

    def _take_tick(self, tick: Tick) -> None:
        if self.recorder is not None and len(tick.batch):
            self.recorder.offer(tick)
        states = tick.states
        self._latest.take(states, tick.batch, self.spec.sensing == "joint", self.force_trace)
        for ev in tick.events:
            rec = event_record(ev)
            rec.setdefault("plant_time", self._latest.plant_time)
            self._push(rec)
            self._take_event(ev)
        if self._startup.active:
            error = any(f.severity in ("error", "estop") for f in tick.faults)
            self._startup.observe(self._latest.plant_time if len(states) else None, error)
        self._plant_faults(tick.faults)

    def _take_event(self, ev: BouncerEvent) -> None:
        """What the controller's events change: the first impact after a drop by hand
        (the robot's pin) starts the bouncing; apexes, bounces and the flight are counted
        and shown while bouncing; a lost ball ends it."""
        bouncing = self._state is StationState.BOUNCING
        match ev:
            case Impact():
                if self._state is StationState.ARMED and self._awaiting_pin:
                    self._awaiting_pin = False
                    self._set_state(StationState.BOUNCING)
            case Apex() if bouncing and math.isfinite(ev.apex):
                # stamped with the station's time (ticks since it started), which a
                # reset does not restart as it does the plant's clock
                self.telemetry.add_apex(
                    self._ticks * self.period_s, float(ev.apex), self._settings.reference_height
                )
            case BounceEstimate():
                if bouncing:
                    self._bounces += 1  # a bounce the controller itself estimated
                flight = (float(ev.t_o), float(ev.z_o), float(ev.v_o))
                # no estimate to show where one is not finite (NaN)
                self._flight = flight if all(math.isfinite(x) for x in flight) else None
            case Lost() if bouncing:
                self.loop.stop()
                self._set_state(StationState.LOST)

    def _plant_faults(self, faults: Sequence[Fault]) -> None:
        """Errors and e-stops change the state; while the station starts, an error is
        only shown (:class:`StartUp`); info and warnings are shown."""
        for f in faults:
            if f.severity == "estop" or (f.severity == "error" and not self._startup.active):
                self._fault(f)
            else:
                self._note(f)

    def _note(self, f: Fault) -> None:
        """Info and warning faults change no state; they are shown while they recur and
        for ``NOTE_HOLD_S`` after (an event each time one appears anew)."""
        if self._faults.note(f, self._ticks):
            self._event("fault", {"code": f.code, "message": f.message, "severity": f.severity})

    # ---- attract mode ------------------------------------------------------------
    def _attract(self) -> None:
        mode = self._attract_mode
        if mode.plan is None:
            return
        if mode.active:
            verdict = mode.verdict(self._state, self._ticks)
            if verdict == "end":
                self._end_attract()
            elif verdict == "abandon":
                self._restore_settings()
            return
        s = mode.next_run(self._state, self._ticks, self._idle_since, self._settings, self.limits)
        if s is None:
            return
        self._event("attract", {"active": True, "reference_height": s.reference_height})
        for a in (Action.SETTINGS, Action.ARM, Action.DROP):
            out = self._apply(Request(a, s if a is Action.SETTINGS else None, False))
            if not out.accepted:
                self._end_attract()
                return

    def _restore_settings(self) -> None:
        """A demo run is over: the operator's settings (saved at its start) are back."""
        saved = self._attract_mode.restore()
        if saved is None or saved == self._settings:
            return
        if saved.reference_height != self._settings.reference_height:
            self.loop.set_reference(saved.reference_height)
        self._settings = saved
        self._event("settings", {"settings": jsonable(saved)})

    def _end_attract(self) -> None:
        if self._state in (StationState.ARMED, StationState.BOUNCING):
            self.loop.stop()
            self._set_state(StationState.STOPPED)
        if self._state in (StationState.LOST, StationState.STOPPED):
            # Between demo runs the platform only returns to neutral (on its way already:
            # each way into lost or stopped sent it; a second ramp cost a tick ~10 ms):
            # the next drop places the ball again, the plant keeps its clock (no reset).
            self._set_state(StationState.IDLE)
        self._restore_settings()
        self._event("attract", {"active": False})

    def _next_demo_s(self) -> float | None:
        ticks = self._attract_mode.starts_in(self._state, self._ticks, self._idle_since)
        return None if ticks is None else ticks * self.period_s

    def _to_idle(self) -> None:
        """Plant and controller back to the start (the loop's ``reset`` when it has one:
        platform at neutral, no ball), then idle."""
        if isinstance(self.loop, ResettableLoop):
            self.loop.reset()
        else:
            self.loop.stop()
        self._set_state(StationState.IDLE)

    # ---- snapshot ----------------------------------------------------------------
    def _make_snapshot(self) -> Snapshot:
        if self._link_stats is not None and self._ticks % 200 == 0:
            self._link = numbers(self._link_stats.stats())
        return Snapshot(
            seq=self._ticks,
            wall_time=time.time(),
            plant_time=self._latest.plant_time,
            state=self._state,
            settings=self._settings,
            bounces=self._bounces,
            last_apexes=self.telemetry.last_apexes(10),
            platform_pose=self._latest.pose,
            ball_position=self._latest.ball,
            joints=self._latest.joints,
            ball_flight=self._flight,
            contact_force=self._latest.force,
            faults=self._faults.shown(self._ticks),
            attract=self._attract_mode.active,
            next_demo_s=self._next_demo_s(),
            allowed=tuple(sorted(str(a) for a in ALLOWED[self._state])),
            awaiting_pin=self._awaiting_pin,
            link=self._link,
        )
