"""A virtual real-time target: serves any paced Plant over the bridge protocol.

The target is the clock: every tick (the plant's ``spec.tick``, absolute deadlines) it
reads one tick from the plant and sends the samples to its station in a SAMPLE_BATCH.
Between deadlines it waits on its socket and applies what arrives at once: setpoint
horizons go to ``plant.command``; ENABLE, DISABLE, ESTOP, RESET and (simulation only)
DROP_BALL are applied once per command id. When it hears no setpoint for
``setpoint_timeout`` (50 ms) while tracking and the plan it holds has run out (a
station sends 60 ms of plan each time), it latches SETPOINT_TIMEOUT, ramps the platform
to neutral and reports it (ERROR message and status bits) until a RESET.

Every datagram is authenticated (app.bridge.session): the target needs the link's key,
serves one station at a time, and takes another only once the first has disabled it
with an authenticated DISABLE or been silent for ``peer_silence``. What fails
authentication changes nothing; it is counted, and a run of it reported to the station
as a warning. ``tflex target`` (app.target) serves a simulator with it.
"""

from __future__ import annotations

import dataclasses
import math
import secrets
import select
import socket
import threading
import time
from collections import deque
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from app.bridge.auth import BridgeKey, DropRun, load_key
from app.bridge.clock import REAL_CLOCK, Clock, Periodic
from app.bridge.protocol import (
    MAX_DATAGRAM,
    MAX_SAMPLES,
    Busy,
    Command,
    DropBall,
    ErrorCode,
    ErrorReport,
    Heartbeat,
    Hello,
    Message,
    MsgType,
    SampleBatchMsg,
    SetpointHorizonMsg,
    Spec,
    Status,
)
from app.bridge.session import DROPS, Dropped, Peer, TargetSessions
from app.bridge.target_config import _STATE_FIELDS, TargetConfig, TargetStats
from app.bridge.track import SetpointTrack, neutral_ramp, window_rows
from app.plant import Fault, FloatArray, Plant, PlantSpec, SetpointHorizon
from app.realtime import request_fifo

__all__ = [
    "DEFAULT_PORT",
    "TargetConfig",
    "TargetStats",
    "VirtualTarget",
]

DEFAULT_PORT = 47600
_NO_TWIST = np.zeros((0, 6))


_SampleColumns = tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.uint32]]
"""One batch's new samples: t, q, qd, tau and the per-sample status."""

_Scalar = TypeVar("_Scalar", bound=np.generic)


def _newest(parts: list[NDArray[_Scalar]]) -> NDArray[_Scalar]:
    """The last MAX_SAMPLES rows of the parts joined in order (one datagram's room)."""
    joined = np.concatenate(parts)
    return joined[max(0, len(joined) - MAX_SAMPLES) :]


def _newer(a: int, b: int) -> bool:
    """Serial-number comparison (RFC 1982) of 32-bit ids: ``a`` after ``b``."""
    d = (a - b) & 0xFFFFFFFF
    return 0 < d < 0x80000000


class VirtualTarget:
    """Serves ``plant`` (paced, non-lookahead) at ``host:port`` (0: any free port)."""

    def __init__(
        self,
        plant: Plant,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        config: TargetConfig | None = None,
        boot: int | None = None,
        simulated: bool = True,
        clock: Clock = REAL_CLOCK,
        key: BridgeKey | None = None,
    ) -> None:
        spec = plant.spec
        if spec.lookahead:
            raise ValueError(f"plant {spec.name!r} computes ahead; a target needs a paced plant")
        self.key = key or load_key()
        if self.key.dev and not simulated:
            raise ValueError(
                "the development key serves simulation targets only: give the link's key "
                "(TFLEX_BRIDGE_KEY, a key file)"
            )
        self.plant = plant
        self.spec: PlantSpec = spec
        self.config = config or TargetConfig()
        self.simulated = simulated
        self.boot = boot if boot else (secrets.randbits(32) or 1)
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        h, p = self._sock.getsockname()[:2]
        self._address = (str(h), int(p))
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._task: Periodic | None = None
        self.realtime = False
        self._t_start = clock.now()
        self._sessions = TargetSessions(self.key, self.config.peer_silence)
        self._bad_run = DropRun()
        self._version_run = DropRun()
        self._peer: tuple[str, int] | None = None
        self._ack_seq = 0
        self._ack_time = 0.0
        self._last_err: dict[tuple[ErrorCode, str], float] = {}
        self._track = SetpointTrack()
        self._t_plant = 0.0  # time of the last sample read
        self._enabled = self.config.enabled_at_start
        self._tracking = False
        self._armed = False
        self._timeout_latched = False
        self._estop = False
        self._ramp_end: float | None = None
        self._last_setpoint = -math.inf
        self._last_hid: int | None = None
        self._last_part = 0
        self._cmd_ack = 0
        self._plant_faults: set[str] = set()
        self._plant_error = False  # an error/estop fault of the plant is active
        self._overrun_flag = False
        self._local_stop = False
        self._recent: deque[_SampleColumns] = deque(maxlen=self.config.repeat_batches)
        self._c = dict.fromkeys(
            [f.name for f in dataclasses.fields(TargetStats) if f.name not in _STATE_FIELDS], 0
        )
        assert set(DROPS) <= set(self._c)

    # ------------------------------------------------------------------ lifecycle

    @property
    def address(self) -> tuple[str, int]:
        return self._address

    def start(self) -> VirtualTarget:
        """Serve in a daemon thread (benchmarks, the real clock), or on a simulated
        clock one tick every ``spec.tick`` of its time (:meth:`step`, tests)."""
        if self._clock.simulated:
            if self._task is None:
                self._clock.attach(self._sock, self.drain)
                self._task = self._clock.every(self.spec.tick, self.step, "virtual-target")
        elif self._thread is None:
            self._thread = threading.Thread(target=self.run, name="virtual-target", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._task is not None:
            self._task.cancel()
            self._clock.detach(self._sock)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        self._sock.close()

    def step(self) -> None:
        """One tick on a simulated clock: what arrived is applied, then the plant is read
        for one tick and the batch sent."""
        self.drain()
        if not self._stop.is_set():
            self._tick(1)

    def __enter__(self) -> VirtualTarget:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def local_stop(self) -> None:
        """The target stops on its own (its operator panel, a drive's enable input, its
        own supervision): at its next tick it is disabled and ramps to neutral, as on a
        DISABLE; the station learns it from the status bits only."""
        self._local_stop = True  # applied by the serving thread

    def clock(self) -> float:
        """The target's clock (s since start)."""
        return self._clock.now() - self._t_start

    def stats(self) -> TargetStats:
        return TargetStats(boot=self.boot, peer=self._peer, status=int(self._status()), **self._c)

    # ----------------------------------------------------------------------- loop

    def run(self, duration: float | None = None) -> None:
        """Serve until :meth:`stop` (or for ``duration`` s). Absolute deadlines: tick k
        is due at ``start + k * tick``; waiting is done in ``select`` on the socket so
        that datagrams are applied as they arrive."""
        tick = self.spec.tick
        self.realtime, _ = request_fifo(self.config.realtime_priority, reset_on_fork=True)
        t0 = time.monotonic()
        k = 0
        end = math.inf if duration is None else t0 + duration
        try:
            while not self._stop.is_set() and time.monotonic() < end:
                k += 1
                deadline = t0 + k * tick
                self._wait_until(deadline)
                self.drain()  # even when late: judge the setpoint timeout on what arrived
                if self._stop.is_set():
                    break
                behind = int((time.monotonic() - deadline) / tick)
                n_ticks = 1 + behind
                if n_ticks > self.config.max_catchup:
                    skip = n_ticks - self.config.max_catchup
                    t0 += skip * tick  # re-anchor: plant time falls behind the wall clock
                    n_ticks = self.config.max_catchup
                    self._c["overruns"] += 1
                    self._overrun_flag = True
                k += n_ticks - 1
                self._tick(n_ticks)
        except OSError:
            if not self._stop.is_set():
                raise

    def _wait_until(self, deadline: float) -> None:
        while True:
            rem = deadline - time.monotonic()
            if rem <= 0:
                return
            r, _, _ = select.select([self._sock], [], [], rem)
            if r:
                self.drain()

    def drain(self, limit: int = 64) -> None:
        """Apply the datagrams waiting on the socket (at most ``limit``)."""
        for _ in range(limit):
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM + 64)
            except OSError:  # nothing waiting (BlockingIOError), interrupted, closed
                return
            self._clock.received(self._address)
            self._c["datagrams_in"] += 1
            try:
                self._on_datagram(data, (str(addr[0]), int(addr[1])))
            except Exception as e:  # a target never dies of one datagram
                self._c["handler_errors"] += 1
                self._report(ErrorCode.PLANT, "bridge.plant", f"{type(e).__name__}: {e}")

    def _tick(self, n_ticks: int) -> None:
        if self._local_stop:
            self._local_stop = False
            if self._tracking:
                self._start_ramp()
            self._enabled = False
        ts, qs, qds, taus, sts = [], [], [], [], []
        faults: list[Fault] = []
        for _ in range(n_ticks):
            try:
                b = self.plant.read()
            except Exception as e:
                self._c["handler_errors"] += 1
                self._report(ErrorCode.PLANT, "bridge.plant", f"{type(e).__name__}: {e}")
                continue
            self._c["ticks"] += 1
            if len(b):
                self._t_plant = float(b.t[-1])
            faults.extend(b.faults)
            status = int(self._status())
            ts.append(b.t)
            qs.append(b.q)
            qds.append(b.qd)
            taus.append(b.tau)
            sts.append(np.full(len(b), status, dtype=np.uint32))
        self._plant_fault_reports(faults)
        self._check_timeout()
        if self._ramp_end is not None and self._t_plant >= self._ramp_end:
            self._ramp_end = None
        if self._tracking:
            self._track.prune(self._t_plant - 2 * self.spec.tick)
        if self._sessions.current is None or not ts:
            self._overrun_flag = False
            return
        t = np.concatenate(ts)
        q, qd, tau = np.concatenate(qs), np.concatenate(qds), np.concatenate(taus)
        st = np.concatenate(sts)
        status = int(self._status())
        for i in range(0, max(1, len(t)), MAX_SAMPLES):
            new: _SampleColumns = (
                t[i : i + MAX_SAMPLES],
                q[i : i + MAX_SAMPLES],
                qd[i : i + MAX_SAMPLES],
                tau[i : i + MAX_SAMPLES],
                st[i : i + MAX_SAMPLES],
            )
            # repeat the new samples of the previous batches (room permitting, newest
            # first): a lost datagram's samples arrive with the next one
            chunks = [*self._recent, new]
            msg = SampleBatchMsg(
                self.clock(),
                self._ack_time,
                self.boot,
                self._ack_seq,
                self._cmd_ack,
                status,
                _newest([c[0] for c in chunks]),
                _newest([c[1] for c in chunks]),
                _newest([c[2] for c in chunks]),
                _newest([c[3] for c in chunks]),
                _newest([c[4] for c in chunks]),
            )
            self._send(msg)
            self._recent.append(new)
        self._overrun_flag = False

    # ------------------------------------------------------------------- state

    def _status(self) -> Status:
        s = Status(0)
        if self._enabled:
            s |= Status.ENABLED
        if self._tracking:
            s |= Status.TRACKING
            if len(self._track) and self._t_plant > self._track.t[-1]:
                s |= Status.STARVED
        if self._timeout_latched:
            s |= Status.SETPOINT_TIMEOUT
        if self._ramp_end is not None:
            s |= Status.RAMPING
        elif not self._tracking and not np.any(self._track.at(self._t_plant)):
            s |= Status.AT_NEUTRAL
        if self._estop:
            s |= Status.ESTOP
        if self._plant_error:
            s |= Status.FAULT
        if self.simulated:
            s |= Status.SIMULATED
        if self._overrun_flag:
            s |= Status.OVERRUN
        return s

    def _start_ramp(self) -> None:
        """Ramp from the pose being commanded to neutral, from the next tick on."""
        t_next = self._t_plant + self.spec.tick
        pose0 = self._track.at(t_next)
        ramp = neutral_ramp(
            t_next,
            pose0,
            self.spec.tick,
            self.spec.limits,
            self.config.ramp_fraction,
            self.config.ramp_min_time,
        )
        self._tracking = False
        self._track.replace(ramp)
        self.plant.command(ramp)
        self._ramp_end = float(ramp.t[-1])

    def _check_timeout(self) -> None:
        """The setpoint watchdog: no setpoint for ``setpoint_timeout`` while the plan it
        holds has run out (``plan_grace`` past its last setpoint), or none for
        ``plan_hold_max`` whatever it holds. A station that stalls for less than the
        plan it sent (60 ms) finds the target still following it."""
        if not (self._tracking and self._armed) or self._timeout_latched:
            return
        cfg = self.config
        silent = self.clock() - self._last_setpoint
        plan_end = float(self._track.t[-1]) if len(self._track) else -math.inf
        starved = self._t_plant > plan_end + cfg.plan_grace
        if silent > cfg.setpoint_timeout and (starved or silent > cfg.plan_hold_max):
            self._timeout_latched = True
            self._c["timeouts"] += 1
            self._start_ramp()
            self._report(
                ErrorCode.SETPOINT_TIMEOUT,
                "bridge.setpoint_timeout",
                f"no setpoint for {silent * 1e3:.0f} ms: ramping to neutral until RESET",
            )

    def _plant_fault_reports(self, faults: list[Fault]) -> None:
        codes = {f.code for f in faults}
        for f in faults:
            if f.code not in self._plant_faults:
                self._report(ErrorCode.PLANT, f.code, f.message, f.severity)
                self._plant_faults.add(f.code)
        self._plant_faults &= codes
        self._plant_error = any(f.severity in ("error", "estop") for f in faults)

    # --------------------------------------------------------------- datagrams

    def _send(self, msg: Message, peer: Peer | None = None) -> None:
        """``msg`` to ``peer`` (the current one by default), in its session."""
        to = peer or self._sessions.current
        data = self._sessions.seal(msg, to)
        if data is not None and to is not None:
            self._transmit(data, to.address)

    def _transmit(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            self._sock.sendto(data, addr)
        except OSError:
            return  # a full buffer or a vanished station: the station's watchdog sees it
        self._clock.sent(addr)
        self._c["datagrams_out"] += 1

    def _report(
        self, code: ErrorCode, fault_code: str, message: str, severity: str = "error"
    ) -> None:
        """An ERROR to the current peer, each (code, fault code) at most every
        ``error_interval``."""
        now = self.clock()
        key = (code, fault_code)
        if self._sessions.current is None or (
            now - self._last_err.get(key, -math.inf) < self.config.error_interval
        ):
            return
        self._last_err[key] = now
        self._send(ErrorReport(now, code, severity, fault_code, message))

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        now = self.clock()
        got = self._sessions.open(data, addr, now)
        if isinstance(got, Dropped):
            self._dropped(got, now)
            return
        msg = got.message
        if isinstance(msg, Hello):
            self._on_hello(msg, addr, now)
            return
        if got.new_session:
            self._on_new_peer(addr)
        self._ack_seq, self._ack_time = got.seq & 0xFFFFFFFF, now
        if isinstance(msg, SetpointHorizonMsg):
            self._on_setpoints(msg, now)
        elif isinstance(msg, Command | DropBall):
            self._on_command(msg)
        elif not isinstance(msg, Heartbeat):
            self._c["garbage"] += 1  # authentic, but a message only a target sends

    def _dropped(self, d: Dropped, now: float) -> None:
        """Counted, nothing else; a run of them is reported to the peer as a warning."""
        self._c[d.reason] += 1
        if d.reason == "wrong_version":
            run, code, fc, what = (
                self._version_run,
                ErrorCode.VERSION,
                "bridge.version",
                (f"in protocol version {d.version}"),
            )
        elif d.reason in ("garbage", "unauthenticated", "replayed"):
            run, code, fc, what = (
                self._bad_run,
                ErrorCode.UNAUTHENTICATED,
                ("link.unauthenticated"),
                "that failed authentication or were replayed",
            )
        else:
            return
        run.note(now)
        if run.active(now):
            n = run.in_window(now)
            self._report(code, fc, f"{n} datagrams {what} in the last second", "warning")

    def _on_hello(self, msg: Hello, addr: tuple[str, int], now: float) -> None:
        """A HELLO (authentic, perhaps a recording): a session offered, pending until
        the station confirms it; or BUSY while another station is served."""
        if not self._sessions.may_serve(addr, now):
            self._c["foreign"] += 1
            self._transmit(self._sessions.seal_busy(Busy(now, msg.nonce)), addr)
            return
        peer, n_t = self._sessions.offer(msg, addr, now)
        self._send(Spec(self.spec, self.boot, now, self.simulated, msg.nonce, n_t), peer)

    def _on_new_peer(self, addr: tuple[str, int]) -> None:
        """A session confirmed: the station (new, or the same one again) numbers its
        horizons anew; the target's state (enabled, latched faults) stays."""
        self._peer = addr
        self._last_hid = None
        self._recent.clear()

    def _on_setpoints(self, msg: SetpointHorizonMsg, now: float) -> None:
        hid, part = msg.horizon_id, msg.part
        usable = self._enabled and not (self._timeout_latched or self._estop)
        if (
            usable
            and self._last_hid is not None
            and (_newer(self._last_hid, hid) or (hid == self._last_hid and part <= self._last_part))
        ):
            usable = False  # stale (reordered) or a duplicate
        if usable and part > 0 and not (hid == self._last_hid and self._last_part == part - 1):
            usable = False  # an earlier part of this horizon is missing
        if not usable:
            self._c["setpoints_ignored"] += 1
            return
        lim = self.spec.limits
        reach = max(max(lim.stroke), lim.stroke_single or 0.0) + 1e-9
        if (
            np.max(np.abs(msg.pose[:, :3])) > reach
            or np.max(np.linalg.norm(msg.pose[:, 3:], axis=1)) > lim.tilt + 1e-9
        ):
            self._c["setpoints_ignored"] += 1
            self._report(ErrorCode.LIMIT, "limit.target", "setpoint outside the workspace")
            return
        t_next = self._t_plant + 0.5 * self.spec.tick  # the earliest sample still to come
        if msg.t[0] < t_next:
            # late (link latency): the part in the past is moot; apply from the next tick,
            # interpolated, as a real target applies a late setpoint from now on
            self._c["setpoints_late"] += 1
            rows = window_rows(msg.t, msg.pose, msg.twist, self._t_plant + self.spec.tick, 10**6)
            h = SetpointHorizon(
                rows[:, 0], rows[:, 1:7], rows[:, 7:13] if rows.shape[1] == 13 else _NO_TWIST
            )
        else:
            twist = msg.twist if msg.twist is not None else _NO_TWIST
            h = SetpointHorizon(msg.t, msg.pose, twist)
        self._track.replace(h)
        self.plant.command(h)
        self._last_hid, self._last_part = hid, part
        self._last_setpoint = now
        self._armed = self._tracking = True
        self._ramp_end = None
        self._c["setpoints_applied"] += 1

    def _on_command(self, msg: Command | DropBall) -> None:
        if msg.cmd_id == self._cmd_ack:
            return  # a retransmission of a command already applied
        self._cmd_ack = msg.cmd_id
        self._c["commands_applied"] += 1
        if isinstance(msg, DropBall):
            if not self.plant.drop_ball(msg.height, msg.x, msg.y):
                self._report(
                    ErrorCode.NOT_SUPPORTED,
                    "bridge.unsupported",
                    f"{self.spec.name}: no simulated ball to drop",
                )
            return
        kind = msg.kind
        peer = self._sessions.current
        if kind is MsgType.ENABLE:
            self._enabled = not self._estop
            if peer is not None:
                peer.released = False
        elif kind is MsgType.DISABLE:
            if self._tracking:
                self._start_ramp()
            self._enabled = False
            if peer is not None:
                peer.released = True  # a disabled target may be taken over at once
        elif kind is MsgType.ESTOP:
            if not self._estop:
                self._estop = True
                self._start_ramp()
                self._report(ErrorCode.ESTOP, "bridge.estop", "e-stop: ramping to neutral", "estop")
            self._enabled = False
        elif kind is MsgType.RESET:
            self.plant.reset()
            self._track.clear()
            self._timeout_latched = self._estop = False
            self._tracking = self._armed = False
            self._ramp_end = None
            self._last_hid = None
            self._plant_faults.clear()
            self._plant_error = False
            self._last_err.clear()
            self._recent.clear()  # a simulator's clock may restart
