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
        if not self.count:
            return 0.0
        k = int(np.searchsorted(np.cumsum(self.bins), q / 100.0 * self.count))
        return min((k + 1) * self.BIN_NS, max(self.max_ns, 1)) / 1e6


SLOW_TICK_NS = 5_000_000  # a tick (or a gap between ticks) over 5 ms is recorded


@dataclass(frozen=True, slots=True)
class SlowTick:
    """A tick that took long, or started long after the previous one ended."""

    plant_time: float
    total_ms: float
    tick_ms: float  # of which tick_once (requests, control loop, snapshot)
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


class TickRecord:
    """The paced loop's timing since the window started: the periods (start to start),
    the compute times, the overruns (ticks that started more than a period late) and
    the most recent slow ticks."""

    def __init__(self) -> None:
        self.slow: deque[SlowTick] = deque(maxlen=20)
        self.reset()

    def reset(self) -> None:
        """Start a new window."""
        self.periods = LatencyHistogram()
        self.compute = LatencyHistogram()
        self.overruns = 0
        self.slow.clear()

    def stats(self, scheduling: str) -> PeriodStats:
        p, c = self.periods, self.compute
        return PeriodStats(
            p.count,
            p.mean_ms(),
            p.percentile_ms(50),
            p.percentile_ms(99),
            p.max_ns / 1e6,
            self.overruns,
            c.percentile_ms(99),
            scheduling,
            tuple(self.slow),
        )
