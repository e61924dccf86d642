"""The loop's timing: period and compute-time statistics and slow ticks, recorded in a
:class:`TickRecord` (the CPUs' idle states are held shallow by
:func:`app.realtime.hold_cpu_wake_latency`)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


class LatencyHistogram:
    """Durations in 10 µs bins up to 100 ms (the last bin holds everything longer), with
    the exact count, sum and maximum: O(1) per sample, percentiles in O(bins); a window of
    any length costs 80 kB."""

    BIN_NS = 10_000
    BINS = 10_000

    def __init__(self) -> None:
        self.bins = np.zeros(self.BINS, dtype=np.int64)
        self.count = 0
        self.sum_ns = 0
        self.max_ns = 0

    def clear(self) -> None:
        """Empty it, in place (no new buffer)."""
        self.bins[:] = 0
        self.count = self.sum_ns = self.max_ns = 0

    def add(self, ns: int) -> None:
        self.bins[min(ns // self.BIN_NS, self.BINS - 1)] += 1
        self.count += 1
        self.sum_ns += ns
        if ns > self.max_ns:
            self.max_ns = ns

    def mean_ms(self) -> float:
        return self.sum_ns / self.count / 1e6 if self.count else 0.0

    def percentile_ms(self, q: float) -> float:
        """Upper edge of the bin holding the q-th percentile (at most 10 µs high)."""
        return self.percentiles_ms((q,))[0]

    def percentiles_ms(self, qs: tuple[float, ...]) -> tuple[float, ...]:
        """:meth:`percentile_ms` of each of ``qs``, from one cumulative sum (10 us)."""
        if not self.count:
            return (0.0,) * len(qs)
        cum = np.cumsum(self.bins)
        top = max(self.max_ns, 1)
        ks = np.searchsorted(cum, [q / 100.0 * self.count for q in qs])
        return tuple(min((int(k) + 1) * self.BIN_NS, top) / 1e6 for k in ks)


PHASES = (
    "requests",
    "read",
    "sensing",
    "detection",
    "planning",
    "guard",
    "command",
    "publish",
)
"""The blocks of a tick, in order: the operator's requests applied, the plant's samples
read, sensed (wrench, pose), the impact detector, the bouncer's planning (estimators, law,
trajectory), the setpoint guard, the plan sent to the plant, and the publishing (events,
telemetry buffers, snapshot, the loop process's frames)."""
(REQUESTS, READ, SENSING, DETECTION, PLANNING, GUARD, COMMAND, PUBLISH) = range(len(PHASES))


@dataclass(frozen=True, slots=True)
class PhaseStats:
    """One block's time per tick over the window (ms): every tick counts, 0 where the
    block did not run."""

    name: str
    p50_ms: float
    p99_ms: float
    max_ms: float


class PhaseClock:
    """Where a tick's time goes: the loop stamps ``time.perf_counter_ns()`` around each
    block and adds the difference with :meth:`add`; :meth:`end_tick` puts this tick's
    sums into one preallocated :class:`LatencyHistogram` per block of :data:`PHASES`.
    Nothing is allocated per tick but the integers themselves (which the cyclic GC does
    not track)."""

    __slots__ = ("_ns", "hist")

    def __init__(self) -> None:
        self.hist = tuple(LatencyHistogram() for _ in PHASES)
        self._ns = [0] * len(PHASES)

    def add(self, phase: int, ns: int) -> None:
        self._ns[phase] += ns

    def end_tick(self) -> None:
        ns = self._ns
        for i, h in enumerate(self.hist):
            h.add(ns[i])
            ns[i] = 0

    def reset(self) -> None:
        """Start a new window (a tick in progress keeps its sums)."""
        for h in self.hist:
            h.clear()

    def stats(self) -> tuple[PhaseStats, ...]:
        out = []
        for name, h in zip(PHASES, self.hist, strict=True):
            p50, p99 = h.percentiles_ms((50.0, 99.0))
            out.append(PhaseStats(name, p50, p99, h.max_ns / 1e6))
        return tuple(out)


SLOW_TICK_NS = 5_000_000  # a tick (or a gap between ticks) over 5 ms is recorded


@dataclass(frozen=True, slots=True)
class SlowTick:
    """A tick that took long, or started long after the previous one ended."""

    plant_time: float
    total_ms: float
    tick_ms: float  # of which the tick's own work (requests to publishing)
    gap_ms: float  # from the end of the previous tick to the start of this one
    state: str


@dataclass(frozen=True, slots=True)
class PeriodStats:
    """Loop period statistics over the recorded window (ms)."""

    count: int
    mean_ms: float
    p50_ms: float
    p99_ms: float
    max_ms: float
    overruns: int
    """Ticks that started more than one period late."""
    compute_p99_ms: float
    scheduling: str
    slow: tuple[SlowTick, ...] = ()
    """The most recent slow ticks (diagnosis)."""
    compute_max_ms: float = 0.0
    """The longest compute of one tick."""
    phases: tuple[PhaseStats, ...] = ()
    """Where the ticks' time went, a block of :data:`PHASES` each."""
    memory: str = ""
    """How the loop process's memory is held (locked, or why not; the collector)."""


class TickRecord:
    """The paced loop's timing since the window started: the periods (start to start),
    the compute times, the overruns (ticks that started more than a period late) and
    the most recent slow ticks."""

    def __init__(self) -> None:
        self.slow: deque[SlowTick] = deque(maxlen=20)
        self.phases = PhaseClock()
        self.periods = LatencyHistogram()
        self.compute = LatencyHistogram()
        self.overruns = 0

    def reset(self) -> None:
        """Start a new window."""
        self.periods.clear()
        self.compute.clear()
        self.phases.reset()
        self.overruns = 0
        self.slow.clear()

    def stats(self, scheduling: str, memory: str = "") -> PeriodStats:
        p, c = self.periods, self.compute
        p50, p99 = p.percentiles_ms((50.0, 99.0))
        return PeriodStats(
            p.count,
            p.mean_ms(),
            p50,
            p99,
            p.max_ns / 1e6,
            self.overruns,
            c.percentile_ms(99),
            scheduling,
            tuple(self.slow),
            c.max_ns / 1e6,
            self.phases.stats(),
            memory,
        )
