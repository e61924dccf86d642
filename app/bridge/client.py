"""The station's end of the bridge: :class:`BridgePlant`, a Plant over UDP.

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
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections import deque
from collections.abc import Callable

import numpy as np

from app.bridge.auth import BridgeKey, DropRun, load_key
from app.bridge.clock import REAL_CLOCK, Clock, Periodic
from app.bridge.config import BridgeConfig, BridgeParams, BridgeStats, make_bridge, parse_hostport
from app.bridge.protocol import (
    ERROR_FAULT_CODES,
    MAX_POINTS,
    Busy,
    Command,
    DropBall,
    ErrorReport,
    Heartbeat,
    Message,
    MsgType,
    SampleBatchMsg,
    SetpointHorizonMsg,
    Spec,
    Status,
    max_points,
)
from app.bridge.session import DROPS, Dropped, Opened, StationSession
from app.bridge.status import StatusWatch
from app.bridge.track import SetpointTrack, window_rows
from app.bridge.udp import BridgeError, StationSocket, resolve, route_source
from app.plant import Fault, FloatArray, PlantSpec, SampleBatch, SetpointHorizon

__all__ = [
    "BridgeConfig",
    "BridgeError",
    "BridgeParams",
    "BridgePlant",
    "BridgeStats",
    "make_bridge",
    "parse_hostport",
]

_COUNTERS = (
    *DROPS,
    "datagrams_in",
    "datagrams_out",
    "samples_in",
    "expected",
    "received",
    "reordered",
    "stale",
    "missing",
    "overflow",
    "restarts",
    "watchdog_trips",
    "setpoint_datagrams",
    "commands_sent",
    "target_errors",
)


class _Pending:
    __slots__ = ("msg", "sent", "tries")

    def __init__(self, msg: Command | DropBall) -> None:
        self.msg = msg
        self.sent = -math.inf
        self.tries = 0


class BridgePlant:
    """The real T-Flex (or a virtual target) as a Plant, over the bridge protocol.

    ``spec``: given, or asked from the target (HELLO -> SPEC, ``hello_timeout``).
    The target is the clock: a loop on this plant should not sleep between iterations
    (``paces_loop``), :meth:`read` blocks until the next samples arrive.
    """

    paces_loop = True

    def __init__(
        self,
        target: tuple[str, int],
        local: tuple[str, int] | None = None,
        spec: PlantSpec | None = None,
        *,
        config: BridgeConfig | None = None,
        clock: Clock = REAL_CLOCK,
        key: BridgeKey | None = None,
    ) -> None:
        self.config = cfg = config or BridgeConfig()
        self._clock = clock
        self.target = resolve(target)
        self._key = key or load_key()
        self._session = StationSession(self._key)
        self._udp = StationSocket(local or (route_source(self.target), 0), clock)
        self._init_state()
        self._hello(self._t_open)
        if spec is None:
            spec = self._await_spec()
        self._spec = dataclasses.replace(spec, lookahead=False, horizon=None)
        self._loop_alive = clock.now()
        if cfg.enable:
            self.enable()
        self._keepalive: Periodic | None = None
        if cfg.keepalive:
            self._ka_last = clock.now()
            self._keepalive = clock.every(
                cfg.resend_interval / 2, self._keepalive_once, "bridge-keepalive"
            )

    def _init_state(self) -> None:
        self._lock = threading.Lock()
        self._io = threading.RLock()  # socket sends and the plan: loop and keepalive threads
        self._closed = threading.Event()
        self._cmd_id = 0
        self._horizon_id = 0
        self._sent_ns: dict[int, int] = {}
        self._sent_order: deque[int] = deque()
        self._commands: deque[_Pending] = deque(maxlen=16)
        self._track = SetpointTrack()
        self._pending: deque[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = deque()
        self._events: deque[Fault] = deque(maxlen=32)
        self._last_t = -math.inf
        self._boot: int | None = None
        self._target_time = -math.inf  # the newest target time seen (SPEC, batches)
        self._status = 0
        self._watch = StatusWatch()
        self._target_spec: PlantSpec | None = None
        self._simulated = False
        now = self._clock.now()
        self._t_open = now
        self._last_sample = -math.inf
        self._last_hello = -math.inf
        self._last_heartbeat = now
        self._last_send_sp = -math.inf
        self._bad_run = DropRun()
        self._version_run = DropRun()
        self._wrong_version_v = 0
        self._refusal: str | None = None  # why the target cannot be served (handshake)
        self._watchdog_active = False
        self._prev_arrival: tuple[int, float] | None = None
        self._resp_arrival: int | None = None  # oldest arrival in the last batch read
        self._pending_arrival: int | None = None  # oldest arrival not yet read
        self._responses: deque[float] = deque(maxlen=20_000)
        self._c = dict.fromkeys(_COUNTERS, 0)
        self._latency: float | None = None
        self._stall_max = 0.0
        self._rtt_min: float | None = None
        self._jitter = 0.0
        self._last_error: str | None = None

    def _await_spec(self) -> PlantSpec:
        """HELLO every ``hello_interval`` until the SPEC comes, for ``hello_timeout``."""
        cfg = self.config
        deadline = self._t_open + cfg.hello_timeout
        h, p = self.target
        while self._target_spec is None:
            t = self._clock.now()
            if self._refusal is not None:
                self._udp.close()
                raise BridgeError(f"the target at {h}:{p}: {self._refusal}")
            if t >= deadline:
                self._udp.close()
                raise BridgeError(
                    f"no SPEC from the target at {h}:{p} within {cfg.hello_timeout:g} s "
                    f"(a target with another key does not answer: {self._key!r})"
                )
            if t - self._last_hello >= cfg.hello_interval:
                self._hello(t)
            self._receive(
                min(deadline, t + cfg.hello_interval),
                done=lambda: self._target_spec is not None or self._refusal is not None,
            )
        return dataclasses.replace(self._target_spec, name=f"bridge:{self._target_spec.name}")

    # ------------------------------------------------------------------- Plant

    @property
    def spec(self) -> PlantSpec:
        return self._spec

    @property
    def local_address(self) -> tuple[str, int]:
        return self._udp.address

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
        self._housekeeping(now)
        if not self._pending:
            self._receive(now + self.config.read_timeout, stop_on_samples=True)
        self._receive(0.0)  # whatever else is already there
        return self._take_batch()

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
            with self._lock:
                self._responses.append((departed - arrival) * 1e-9)

    def drop_ball(self, height: float, x: float = 0.0, y: float = 0.0) -> bool:
        """False on the real robot (the operator pulls the tube's pin). A simulation
        target (SPEC says it can drop a ball) gets a DROP_BALL and True is returned."""
        if not all(math.isfinite(v) for v in (height, x, y)) or height < 0:
            raise ValueError(f"drop height {height} m at ({x}, {y}): must be finite, >= 0")
        if not self._spec.can_drop_ball:
            return False
        self._cmd_id = (self._cmd_id % 0xFFFFFFFF) + 1
        self._queue(DropBall(self._cmd_id, self._station_time(), height, x, y))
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
        while self._clock.now() < deadline and any(
            p.msg.cmd_id == reset_id for p in self._commands
        ):
            self._housekeeping(self._clock.now())
            self._receive(min(deadline, self._clock.now() + self.config.command_retry))

    def close(self) -> None:
        """DISABLE the target (it ramps to neutral) and close the socket."""
        if self._closed.is_set():
            return
        self._closed.set()
        if self._keepalive is not None:
            self._keepalive.cancel()
        self._cmd_id = (self._cmd_id % 0xFFFFFFFF) + 1
        self._send(Command(MsgType.DISABLE, self._cmd_id, self._station_time()))
        self._udp.close()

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
        now = self._clock.now()
        with self._lock:
            resp = np.array(self._responses) if self._responses else None
        lost = max(0, c["expected"] - c["received"])
        age = None if self._last_sample == -math.inf else now - self._last_sample
        return BridgeStats(
            target=f"{self.target[0]}:{self.target[1]}",
            connected=age is not None and age <= self.config.watchdog,
            boot=self._boot,
            target_status=self._status,
            target_state=tuple(str(s.name) for s in Status if s.name and self._status & int(s)),
            datagrams_in=c["datagrams_in"],
            samples_in=c["samples_in"],
            batches_expected=c["expected"],
            batches_lost=lost,
            loss=lost / c["expected"] if c["expected"] else 0.0,
            duplicates=c["duplicates"],
            reordered=c["reordered"],
            stale_samples=c["stale"],
            samples_missing=c["missing"],
            overflow=c["overflow"],
            garbage=c["garbage"],
            wrong_version=c["wrong_version"],
            unauthenticated=c["unauthenticated"],
            replayed=c["replayed"],
            foreign=c["foreign"],
            restarts=c["restarts"],
            watchdog_active=self._watchdog_active,
            watchdog_trips=c["watchdog_trips"],
            last_sample_age=age,
            latency=self._latency,
            rtt_min=self._rtt_min,
            jitter=self._jitter,
            response_p50=None if resp is None else float(np.percentile(resp, 50)),
            response_p99=None if resp is None else float(np.percentile(resp, 99)),
            response_count=0 if resp is None else len(resp),
            stall_max=self._stall_max,
            setpoint_datagrams=c["setpoint_datagrams"],
            commands_sent=c["commands_sent"],
            target_errors=c["target_errors"],
            last_error=self._last_error,
            key=f"{'development key' if self._key.dev else 'key file'}, id {self._key.key_id}",
        )

    def clear_response_times(self) -> None:
        """Forget the response times and the longest stall (a benchmark's warm-up)."""
        with self._lock:
            self._responses.clear()
        self._stall_max = 0.0

    # ---------------------------------------------------------------- sending

    def _station_time(self) -> float:
        return self._clock.now() - self._t_open

    def _send(self, msg: Message) -> None:
        """``msg`` in the current session (nothing before the first SPEC)."""
        with self._io:
            sealed = self._session.seal(msg)
            if sealed is None or not self._udp.send(sealed[1], self.target):
                return
            seq = sealed[0] & 0xFFFFFFFF  # what a batch's ack_seq carries
            self._c["datagrams_out"] += 1
            self._sent_ns[seq] = self._clock.ns()
            self._sent_order.append(seq)
            if len(self._sent_order) > 512:
                self._sent_ns.pop(self._sent_order.popleft(), None)

    def _hello(self, now: float) -> None:
        self._last_hello = now
        with self._io:
            if self._udp.send(self._session.hello(self._station_time()), self.target):
                self._c["datagrams_out"] += 1

    def _command(self, kind: MsgType) -> int:
        self._cmd_id = (self._cmd_id % 0xFFFFFFFF) + 1
        self._watch.commanded(kind, self._cmd_id)
        self._queue(Command(kind, self._cmd_id, self._station_time()))
        return self._cmd_id

    def _queue(self, msg: Command | DropBall) -> None:
        self._commands.append(_Pending(msg))
        self._pump_commands(self._clock.now())

    def _pump_commands(self, now: float) -> None:
        """Send the head of the command queue; re-send it every ``command_retry`` until
        the target acknowledges its id (commands are idempotent by id)."""
        if not self._commands:
            return
        head = self._commands[0]
        if now - head.sent < self.config.command_retry:
            return
        if head.tries >= max(1, int(self.config.reset_timeout / self.config.command_retry)):
            self._commands.popleft()
            name = "DROP_BALL" if isinstance(head.msg, DropBall) else head.msg.kind.name
            self._events.append(
                Fault("bridge.command", f"the target did not acknowledge {name}", "error")
            )
            self._pump_commands(now)
            return
        head.sent, head.tries = now, head.tries + 1
        self._c["commands_sent"] += 1
        self._send(head.msg)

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
        self._stall_max = max(self._stall_max, now - self._ka_last - cfg.resend_interval / 2)
        self._ka_last = now
        if self._closed.is_set():
            return
        if now - self._loop_alive > cfg.loop_stall or self._watchdog_active:
            return  # loop stalled, or the robot unseen: let the target's timeout act
        with self._io:
            if now - self._last_send_sp >= cfg.resend_interval:
                self._send_window(self._last_t + self._spec.tick)

    def _send_rows(self, rows: FloatArray) -> int:
        """Rows ``[t, pose[, twist]]`` as one horizon of up to ``max_parts`` datagrams;
        the departure of the first (the nearest setpoints) is what response times see."""
        twist = rows.shape[1] == 13
        per = max_points(twist)
        n = min(len(rows), self.config.max_parts * per)
        parts = max(1, math.ceil(n / per))
        self._horizon_id = (self._horizon_id + 1) & 0xFFFFFFFF
        st = self._station_time()
        departed = 0
        for k in range(parts):
            r = rows[k * per : min(n, (k + 1) * per)]
            msg = SetpointHorizonMsg(
                st, self._horizon_id, k, parts, r[:, 0], r[:, 1:7], r[:, 7:13] if twist else None
            )
            self._send(msg)
            self._c["setpoint_datagrams"] += 1
            departed = departed or self._clock.ns()
        self._last_send_sp = self._clock.now()
        return departed

    def _housekeeping(self, now: float) -> None:
        cfg = self.config
        if now - self._last_sample > cfg.watchdog and now - self._last_hello >= cfg.hello_interval:
            self._hello(now)  # (re)connect: a restarted target needs to learn our address
        if now - self._last_heartbeat >= cfg.heartbeat_interval:
            self._last_heartbeat = now
            self._send(Heartbeat(self._station_time(), 1 if cfg.enable else 0))
        self._pump_commands(now)
        with self._io:
            if (
                len(self._track)
                and now - self._last_send_sp >= cfg.resend_interval
                and not self._watchdog_active  # never steer the robot blind
            ):
                self._send_window(self._last_t + self._spec_tick())

    def _spec_tick(self) -> float:
        spec = getattr(self, "_spec", None) or self._target_spec
        return spec.tick if spec is not None else 0.001

    # -------------------------------------------------------------- receiving

    def _receive(
        self,
        deadline: float,
        stop_on_samples: bool = False,
        limit: int = 256,
        done: Callable[[], bool] | None = None,
    ) -> None:
        """Handle datagrams until ``deadline`` (monotonic; 0: only what is waiting),
        at most ``limit``; return early once samples are pending if asked, or ``done()``."""
        handled = 0
        while handled < limit:
            got = self._udp.recv()
            if got is None:
                if (stop_on_samples and self._pending) or (done is not None and done()):
                    return
                rem = deadline - self._clock.now()
                if rem <= 0 or not self._udp.wait(rem):
                    return
                continue
            handled += 1
            self._on_datagram(*got)

    def _on_datagram(self, data: bytes, addr: tuple[str, int], arrival: int) -> None:
        self._c["datagrams_in"] += 1
        if addr != self.target:
            self._c["foreign"] += 1
            return
        with self._io:  # a new session's keys, not half of them, for the re-sending thread
            got = self._session.open(data)
        if isinstance(got, Dropped):
            self._dropped(got)
            return
        msg = got.message
        if isinstance(msg, Busy):
            self._on_busy()
            return
        self._count(got)
        if got.new_session:
            self._on_new_session()
        if isinstance(msg, SampleBatchMsg):
            self._on_batch(msg, arrival, in_order=got.advance > 0)
        elif isinstance(msg, ErrorReport):
            self._c["target_errors"] += 1
            code = msg.fault_code or ERROR_FAULT_CODES.get(msg.code, "bridge.target")
            self._last_error = f"{code}: {msg.message}"
            sev = msg.severity if msg.severity in ("info", "warning", "error", "estop") else "error"
            self._events.append(Fault(code, f"target: {msg.message}", sev))  # type: ignore[arg-type]
        elif isinstance(msg, Spec):
            self._on_spec(msg)
        elif not isinstance(msg, Heartbeat):
            self._c["garbage"] += 1  # authentic, but a message only a station sends

    def _dropped(self, d: Dropped) -> None:
        """Counted, and changes nothing else; a run of them is a warning."""
        self._c[d.reason] += 1
        if d.reason == "wrong_version":
            self._version_run.note(self._clock.now())
            self._wrong_version_v = d.version
        elif d.reason in ("garbage", "unauthenticated", "replayed"):
            self._bad_run.note(self._clock.now())

    def _count(self, got: Opened) -> None:
        """Link accounting over the target's datagrams in a session: how far the replay
        window moved on is how many were sent; what arrives older is reordered."""
        c = self._c
        c["received"] += 1
        if got.advance > 0:
            c["expected"] += got.advance
        else:
            c["reordered"] += 1

    def _on_new_session(self) -> None:
        """The SPEC of a new session: confirm it at once (the target serves the station
        in it from its first datagram), and forget the old one's sequence numbers."""
        self._sent_ns.clear()
        self._sent_order.clear()
        self._prev_arrival = None
        self._send(Heartbeat(self._station_time(), 1 if self.config.enable else 0))

    def _on_busy(self) -> None:
        why = "it serves another station (until that one disables it or falls silent)"
        if self._target_spec is None:
            self._refusal = why
        else:
            self._events.append(Fault("bridge.peer", f"the target refused a new session: {why}"))

    def _on_spec(self, msg: Spec) -> None:
        if self._key.dev and not msg.simulated:
            self._session.forget()
            why = (
                "it is not a simulator, and the development key is for simulation targets "
                "only: set TFLEX_BRIDGE_KEY to the link's key file"
            )
            if self._target_spec is None:
                self._refusal = why
            else:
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
        mine = getattr(self, "_spec", None)
        if mine is not None and (mine.tick != msg.spec.tick or mine.sensing != msg.spec.sensing):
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
        self._c["restarts"] += 1
        self._events.append(
            Fault("bridge.restart", f"target restarted (boot {boot:#010x})", "error")
        )
        self._boot = boot
        self._watch.forget()
        self._last_t = -math.inf
        self._prev_arrival = None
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
            if self._prev_arrival is not None:
                a0, t0 = self._prev_arrival
                dev = (arrival - a0) * 1e-9 - (msg.target_time - t0)
                self._jitter += (abs(dev) - self._jitter) / 16.0
            self._prev_arrival = (arrival, msg.target_time)
        # samples strictly increase within a batch: the new ones are a suffix
        i = int(np.searchsorted(msg.t, self._last_t, side="right")) if len(msg) else 0
        n_fresh = len(msg) - i
        c["stale"] += i
        if n_fresh == 0:
            return
        c["samples_in"] += n_fresh
        t_last = float(msg.t[-1])
        if self._last_t > -math.inf:  # ticks spanned since the last delivered, less those
            span = round((t_last - self._last_t) / self._spec_tick())
            c["missing"] += max(0, span - n_fresh)
        self._last_t = t_last
        self._last_sample = self._clock.now()
        if self._pending_arrival is None:
            self._pending_arrival = arrival
        self._pending.append((msg.t[i:], msg.q[i:], msg.qd[i:], msg.tau[i:]))

    def _ack(self, msg: SampleBatchMsg, arrival: int) -> None:
        if self._commands and self._commands[0].msg.cmd_id == msg.cmd_ack:
            done = self._commands.popleft()
            self._watch.acknowledged(done.msg.cmd_id)
            if isinstance(done.msg, Command) and done.msg.kind is MsgType.RESET:
                self._last_t = -math.inf  # a simulator's clock may restart
                self._pending.clear()
                self._pending_arrival = None
            self._pump_commands(self._clock.now())
        sent = self._sent_ns.pop(msg.ack_seq, None)
        if sent is not None:
            rtt = (arrival - sent) * 1e-9 - (msg.target_time - msg.ack_time)
            if rtt >= 0:
                self._latency = rtt / 2.0
                self._rtt_min = rtt if self._rtt_min is None else min(self._rtt_min, rtt)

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
            self._c["overflow"] += len(t) - qmax
            t, q, qd, tau = t[-qmax:], q[-qmax:], qd[-qmax:], tau[-qmax:]
        with self._io:
            self._track.prune(float(t[-1]))
        return SampleBatch(t, q, qd, tau, faults)

    def _faults(self, now: float) -> tuple[Fault, ...]:
        out: list[Fault] = []
        silent = now - max(self._last_sample, self._t_open)
        active = silent > self.config.watchdog
        if active and not self._watchdog_active:
            self._c["watchdog_trips"] += 1
        self._watchdog_active = active
        if active:
            out.append(
                Fault("bridge.watchdog", f"no sample from the target for {silent * 1e3:.0f} ms")
            )
        if self._version_run.active(now):  # warnings: a datagram changes no state unread
            out.append(
                Fault(
                    "bridge.version",
                    f"{self._version_run.in_window(now)} datagrams in protocol version "
                    f"{self._wrong_version_v} from the target's address in the last second, "
                    "ignored",
                    "warning",
                )
            )
        if self._bad_run.active(now):
            out.append(
                Fault(
                    "link.unauthenticated",
                    f"{self._bad_run.in_window(now)} datagrams from the target's address "
                    "failed authentication or were replayed in the last second, ignored",
                    "warning",
                )
            )
        out += self._watch.faults(self._status)  # the status bits, read on every batch
        seen = {f.code for f in out}
        while self._events:
            f = self._events.popleft()
            if f.code not in seen:
                out.append(f)
                seen.add(f.code)
        return tuple(out)
