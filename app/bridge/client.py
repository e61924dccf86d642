"""The station's end of the bridge: :class:`BridgePlant`, a Plant over UDP, and
:func:`connect`, which opens the link, shakes hands with the target and returns the plant.

Every datagram both ways is authenticated with the link's pre-shared key in a session
bound to fresh nonces (app.bridge.session); what fails is dropped and counted and
changes nothing, and a run of it is a warning (``link.unauthenticated``).

``read()`` blocks (at most ``read_timeout``) until samples arrive: the target is the
clock. It returns every sample that arrived since the previous read, in time order
(duplicates, reordered and stale samples dropped and counted), bounded by
``queue_max``. ``command(horizon)`` merges the horizon into the plan (app.plant rule)
and sends the plan's next ``window`` seconds at once; ``read`` re-sends the window
every ``resend_interval`` so a lost datagram costs nothing and the target's 50 ms
setpoint timeout means a silent station. Datagrams from any address but the target's
are ignored and counted. Faults are data in every batch (see :meth:`BridgePlant.read`).

The plant's parts: the link (app.bridge.station_link: socket and session), its
accounting (app.bridge.link), the command queue (app.bridge.commands) and the
handshake (app.bridge.handshake).
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
from collections import deque

import numpy as np

from app.bridge.auth import BridgeKey
from app.bridge.clock import REAL_CLOCK, Address, Clock, Periodic
from app.bridge.commands import CommandQueue, Queued
from app.bridge.config import BridgeConfig, BridgeParams, BridgeStats, make_bridge, parse_hostport
from app.bridge.handshake import SERVES_ANOTHER, Introduction, introduce
from app.bridge.protocol import (
    ERROR_FAULT_CODES,
    MAX_POINTS,
    SEVERITIES,
    Busy,
    Command,
    DropBall,
    ErrorReport,
    Heartbeat,
    MsgType,
    SampleBatchMsg,
    SetpointHorizonMsg,
    Spec,
    Status,
    max_points,
)
from app.bridge.session import Opened
from app.bridge.station_link import RECEIVE_LIMIT, StationLink
from app.bridge.status import StatusWatch
from app.bridge.track import SetpointTrack, window_rows
from app.bridge.udp import BridgeError
from app.plant import Fault, FloatArray, PlantSpec, SampleBatch, SetpointHorizon

__all__ = [
    "BridgeConfig",
    "BridgeError",
    "BridgeParams",
    "BridgePlant",
    "BridgeStats",
    "connect",
    "make_bridge",
    "parse_hostport",
]


def connect(
    target: tuple[str, int],
    local: tuple[str, int] | None = None,
    spec: PlantSpec | None = None,
    *,
    config: BridgeConfig | None = None,
    clock: Clock = REAL_CLOCK,
    key: BridgeKey | None = None,
) -> BridgePlant:
    """The bridge plant to the target at ``target``: the link opened (bound to ``local``,
    else to the interface that reaches the target; ``key``, else app.bridge.auth's
    ``load_key``), a HELLO sent, and the target's SPEC awaited for ``hello_timeout``
    unless ``spec`` is given. Raises :class:`BridgeError` if the target cannot be
    reached, refuses, or does not answer."""
    cfg = config or BridgeConfig()
    link = StationLink(target, local, key, clock, 1 if cfg.enable else 0)
    link.hello(link.t_open)
    intro = None
    if spec is None:
        intro = introduce(link, cfg)
        spec = dataclasses.replace(intro.spec, name=f"bridge:{intro.spec.name}")
    return BridgePlant(link, spec, intro, config=cfg)


AWAY_NS = 10_000_000
"""Between two reads of the socket more than this (10 ms, twice the longest a read
blocks) is the station's own absence (app.bridge.client.BridgePlant.silence)."""


def _never() -> bool:
    return False


class BridgePlant:
    """The real T-Flex (or a virtual target) as a Plant, over the bridge protocol.

    Made by :func:`connect`, on an open ``link``: ``spec`` is the station's (given, or
    the target's own as the handshake's ``introduction`` brought it). The target is the
    clock: a loop on this plant should not sleep between iterations (``paces_loop``),
    :meth:`read` blocks until the next samples arrive.
    """

    paces_loop = True

    def __init__(
        self,
        link: StationLink,
        spec: PlantSpec,
        introduction: Introduction | None = None,
        *,
        config: BridgeConfig | None = None,
    ) -> None:
        self.config = cfg = config or BridgeConfig()
        self._link = link
        self._clock = link.clock
        self.target = link.target
        self._account = link.account
        self._c = link.account.counters
        self._io = link.io  # socket sends and the plan: loop and keepalive threads
        self._spec = dataclasses.replace(spec, lookahead=False, horizon=None)
        self._init_state(introduction)
        if introduction is not None:
            for got, arrival in introduction.early:  # what came with the SPEC, in order
                self._dispatch(got, arrival)
        self._loop_alive = self._clock.now()
        self._loop_thread: int | None = None  # native id of the thread that reads
        if cfg.enable:
            self.enable()
        self._keepalive: Periodic | None = None
        if cfg.keepalive:
            self._ka_last = self._clock.now()
            self._keepalive = self._clock.every(
                cfg.resend_interval / 2, self._keepalive_once, "bridge-keepalive"
            )

    def _init_state(self, intro: Introduction | None) -> None:
        cfg = self.config
        self._closed = threading.Event()
        self._horizon_id = 0
        tries = max(1, int(cfg.reset_timeout / cfg.command_retry))
        self._commands = CommandQueue(cfg.command_retry, tries)
        self._track = SetpointTrack()
        self._pending: deque[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = deque()
        self._events: deque[Fault] = deque(maxlen=32)
        self._last_t = -math.inf
        self._boot: int | None = None if intro is None else intro.boot
        # the newest target time seen (SPEC, batches)
        self._target_time = -math.inf if intro is None else intro.target_time
        self._status = 0
        self._watch = StatusWatch()
        self._target_spec: PlantSpec | None = None if intro is None else intro.spec
        self._simulated = False if intro is None else intro.simulated
        self._last_sample = -math.inf
        self._open_ns = self._clock.ns()
        self._last_arrival: int | None = None  # kernel stamp (ns) of the newest samples
        self._checked = self._open_ns  # ns: every datagram that arrived before is read
        self._excused = 0  # ns of the station's own absences since the newest samples
        self._last_heartbeat = self._link.t_open
        self._last_send_sp = -math.inf
        self._watchdog_active = False
        self._resp_arrival: int | None = None  # oldest arrival in the last batch read
        self._pending_arrival: int | None = None  # oldest arrival not yet read
        self._last_error: str | None = None

    # ------------------------------------------------------------------- Plant

    @property
    def spec(self) -> PlantSpec:
        return self._spec

    @property
    def local_address(self) -> tuple[str, int]:
        return self._link.address

    @property
    def simulated(self) -> bool:
        """The target said it is a simulator (its SPEC)."""
        return self._simulated

    def read(self, until: float | None = None) -> SampleBatch:
        """The samples that arrived since the previous read (blocking up to
        ``read_timeout`` for the first). ``until`` is ignored (the target is the clock).

        Faults in the batch: conditions active now (``bridge.watchdog``,
        ``bridge.version``, ``bridge.setpoint_timeout``, ``bridge.estop``,
        ``bridge.target_fault``, ``bridge.disabled``, ``bridge.not_tracking``: the
        status bits of the newest batch, app.bridge.status) and, once each, events
        since the previous read (``bridge.restart``, the target's ERROR reports,
        unacknowledged commands).
        """
        now = self._clock.now()
        self._loop_alive = now
        self._loop_thread = threading.get_native_id()
        self._link.receive(0.0, self._on_datagram, _never)  # a backlog first: the plan is
        self._housekeeping(self._clock.now())  # re-sent from the newest sample's time
        if not self._pending:
            self._link.receive(
                self._clock.now() + self.config.read_timeout, self._on_datagram, self._has_samples
            )
        self._drain()
        return self._take_batch()

    def _drain(self) -> None:
        """Read whatever is waiting, and note when: every datagram that had arrived by
        then is read (the watchdog judges the target's silence up to that moment, on the
        kernel's receive stamps, not by when this process got to run)."""
        checked = self._clock.ns()
        previous = self._checked
        got = self._link.receive(0.0, self._on_datagram, _never)
        if got < RECEIVE_LIMIT:
            last = self._open_ns if self._last_arrival is None else self._last_arrival
            if last < previous:  # nothing came while the station was away: not held
                self._excused += max(0, checked - previous - AWAY_NS)  # against the target
            self._checked = checked

    def command(self, horizon: SetpointHorizon) -> None:
        """Send the next ``window`` of ``horizon`` at once, then merge it into the plan
        (app.plant rule) that :meth:`read` keeps re-sending."""
        if len(horizon) == 0:
            return
        t_from = max(float(horizon.t[0]), self._last_t + self._spec.tick)
        tw = horizon.twist if len(horizon.twist) else None
        cfg = self.config
        rows = window_rows(
            horizon.t, horizon.pose, tw, t_from, cfg.max_parts * MAX_POINTS, t_from + cfg.window
        )
        with self._io:  # no re-send of the old plan between this send and the merge
            departed = self._send_rows(rows)
            self._track.replace(horizon)
        arrival = self._resp_arrival
        if arrival is not None:
            self._resp_arrival = None
            self._account.response((departed - arrival) * 1e-9)

    def drop_ball(self, height: float, x: float = 0.0, y: float = 0.0) -> bool:
        """False on the real robot (the operator pulls the tube's pin). A simulation
        target (SPEC says it can drop a ball) gets a DROP_BALL and True is returned."""
        if not all(math.isfinite(v) for v in (height, x, y)) or height < 0:
            raise ValueError(f"drop height {height} m at ({x}, {y}): must be finite, >= 0")
        if not self._spec.can_drop_ball:
            return False
        cmd_id = self._commands.number()
        self._queue(DropBall(cmd_id, self._link.station_time(), height, x, y))
        return True

    def reset(self) -> None:
        """RESET the target (latched faults cleared, platform to neutral, no ball on a
        simulator) and wait up to ``reset_timeout`` for its acknowledgement."""
        self._commands.clear()
        with self._io:
            self._track.clear()
        self._events.clear()
        self._pending.clear()
        self._pending_arrival = None
        reset_id = self._command(MsgType.RESET)
        if self.config.enable:
            self.enable()
        deadline = self._clock.now() + self.config.reset_timeout
        while self._clock.now() < deadline and self._commands.waiting(reset_id):
            self._housekeeping(self._clock.now())
            until = min(deadline, self._clock.now() + self.config.command_retry)
            self._link.receive(until, self._on_datagram, _never)

    def close(self) -> None:
        """DISABLE the target (it ramps to neutral) and close the socket."""
        if self._closed.is_set():
            return
        self._closed.set()
        if self._keepalive is not None:
            self._keepalive.cancel()
        cmd_id = self._commands.number()
        self._link.send(Command(MsgType.DISABLE, cmd_id, self._link.station_time()))
        self._link.close()

    # ------------------------------------------------------------ more commands

    def enable(self) -> None:
        self._command(MsgType.ENABLE)

    def disable(self) -> None:
        self._command(MsgType.DISABLE)

    def estop(self) -> None:
        """ESTOP ahead of every queued command; the target latches it until RESET."""
        self._commands.clear()
        self._command(MsgType.ESTOP)
        self._housekeeping(self._clock.now())

    # ------------------------------------------------------------------ stats

    def stats(self) -> BridgeStats:
        c = self._c
        a = self._account
        now = self._clock.now()
        resp = a.response_times()
        has_resp = len(resp) > 0
        lost = c.lost
        age = None if self._last_sample == -math.inf else now - self._last_sample
        key = self._link.key
        return BridgeStats(
            target=f"{self.target[0]}:{self.target[1]}",
            connected=age is not None and age <= self.config.watchdog,
            boot=self._boot,
            target_status=self._status,
            target_state=tuple(str(s.name) for s in Status if s.name and self._status & int(s)),
            datagrams_in=c.datagrams_in,
            samples_in=c.samples_in,
            batches_expected=c.expected,
            batches_lost=lost,
            loss=lost / c.expected if c.expected else 0.0,
            duplicates=c.duplicates,
            reordered=c.reordered,
            stale_samples=c.stale,
            samples_missing=c.missing,
            overflow=c.overflow,
            garbage=c.garbage,
            wrong_version=c.wrong_version,
            unauthenticated=c.unauthenticated,
            replayed=c.replayed,
            foreign=c.foreign,
            restarts=c.restarts,
            watchdog_active=self._watchdog_active,
            watchdog_trips=c.watchdog_trips,
            last_sample_age=age,
            latency=a.latency,
            rtt_min=a.rtt_min,
            jitter=a.jitter,
            response_p50=float(np.percentile(resp, 50)) if has_resp else None,
            response_p99=float(np.percentile(resp, 99)) if has_resp else None,
            response_count=len(resp),
            stall_max=a.stall_max,
            setpoint_datagrams=c.setpoint_datagrams,
            commands_sent=c.commands_sent,
            target_errors=c.target_errors,
            last_error=self._last_error,
            key=f"{'development key' if key.dev else 'key file'}, id {key.key_id}",
        )

    def response_times(self) -> FloatArray:
        """From each sample batch's arrival to the departure of the setpoint that
        answered it (s), oldest first."""
        return self._account.response_times()

    def clear_response_times(self) -> None:
        """Forget the response times and the longest stall (a benchmark's warm-up)."""
        self._account.clear_response_times()

    # ---------------------------------------------------------------- sending

    def _command(self, kind: MsgType) -> int:
        cmd_id = self._commands.number()
        self._watch.commanded(kind, cmd_id)
        self._queue(Command(kind, cmd_id, self._link.station_time()))
        return cmd_id

    def _queue(self, msg: Queued) -> None:
        self._commands.push(msg)
        self._pump_commands(self._clock.now())

    def _pump_commands(self, now: float) -> None:
        """Send the head of the command queue when it is due (app.bridge.commands)."""
        msg, faults = self._commands.due(now)
        self._events.extend(faults)
        if msg is not None:
            self._c.commands_sent += 1
            self._link.send(msg)

    def _send_window(self, t_from: float) -> None:
        cfg = self.config
        with self._io:
            if len(self._track) == 0:
                return
            rows = self._track.window_rows(t_from, cfg.max_parts * MAX_POINTS, t_from + cfg.window)
            self._send_rows(rows)

    def _keepalive_once(self) -> None:
        """Every ``resend_interval / 2`` (a thread of its own on the real clock): the
        plan window again if the loop has not sent one lately, while the loop is alive
        and the robot seen. Measures the longest the process went unscheduled."""
        cfg = self.config
        now = self._clock.now()
        self._follow_loop_scheduling()
        self._account.woke(now - self._ka_last - cfg.resend_interval / 2)
        self._ka_last = now
        if self._closed.is_set():
            return
        if now - self._loop_alive > cfg.loop_stall or self._watchdog_active:
            return  # loop stalled, or the robot unseen: let the target's timeout act
        with self._io:
            if now - self._last_send_sp >= cfg.resend_interval:
                self._send_window(self._last_t + self._spec.tick)

    def _follow_loop_scheduling(self) -> None:
        """The re-sending thread takes the loop thread's scheduling (SCHED_FIFO and its
        priority, where the loop has it): holding the GIL at the normal scheduler, it
        would be preempted by every busy process while the real-time loop waits for it
        (after a stall both wake at once, and the plan's re-send then came late)."""
        tid = self._loop_thread
        if tid is None:
            return
        try:
            policy, param = os.sched_getscheduler(tid), os.sched_getparam(tid)
            if (policy, param.sched_priority) != (
                os.sched_getscheduler(0),
                os.sched_getparam(0).sched_priority,
            ):
                os.sched_setscheduler(0, policy, param)
        except (AttributeError, OSError):  # not Linux, not permitted, the loop gone
            self._loop_thread = None

    def _send_rows(self, rows: FloatArray) -> int:
        """Rows ``[t, pose[, twist]]`` as one horizon of up to ``max_parts`` datagrams;
        the departure of the first (the nearest setpoints) is what response times see."""
        twist = rows.shape[1] == 13
        per = max_points(twist)
        n = min(len(rows), self.config.max_parts * per)
        parts = max(1, math.ceil(n / per))
        self._horizon_id = (self._horizon_id + 1) & 0xFFFFFFFF
        st = self._link.station_time()
        departed = 0
        for k in range(parts):
            r = rows[k * per : min(n, (k + 1) * per)]
            msg = SetpointHorizonMsg(
                st, self._horizon_id, k, parts, r[:, 0], r[:, 1:7], r[:, 7:13] if twist else None
            )
            self._link.send(msg)
            self._c.setpoint_datagrams += 1
            departed = departed or self._clock.ns()
        self._last_send_sp = self._clock.now()
        return departed

    def _housekeeping(self, now: float) -> None:
        cfg = self.config
        link = self._link
        if now - self._last_sample > cfg.watchdog and now - link.last_hello >= cfg.hello_interval:
            link.hello(now)  # (re)connect: a restarted target needs to learn our address
        if now - self._last_heartbeat >= cfg.heartbeat_interval:
            self._last_heartbeat = now
            link.send(Heartbeat(link.station_time(), 1 if cfg.enable else 0))
        self._pump_commands(now)
        with self._io:
            if (
                len(self._track)
                and now - self._last_send_sp >= cfg.resend_interval
                and not self._watchdog_active  # never steer the robot blind
            ):
                self._send_window(self._last_t + self._spec.tick)

    # -------------------------------------------------------------- receiving

    def _has_samples(self) -> bool:
        return bool(self._pending)

    def _on_datagram(self, data: bytes, addr: Address, arrival: int) -> None:
        got = self._link.open(data, addr)
        if got is None:
            return
        if not isinstance(got.message, Busy):
            self._link.admit(got)
        self._dispatch(got, arrival)

    def _dispatch(self, got: Opened, arrival: int) -> None:
        """An opened datagram of the target's (admitted by the link, unless a BUSY)."""
        msg = got.message
        if isinstance(msg, Busy):
            self._on_busy()
        elif isinstance(msg, SampleBatchMsg):
            self._on_batch(msg, arrival, in_order=got.advance > 0)
        elif isinstance(msg, ErrorReport):
            self._on_error(msg)
        elif isinstance(msg, Spec):
            self._on_spec(msg)
        elif not isinstance(msg, Heartbeat):
            self._c.garbage += 1  # authentic, but a message only a station sends

    def _on_error(self, msg: ErrorReport) -> None:
        self._c.target_errors += 1
        code = msg.fault_code or ERROR_FAULT_CODES.get(msg.code, "bridge.target")
        self._last_error = f"{code}: {msg.message}"
        sev = msg.severity if msg.severity in SEVERITIES else "error"
        self._events.append(Fault(code, f"target: {msg.message}", sev))  # type: ignore[arg-type]

    def _on_busy(self) -> None:
        """BUSY after the handshake: the target refused a new session. (With a spec
        given and no SPEC heard yet there is no session to refuse.)"""
        if self._target_spec is not None:
            self._events.append(
                Fault("bridge.peer", f"the target refused a new session: {SERVES_ANOTHER}")
            )

    def _on_spec(self, msg: Spec) -> None:
        why = self._link.refuses(msg)
        if why is not None:
            if self._target_spec is not None:
                self._events.append(Fault("bridge.key", f"the station refuses the target: {why}"))
            return
        if self._boot is not None and (
            msg.boot != self._boot or msg.target_time < self._target_time
        ):
            self._restart(msg.boot)  # a new boot id, or the target's clock started again
        elif self._boot is None:
            self._boot = msg.boot
        self._target_time = msg.target_time
        self._target_spec = msg.spec
        self._simulated = msg.simulated
        mine = self._spec
        if mine.tick != msg.spec.tick or mine.sensing != msg.spec.sensing:
            self._events.append(
                Fault(
                    "bridge.spec",
                    f"target reports tick {msg.spec.tick} s, sensing {msg.spec.sensing}; "
                    f"the station runs {mine.tick} s, {mine.sensing}",
                    "error",
                )
            )

    def _restart(self, boot: int) -> None:
        """The target restarted (a new boot id, or its clock back at a new session): its
        clock, session and setpoints are gone."""
        self._c.restarts += 1
        self._events.append(
            Fault("bridge.restart", f"target restarted (boot {boot:#010x})", "error")
        )
        self._boot = boot
        self._watch.forget()
        self._last_t = -math.inf
        self._account.restarted()
        with self._io:
            self._track.clear()
        self._pending.clear()
        self._pending_arrival = None
        self._commands.clear()
        if self.config.enable:
            self.enable()

    def _on_batch(self, msg: SampleBatchMsg, arrival: int, in_order: bool) -> None:
        if self._boot is None:
            self._boot = msg.boot
        elif msg.boot != self._boot:
            self._restart(msg.boot)
        c = self._c
        self._ack(msg, arrival)
        if in_order:  # a reordered batch's status is old news
            self._target_time = msg.target_time
            self._status = msg.status
            self._watch.observe(msg.status)
            self._account.batch_arrived(arrival, msg.target_time)
        # samples strictly increase within a batch: the new ones are a suffix
        i = int(np.searchsorted(msg.t, self._last_t, side="right")) if len(msg) else 0
        n_fresh = len(msg) - i
        c.stale += i
        if n_fresh == 0:
            return
        c.samples_in += n_fresh
        t_last = float(msg.t[-1])
        if self._last_t > -math.inf:  # ticks spanned since the last delivered, less those
            span = round((t_last - self._last_t) / self._spec.tick)
            c.missing += max(0, span - n_fresh)
        self._last_t = t_last
        self._last_sample = self._clock.now()
        if self._last_arrival is None or arrival > self._last_arrival:
            self._last_arrival = arrival
            self._excused = 0
        if self._pending_arrival is None:
            self._pending_arrival = arrival
        self._pending.append((msg.t[i:], msg.q[i:], msg.qd[i:], msg.tau[i:]))

    def _ack(self, msg: SampleBatchMsg, arrival: int) -> None:
        done = self._commands.acknowledge(msg.cmd_ack)
        if done is not None:
            self._watch.acknowledged(done.cmd_id)
            if isinstance(done, Command) and done.kind is MsgType.RESET:
                self._last_t = -math.inf  # a simulator's clock may restart
                self._pending.clear()
                self._pending_arrival = None
            self._pump_commands(self._clock.now())
        self._account.acknowledged(msg.ack_seq, arrival, msg.target_time, msg.ack_time)

    def _take_batch(self) -> SampleBatch:
        now = self._clock.now()
        pend = self._pending
        self._pending = deque()
        faults = self._faults(now)
        if not pend:
            return SampleBatch.empty(faults)
        self._resp_arrival, self._pending_arrival = self._pending_arrival, None
        if len(pend) == 1:
            t, q, qd, tau = pend[0]
        else:
            t, q, qd, tau = (np.concatenate(col) for col in zip(*pend, strict=True))
        qmax = self.config.queue_max
        if len(t) > qmax:
            self._c.overflow += len(t) - qmax
            t, q, qd, tau = t[-qmax:], q[-qmax:], qd[-qmax:], tau[-qmax:]
        with self._io:
            self._track.prune(float(t[-1]))
        return SampleBatch(t, q, qd, tau, faults)

    def silence(self) -> float:
        """How long the target has been silent (s): from the kernel's receive stamp of
        its newest samples (or the link's opening) to the last moment the socket was
        read empty. A station that was not scheduled (a host stall, SIGSTOP) finds the
        samples that arrived meanwhile in its socket's buffer: their stamps show the
        target spoke all along, and the stall is the station's lateness, not silence.
        When nothing arrived while the station was away (more than ``AWAY_NS`` between
        two reads), the whole machine stalled with it (a guest kernel stamps what its
        host held back on resuming): that time is not counted against the target, so
        its silence is what the station saw while it was there to see it."""
        last = self._open_ns if self._last_arrival is None else self._last_arrival
        return max(0, self._checked - last - self._excused) * 1e-9

    def _faults(self, now: float) -> tuple[Fault, ...]:
        out: list[Fault] = []
        silent = self.silence()
        active = silent > self.config.watchdog
        if active and not self._watchdog_active:
            self._c.watchdog_trips += 1
        self._watchdog_active = active
        if active:
            out.append(
                Fault("bridge.watchdog", f"no sample from the target for {silent * 1e3:.0f} ms")
            )
        out += self._account.faults(now)  # warnings: a datagram changes no state unread
        out += self._watch.faults(self._status)  # the status bits, read on every batch
        seen = {f.code for f in out}
        while self._events:
            f = self._events.popleft()
            if f.code not in seen:
                out.append(f)
                seen.add(f.code)
        return tuple(out)
