"""The station's start: it comes up idle when its plant answers, and in fault when not."""

from __future__ import annotations

import time
from typing import Any

import pytest

from app.plant import Fault
from app.station.runtime import StationRuntime
from app.station.startup import BACKLOG_SAMPLES, STARTUP_SETTLE_S, StartUp, behind_ns, late_fault
from app.station.state import Action, Request, StationState
from tests.conftest import ScriptedLoop, lumped_like_spec

S = StationState
WATCHDOG = Fault("bridge.watchdog", "no sample from the target for 25 ms", "error")


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def run(rt: StationRuntime, ticks: int) -> None:
    for _ in range(ticks):
        rt.tick_once()


def test_an_error_while_starting_is_shown_and_the_start_ends_once_samples_flow() -> None:
    loop = ScriptedLoop(lumped_like_spec())
    rt = StationRuntime(loop, loop.spec)
    loop.fault = WATCHDOG  # the link settles while the station starts
    run(rt, 30)
    snap = rt.snapshot()
    assert snap.state is S.IDLE and [f.code for f in snap.faults] == ["bridge.watchdog"]
    loop.fault = None
    run(rt, round(STARTUP_SETTLE_S / loop.spec.tick) + 2)
    assert rt.snapshot().state is S.IDLE
    loop.fault = WATCHDOG  # started: an error latches as ever
    rt.tick_once()
    assert rt.snapshot().state is S.FAULT


def test_an_error_that_lasts_beyond_the_start_is_a_fault() -> None:
    loop = ScriptedLoop(lumped_like_spec())
    clock = Clock()
    rt = StationRuntime(loop, loop.spec, startup=StartUp(timeout_s=3.0, clock=clock))
    loop.fault = WATCHDOG
    for _ in range(100):
        rt.tick_once()
        clock.now += 0.029  # 2.9 s of the start
    assert rt.snapshot().state is S.IDLE
    clock.now = 3.0
    rt.tick_once()
    assert rt.snapshot().state is S.FAULT
    assert [f.code for f in rt.snapshot().faults] == ["bridge.watchdog"]


def test_an_estop_or_the_operators_first_action_ends_the_start_at_once() -> None:
    loop = ScriptedLoop(lumped_like_spec())
    rt = StationRuntime(loop, loop.spec)
    loop.fault = Fault("bridge.estop", "the target is in e-stop; reset", "estop")
    rt.tick_once()
    assert rt.snapshot().state is S.ESTOP

    loop = ScriptedLoop(lumped_like_spec())
    rt = StationRuntime(loop, loop.spec)
    rt.submit(Request(Action.ARM))
    rt.tick_once()
    loop.fault = WATCHDOG
    rt.tick_once()
    assert rt.snapshot().state is S.FAULT


@pytest.mark.parametrize(
    ("paced", "end_ms", "previous_end_ms", "deadline_ms", "behind_ms"),
    [
        (True, 8, 0, 1, 8),  # a read that brought 8 samples of a bursty robot: on time
        (True, 1060, 1000, 30, 60),  # one tick of 60 ms: its samples waited that long
        (False, 8, 7, 1, 7),  # a simulator's own schedule: 7 ticks behind it
    ],
)
def test_a_loop_paced_by_its_plant_is_behind_by_its_own_ticks(
    paced: bool, end_ms: int, previous_end_ms: int, deadline_ms: int, behind_ms: int
) -> None:
    ms = 1_000_000
    assert behind_ns(paced, end_ms * ms, previous_end_ms * ms, deadline_ms * ms) == behind_ms * ms


def test_a_bridge_station_started_after_its_plant_comes_up_idle_from_fresh_samples() -> None:
    from app.bridge.kinematic import KinematicPlant
    from app.bridge.target import VirtualTarget
    from app.station.loop import build_loop

    with VirtualTarget(KinematicPlant(), port=0) as target:
        host, port = target.address
        # 200 ms watchdog: a loaded test machine may stall the target's thread beyond
        # 20 ms; what is checked here is how the station starts
        loop = build_loop("bridge", plant_params={"target": f"{host}:{port}", "watchdog": 0.2})
        sizes: list[int] = []
        step = loop.step

        def recorded() -> Any:
            tick = step()
            sizes.append(len(tick.batch))
            return tick

        loop.step = recorded
        rt = StationRuntime(loop, loop.plant.spec, realtime=False, on_close=loop.plant.close)
        time.sleep(0.3)  # the target sends while the station builds its server
        rt.start()
        try:
            deadline = time.monotonic() + 20.0  # generous: a slow machine only waits
            while time.monotonic() < deadline and (rt._startup.active or len(sizes) < 300):
                time.sleep(0.02)
        finally:
            rt.close()
        snap = rt.snapshot()
        assert not rt._startup.active and snap.state is S.IDLE
        assert [f for f in snap.faults if f.severity != "warning"] == []
        # the samples queued before the start were dropped: the loop began with fresh ones
        # (without, its first reads bring 256 samples each, seconds old)
        assert sum(1 for n in sizes[:3] if n > 4 * BACKLOG_SAMPLES) == 0, sizes[:10]


def test_a_late_loop_is_a_warning_that_says_by_how_much() -> None:
    robot = late_fault(120_000_000, True, 0.001)
    schedule = late_fault(75_400_000, False, 0.001)
    assert (robot.code, robot.severity) == (schedule.code, schedule.severity)
    assert (robot.code, robot.severity) == ("loop.late", "warning")
    assert robot.message == (
        "the control loop took 120 ms from one read of the robot's samples to the next"
    )
    assert schedule.message == (
        "the control loop fell 75 ms behind its 1000 Hz schedule and skipped ahead"
    )
