"""The station's start, and when its loop counts as late.

A station starts when its plant's samples flow. Until then (at most ``timeout_s``), an
error the plant reports is shown but does not latch the fault state: the robot's link
settles while the station starts (a virtual target beside the station may miss its
ticks while the station's processes start on the same cores). The start ends once the
samples have come without an error for ``settle_s`` of plant time, at the operator's
first action, or at the timeout; an error still reported after that latches as ever, so
a robot that never answers is a fault a few seconds after the start.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from app.plant import Fault, Plant

STARTUP_SETTLE_S = 0.2
"""Plant time of samples without an error that ends the start."""
STARTUP_TIMEOUT_S = 3.0
"""The start ends this long (wall time) after the first tick whatever the plant did."""

BACKLOG_READS = 16
BACKLOG_SAMPLES = 8
"""At the start, reads of a robot's samples are dropped until one brings at most this
many (16 reads at most: the link's queue holds 256 samples a read)."""

LATE_PERIODS = 50
"""The loop is late when it is this many periods behind its schedule."""


class StartUp:
    """Whether the station is still starting; :meth:`observe` once a tick."""

    def __init__(
        self,
        settle_s: float = STARTUP_SETTLE_S,
        timeout_s: float = STARTUP_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.settle_s = settle_s
        self.timeout_s = timeout_s
        self._clock = clock
        self.active = True
        self._since: float | None = None  # plant time of the first sample of a clean run
        self._deadline: float | None = None

    def observe(self, plant_time: float | None, error: bool) -> None:
        """One tick: the plant time of its last sample (None: no sample came) and whether
        the plant reported an error (or e-stop) fault in it."""
        if not self.active:
            return
        now = self._clock()
        if self._deadline is None:
            self._deadline = now + self.timeout_s
        if plant_time is None or error:
            self._since = None
        elif self._since is None:
            self._since = plant_time
        elif plant_time - self._since >= self.settle_s:
            self.active = False
        if now >= self._deadline:
            self.active = False

    def end(self) -> None:
        self.active = False


def behind_ns(paced_by_plant: bool, end: int, previous_end: int, deadline: int) -> int:
    """How far the loop is behind after a tick that ended at ``end`` (ns).

    On its own schedule (a simulator), behind the tick's deadline. A plant that paces
    the loop (the robot: its samples are the clock, a read takes all that came) is the
    schedule itself: a read that brings several samples is not late; the loop is behind
    by the time since the previous tick ended, for which the robot's samples waited."""
    return end - previous_end if paced_by_plant else end - deadline


def late_fault(behind: int, paced: bool, period_s: float) -> Fault:
    """The warning for a loop ``behind`` ns late: on a plant that paces the loop, the
    time between two of its reads; else how far behind its schedule it fell."""
    if paced:
        why = f"took {behind / 1e6:.0f} ms from one read of the robot's samples to the next"
    else:
        hz = 1 / period_s
        why = f"fell {behind / 1e6:.0f} ms behind its {hz:.0f} Hz schedule and skipped ahead"
    return Fault("loop.late", f"the control loop {why}", "warning")


def skip_backlog(plant: Plant, take_faults: Callable[[Sequence[Fault]], None]) -> None:
    """A plant that paces the loop (the robot) sends from the moment it is built: what
    queued before the loop starts is old. Read it away (its faults go to ``take_faults``,
    under the start's rules) until a read brings no more than a few ticks' samples."""
    for _ in range(BACKLOG_READS):
        try:
            batch = plant.read()
        except Exception:
            return  # the loop's first step meets it and reports it
        take_faults(batch.faults)
        if len(batch) <= BACKLOG_SAMPLES:
            return
