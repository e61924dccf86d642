"""The loop's own causes of long ticks and of memory growth, on the real lumped plant
stepped tick by tick (no clock): where a tick's time goes is recorded block by block, the
ticks make no reference cycles (so the loop process may run with the collector off), the
loop process runs with it off, and the memory held stays flat over many ticks."""

from __future__ import annotations

import gc
import time
import tracemalloc
from collections import deque

import numpy as np

from app.bounce.calibration import CalibrationState, Contact, ImpulseGainCalibrator
from app.station.attract import AttractPlan
from app.station.loop import STOP_CHUNK, ControlLoop, build_loop
from app.station.process import LoopProcess
from app.station.runtime import StationRuntime
from app.station.state import Action, Request, StationState
from app.station.timing import PHASES

PERIOD = 0.001


def _runtime(run_s: float = 3.0) -> StationRuntime:
    """The lumped station in attract mode: a demo run of ``run_s`` after 0.2 s idle."""
    loop = build_loop("lumped")
    plan = AttractPlan(idle_ticks=200, run_ticks=round(run_s / PERIOD), quiet_ticks=0)
    return StationRuntime(loop, loop.plant.spec, period_s=PERIOD, realtime=False, attract=plan)


def _run(rt: StationRuntime, ticks: int) -> None:
    for _ in range(ticks):
        rt.tick_once()


def test_every_block_of_a_tick_is_timed_by_a_stepped_runtime() -> None:
    rt = _runtime()
    _run(rt, 2500)  # a drop and the first bounces
    assert rt.snapshot().state is StationState.BOUNCING and rt.snapshot().bounces >= 1
    phases = {p.name: p for p in rt.period_stats().phases}
    assert tuple(phases) == PHASES
    for name in ("read", "sensing", "detection", "planning", "guard", "command", "publish"):
        assert phases[name].max_ms > 0.0, name
    hist = rt._times.phases.hist
    assert all(h.count == 2500 for h in hist)  # every tick counts in every block
    rt.reset_stats()
    assert all(h.count == 0 for h in hist)


def test_a_stop_ramps_a_chunk_a_tick_to_what_the_whole_ramp_would_be() -> None:
    """The live stop guards its ramp to neutral ``STOP_CHUNK`` samples a tick; the
    setpoints that leave are those of the guard's ramp over the whole at once."""
    rt = _runtime(run_s=60.0)
    _run(rt, 1800)
    loop = rt.loop
    assert isinstance(loop, ControlLoop)
    assert rt.snapshot().state is StationState.BOUNCING
    whole = loop.guard.ramp_to_neutral(loop._guard_state_at(loop.t + loop.plant.spec.tick))
    rt.submit(Request(Action.STOP))
    rt.tick_once()
    ramp = loop._ramp
    assert ramp is not None and ramp.next == STOP_CHUNK  # only the first chunk now
    n = len(ramp.request)
    assert n > 2 * STOP_CHUNK
    _run(rt, n // STOP_CHUNK + 1)
    assert loop._ramp is None
    plan = loop.plan
    assert plan is not None and len(plan) == len(whole)
    assert np.array_equal(plan.t, whole.t)
    assert np.abs(plan.pose - whole.pose).max() < 1e-12


def test_the_ticks_make_no_reference_cycles() -> None:
    """With the collector off, nothing the ticks leave behind is cyclic garbage: the
    loop process's memory is freed by reference counting alone."""
    rt = _runtime(run_s=2.0)
    _run(rt, 500)
    gc.collect()
    gc.disable()
    try:
        _run(rt, 4000)  # idle, a drop, bounces, the end of the demo (a stop), idle
        found = gc.collect()
    finally:
        gc.enable()
    assert rt.snapshot().bounces >= 1
    assert found == 0


def test_memory_held_stays_flat_over_many_ticks() -> None:
    """Once its bounded buffers are full, the station holds no more allocations after
    another 3,000 ticks of demo runs (bounces, stops, idle) than before them (traced
    from the start, so what the ticks free counts too)."""
    tracemalloc.start()
    try:
        rt = _runtime(run_s=1.2)
        rt.telemetry._events = deque(maxlen=16)  # small buffers: full within the warm-up
        rt.telemetry._apexes = deque(maxlen=4)
        _run(rt, 3000)
        gc.collect()
        before = tracemalloc.take_snapshot()
        seq = rt.event_seq
        _run(rt, 3000)
        gc.collect()
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    diff = after.compare_to(before, "filename")
    blocks = sum(s.count_diff for s in diff)
    assert rt.event_seq - seq > 10  # impacts, apexes, demo runs ending and starting
    # by allocation count (a plan's arrays are a few blocks whatever their length): one
    # block kept a tick would be 3,000; the caches that fill to their bound some hundreds
    assert blocks < 1000, [(str(s.traceback), s.count_diff) for s in diff[:5]]


def test_the_loop_process_runs_with_the_collector_off() -> None:
    lp = LoopProcess("lumped", realtime=False)
    try:
        lp.start()
        deadline = time.monotonic() + 30.0
        while not lp.period_stats().memory and time.monotonic() < deadline:
            time.sleep(0.05)
        memory = lp.period_stats().memory
    finally:
        lp.close()
    assert "collector off" in memory and "start-up objects frozen" in memory
    assert "memory not locked" in memory  # realtime off: not asked


def test_the_impulse_calibration_holds_no_more_than_its_window() -> None:
    """Bounce after bounce at changing heights (the drag identified), the calibration's
    memory (its window and the caches of its flights) stops growing once the window is
    full: 600 bounces more hold no more than the first 200 did."""
    cal = ImpulseGainCalibrator()
    state = CalibrationState.initial(0.5)
    rng = np.random.default_rng(7)
    t = 0.0

    def bounces(n: int) -> None:
        nonlocal state, t
        for _ in range(n):
            dt = float(rng.uniform(0.4, 0.9))  # flights of clearly different heights
            c = Contact(t, t + 0.004, float(rng.uniform(0.2, 0.3)), 0.0, 0.001)
            state, _ = cal.update(state, c)
            t += 0.004 + dt

    tracemalloc.start()
    try:
        bounces(200)
        gc.collect()
        held = tracemalloc.get_traced_memory()[0]
        bounces(600)
        gc.collect()
        grown = tracemalloc.get_traced_memory()[0] - held
    finally:
        tracemalloc.stop()
    assert len(state.pairs) == cal.p.window
    assert grown < 30_000, grown  # bytes; the caches as they were grew ~7 kB a bounce
