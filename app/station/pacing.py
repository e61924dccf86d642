"""The paced loop's schedule: absolute deadlines (:class:`Pacer`), its timing kept in a
:class:`~app.station.timing.TickRecord`, its lateness judged by
:mod:`app.station.startup`'s rule."""

from __future__ import annotations

import time

from app.station.startup import LATE_PERIODS, behind_ns
from app.station.timing import SLOW_TICK_NS, SlowTick, TickRecord


class Pacer:
    """Absolute deadlines: tick k starts at t0 + k * period (perf_counter_ns); a tick more
    than ``LATE_PERIODS`` behind resynchronises instead of bursting. A plant that paces the
    loop is the schedule itself (:func:`~app.station.startup.behind_ns`): no sleep. Each
    tick is :meth:`begin`, the tick, :meth:`end`, :meth:`wait`; ``record`` keeps its
    timing."""

    def __init__(self, period_ns: int, paced_by_plant: bool, record: TickRecord) -> None:
        self.period = period_ns
        self.paced = paced_by_plant
        self.record = record
        self.deadline = time.perf_counter_ns()
        self.last_start = 0
        self.last_end = self.deadline
        self.start = 0

    def begin(self) -> None:
        """A tick starts: its period and whether it started more than a period late."""
        start = time.perf_counter_ns()
        if self.last_start:
            self.record.periods.add(start - self.last_start)
            if start - self.deadline > self.period:
                self.record.overruns += 1
        self.last_start = self.start = start

    def end(self, mid: int, plant_time: float, state: object, starting: bool) -> int:
        """The tick (its own part done at ``mid``) ended: its compute time, a slow tick
        kept, the next deadline. While the station is ``starting`` the schedule follows
        the ticks (no lateness kept); else a loop this late resynchronises and the
        lateness (ns) is returned (0: on time)."""
        start, period = self.start, self.period
        end = time.perf_counter_ns()
        if end - start > SLOW_TICK_NS or start - self.last_end > SLOW_TICK_NS + period:
            self.record.slow.append(
                SlowTick(
                    plant_time,
                    (end - start) / 1e6,
                    (mid - start) / 1e6,
                    (start - self.last_end) / 1e6,
                    str(state),
                )
            )
        behind = behind_ns(self.paced, end, self.last_end, self.deadline + period)
        self.last_end = end
        self.record.compute.add(end - start)
        self.deadline += period
        if starting:
            self.deadline = max(self.deadline, end)  # paced as ever, but no lateness kept
        elif behind > LATE_PERIODS * period:
            self.deadline = end
            return behind
        return 0

    def wait(self) -> None:
        """Sleep until the next deadline (not on a plant that paces the loop)."""
        delay = self.deadline - time.perf_counter_ns()
        if delay > 0 and not self.paced:
            time.sleep(delay / 1e9)
