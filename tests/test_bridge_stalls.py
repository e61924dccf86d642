"""Issue 16 section 3: the station rides through stalls of its own loop process.

The station's loop process (app.station.process.LoopProcess on the bridge plant)
bounces the ball against the virtual target (``tflex target``: the thesis's lumped 1D
plant, in a process of its own at SCHED_FIFO where permitted, on the real clock); the
test stops the loop process with SIGSTOP and lets it go on with SIGCONT. Meanwhile the
target's samples wait in the station's socket buffer, stamped by the kernel on arrival,
and the target follows the 60 ms of plan it holds. Stalls shorter than that plan: the
station catches up on the backlog and the bouncing goes on, no fault on either end.
Longer: the target's own watchdog ramps the platform to neutral, the station shows that
fault, and a reset recovers.

One station and one target serve every case (the cases run in order; a case after a
fault resets first). The full table with figures: ``python -m benchmarks.bridge_stalls``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from app.bridge.protocol import Status
from app.station.process import LoopProcess
from app.station.state import StationState
from benchmarks.bridge_stalls import (
    TargetProcess,
    bouncing,
    error_codes,
    kill_case,
    stall,
    station_on,
    wait_until,
)

pytestmark = pytest.mark.slow


@dataclass
class Bench:
    target: TargetProcess
    station: LoopProcess


@pytest.fixture(scope="module")
def bench() -> Iterator[Bench]:
    target = TargetProcess()
    try:
        station = station_on(target)
        try:
            yield Bench(target, station)
        finally:
            station.close()
    finally:
        target.close()


@pytest.mark.parametrize("stall_ms", [10, 30, 50, 200, 2000])
def test_a_stall_of_the_loop_process(bench: Bench, stall_ms: int) -> None:
    station, target = bench.station, bench.target
    assert bouncing(station), station.snapshot()
    b0 = station.snapshot().bounces
    trips = target.counts()[0]
    took = stall(station.pid, stall_ms / 1000)
    if stall_ms <= 50:  # shorter than the 60 ms of plan the target holds: bounce on
        grew = wait_until(lambda: station.snapshot().bounces >= b0 + 2, 10.0)
        snap = station.snapshot()
        why = f"stall {took * 1e3:.1f} ms: {snap.state}, {snap.faults}"
        assert grew and snap.state is StationState.BOUNCING, why
        assert not error_codes(station), why
        assert target.counts()[0] == trips, why  # the target's watchdog never tripped
        return
    # the station really gone: the target's own watchdog ramped to neutral
    assert wait_until(lambda: target.counts()[0] == trips + 1, 10.0, poll=0.05)
    assert wait_until(lambda: bool(target.counts()[1] & Status.AT_NEUTRAL), 10.0, poll=0.05)
    assert wait_until(lambda: "bridge.setpoint_timeout" in error_codes(station), 10.0)
    assert station.snapshot().state is StationState.FAULT  # the station shows why
    assert bouncing(station, 1), station.snapshot()  # a reset recovers: bouncing again


def test_the_loop_process_killed_while_bouncing_over_the_bridge(bench: Bench) -> None:
    """Issue 16 section 4 on the bridge: ``kill -9`` of the loop process while bouncing.
    The server shows the fault and refuses actions as unavailable, the child is reaped,
    the target ramps to neutral by its own watchdog, and a reset starts the new loop
    process (once the target takes its new session) and bounces again."""
    k = kill_case(bench.station, bench.target)
    assert k["bouncing_before"] and k["fault_shown"] and k["actions_unavailable"], k
    assert k["exit_codes"] == [-9] and k["reaped"], k
    assert k["target_watchdog_tripped"] and k["target_ramped"], k
    assert k["reset_accepted"] and k["bounces_again"], k
