"""The station's telemetry: the latest-value :class:`Snapshot`, the ring buffers of the
contact force, the events and the apexes (:class:`Telemetry`), and the events as
JSON-ready records. The loop writes them; the API, the WebSocket and the scene read them,
in the loop's process or (:mod:`app.station.process`) in the server process, through the
same class.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import operator
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, get_args, get_origin, get_type_hints

import numpy as np

from app.bounce.events import Apex, BounceEstimate, BouncerEvent, Impact, ImpactStart, Lost
from app.plant import Fault, PlatformStates, SampleBatch
from app.station.state import OperatorSettings, StationState

EVENTS_KEPT = 512
APEXES_KEPT = 50


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The latest state, published by the loop once a tick."""

    seq: int
    wall_time: float  # time.time() when published (latency measurement)
    plant_time: float
    state: StationState
    settings: OperatorSettings
    bounces: int
    last_apexes: tuple[float, ...]
    platform_pose: tuple[float, ...]
    ball_position: tuple[float, float, float] | None
    """Simulators: the true ball centre relative to its contact point at neutral."""
    joints: tuple[float, ...] | None
    """Joint-sensing plants: the six actuator angles (rad) of the latest sample."""
    ball_flight: tuple[float, float, float] | None
    """The controller's estimate of the current flight, (t_o, z_o, v_o) of the last
    bounce (ball centre as in ``ball_position``): what the scene shows where no
    simulator truth exists (the real robot)."""
    contact_force: float
    """Normal contact force, N, positive while the ball presses on the platform."""
    faults: tuple[Fault, ...]
    attract: bool
    allowed: tuple[str, ...]
    awaiting_pin: bool
    link: tuple[tuple[str, float], ...] = ()
    """The bridge to the robot: loss, latency, jitter, garbage and foreign datagrams...
    (``BridgePlant.stats()``), refreshed a few times a second; empty on a simulator."""
    next_demo_s: float | None = None
    """Seconds until attract mode's next demo run if nobody acts (None: none coming)."""


Codec = tuple[Callable[[Any], Any], Callable[[Any], Any]]
"""How one field crosses to the server process: (to plain values, back)."""


def _fields_of(cls: Any) -> Callable[[Any], tuple[Any, ...]]:
    """A function giving the values of a dataclass's fields as a tuple, in field order."""
    names = [f.name for f in dataclasses.fields(cls)]
    get = operator.attrgetter(*names)
    return get if len(names) > 1 else (lambda v: (get(v),))


def _codec(hint: Any) -> Codec | None:
    """Enums as their value, dataclasses as the tuple of their fields, tuples of
    dataclasses as tuples of those; None for a field that is plain already."""
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return operator.attrgetter("value"), hint
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        cls: Any = hint
        return _fields_of(cls), (lambda v: cls(*v))
    args = get_args(hint)
    if get_origin(hint) is tuple and len(args) == 2 and args[1] is Ellipsis:
        inner = _codec(args[0])
        if inner is not None:
            enc, dec = inner
            return (lambda v: tuple(map(enc, v))), (lambda v: tuple(map(dec, v)))
    return None


_HINTS = get_type_hints(Snapshot)
_NAMES = tuple(f.name for f in dataclasses.fields(Snapshot))
_SNAPSHOT_FIELDS = _fields_of(Snapshot)
_CODED = tuple(
    (i, codec) for i, name in enumerate(_NAMES) if (codec := _codec(_HINTS[name])) is not None
)
"""The snapshot's fields that are not plain values: (index, codec)."""


def snapshot_to_wire(s: Snapshot) -> tuple[Any, ...]:
    """The snapshot as a tuple of plain values, one a field in field order (state as its
    value, settings and faults as tuples of their fields): it pickles in a fifth of the
    time the dataclasses take."""
    v = list(_SNAPSHOT_FIELDS(s))
    for i, (enc, _) in _CODED:
        v[i] = enc(v[i])
    return tuple(v)


def snapshot_from_wire(w: tuple[Any, ...]) -> Snapshot:
    """The inverse of :func:`snapshot_to_wire`."""
    if len(w) != len(_NAMES):
        raise ValueError(f"a snapshot has {len(_NAMES)} fields, the wire form {len(w)}")
    v = list(w)
    for i, (_, dec) in _CODED:
        v[i] = dec(v[i])
    return Snapshot(*v)


class ForceTrace:
    """Ring buffer of (plant time, normal contact force) samples, one row a sample."""

    def __init__(self, capacity: int) -> None:
        self._t = np.zeros(capacity)
        self._f = np.zeros(capacity)
        self._n = 0  # total written
        self._cap = capacity
        self._lock = threading.Lock()

    def extend(self, t: np.ndarray, f: np.ndarray) -> None:
        k = int(t.shape[0])
        if k == 0:
            return
        with self._lock:
            idx = (self._n + np.arange(k)) % self._cap
            self._t[idx] = t
            self._f[idx] = f
            self._n += k

    @property
    def cursor(self) -> int:
        return self._n

    def since(self, cursor: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Samples written after ``cursor`` (at most the capacity), and the new cursor."""
        with self._lock:
            n = self._n
            start = max(cursor, n - self._cap, 0)
            idx = np.arange(start, n) % self._cap
            return self._t[idx].copy(), self._f[idx].copy(), n


@dataclass(slots=True)
class LatestTick:
    """The newest of what the loop saw, as the snapshot shows it: the plant's time, the
    platform's pose, the contact force, the joints (a joint-sensing plant) and, in
    simulation, the ball; the force trace gets every sample's force."""

    plant_time: float = 0.0
    pose: tuple[float, ...] = (0.0,) * 6
    ball: tuple[float, float, float] | None = None
    joints: tuple[float, ...] | None = None
    force: float = 0.0

    def take(
        self, states: PlatformStates, batch: SampleBatch, joints: bool, trace: ForceTrace
    ) -> None:
        if len(states):
            self.plant_time = float(states.t[-1])
            self.pose = tuple(float(x) for x in states.pose[-1])
            # The ball pushes the platform down: the normal contact force is -F_z of the
            # wrench the ball exerts on the platform (app/plant.py), positive in contact.
            fn = -states.wrench[:, 2]
            self.force = float(fn[-1])
            trace.extend(states.t, fn)
        if joints and len(batch):
            self.joints = tuple(float(x) for x in batch.q[-1])
        truth = batch.truth
        if truth is not None and len(truth.ball_pos):
            b = truth.ball_pos[-1]
            self.ball = (float(b[0]), float(b[1]), float(b[2]))


class Telemetry:
    """The buffers that readers copy: the contact force (:class:`ForceTrace`), the events
    (numbered from 1, the newest ``EVENTS_KEPT``) and the (station time, apex, reference)
    of the recent bounces: station time, not the plant's, because a reset restarts the
    plant's clock and readers take the apexes newer than the last they had. One thread
    writes; any thread reads."""

    def __init__(self, force_capacity: int) -> None:
        self.force_trace = ForceTrace(force_capacity)
        self._events: deque[tuple[int, dict[str, Any]]] = deque(maxlen=EVENTS_KEPT)
        self._event_seq = 0
        self._lock = threading.Lock()
        self._apexes: deque[tuple[float, float, float]] = deque(maxlen=APEXES_KEPT)

    # ---- events ------------------------------------------------------------------
    def push_event(self, rec: dict[str, Any]) -> None:
        """Append an event under the next number."""
        with self._lock:
            self._event_seq += 1
            self._events.append((self._event_seq, rec))

    def add_events(self, events: list[tuple[int, dict[str, Any]]]) -> None:
        """Append events numbered elsewhere (oldest first), as :meth:`numbered_since` gave them."""
        if events:
            with self._lock:
                self._events.extend(events)
                self._event_seq = events[-1][0]

    def numbered_since(self, seq: int) -> list[tuple[int, dict[str, Any]]]:
        """(number, event) of the events numbered above ``seq``, oldest first."""
        with self._lock:
            return [(s, rec) for s, rec in self._events if s > seq]

    def events_since(self, seq: int) -> tuple[list[dict[str, Any]], int]:
        """Events with a sequence number above ``seq`` (oldest first), and the newest."""
        with self._lock:
            return [rec for s, rec in self._events if s > seq], self._event_seq

    @property
    def event_seq(self) -> int:
        return self._event_seq

    # ---- apexes ------------------------------------------------------------------
    def add_apex(self, t: float, apex: float, reference: float) -> None:
        self._apexes.append((t, apex, reference))

    def add_apexes(self, apexes: list[tuple[float, float, float]]) -> None:
        self._apexes.extend(apexes)

    def clear_apexes(self) -> None:
        self._apexes.clear()

    def apex_history(self) -> list[tuple[float, float, float]]:
        """(station time, apex, reference) of the recent bounces."""
        return list(self._apexes)

    def last_apexes(self, n: int) -> tuple[float, ...]:
        """The heights of the last ``n`` apexes."""
        return tuple(a for _, a, _ in list(self._apexes)[-n:])


EVENT_KINDS: dict[type, str] = {
    ImpactStart: "impactstart",
    Impact: "impact",
    Apex: "apex",
    BounceEstimate: "bounceestimate",
    Lost: "lost",
}
"""The ``kind`` of each of the controller's events in the records clients read."""


def event_record(ev: BouncerEvent) -> dict[str, Any]:
    """A controller event as a JSON-ready dict: its ``kind`` (:data:`EVENT_KINDS`), then
    its fields."""
    out: dict[str, Any] = {"kind": EVENT_KINDS[type(ev)]}
    for f in dataclasses.fields(ev):
        out[f.name] = jsonable(getattr(ev, f.name))
    return out


def jsonable(v: object) -> Any:
    if isinstance(v, bool | int | str) or v is None:
        return v
    if isinstance(v, float | np.floating):
        x = float(v)
        return x if math.isfinite(x) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.ndarray):
        return [jsonable(x) for x in v.tolist()]
    if isinstance(v, list | tuple):
        return [jsonable(x) for x in v]
    if isinstance(v, enum.Enum):
        return jsonable(v.value)
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    return str(v)


def numbers(stats: Any) -> tuple[tuple[str, float], ...]:
    """The numeric fields of a statistics dataclass, as (name, value) pairs."""
    if not dataclasses.is_dataclass(stats) or isinstance(stats, type):
        return ()
    out = []
    for k, v in dataclasses.asdict(stats).items():
        if isinstance(v, bool | int | float):
            out.append((k, float(v)))
    return tuple(out)
