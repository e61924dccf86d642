"""Attract mode beside an operator, on the scripted loop ticked by hand: it waits for the
operator's quiet, runs on its own settings, gives the operator's back, and stopping it is
an ordinary success; apexes keep a station time that a reset does not restart."""

from __future__ import annotations

import dataclasses

from app.station.attract import AttractPlan
from app.station.runtime import StationRuntime
from app.station.state import Action, OperatorSettings, Outcome, Request, StationState
from tests.conftest import ScriptedLoop

S = StationState
MINE = OperatorSettings(drop_height=0.5, reference_height=0.65)


def ask(rt: StationRuntime, action: Action, settings: OperatorSettings | None = None) -> Outcome:
    fut = rt.submit(Request(action, settings))
    rt.tick_once()
    for _ in range(1000):  # a reset is answered once the plant's next samples came
        if fut.done():
            break
        rt.tick_once()
    return fut.result(timeout=0)


def run(rt: StationRuntime, ticks: int) -> None:
    for _ in range(ticks):
        rt.tick_once()


def station(loop: ScriptedLoop) -> StationRuntime:
    plan = AttractPlan(idle_ticks=50, run_ticks=3000, quiet_ticks=200, drop_height=0.75)
    return StationRuntime(loop, loop.spec, attract=plan, initial=MINE)


def test_the_demo_runs_on_its_own_settings_and_stop_gives_the_operators_back(
    scripted_loop: ScriptedLoop,
) -> None:
    rt = station(scripted_loop)
    assert rt.snapshot().next_demo_s is not None
    run(rt, 60)
    snap = rt.snapshot()
    assert snap.attract and snap.state is S.BOUNCING and snap.next_demo_s is None
    assert snap.settings.drop_height == 0.75 and snap.settings != MINE
    out = ask(rt, Action.STOP)
    assert out.accepted and out.state is S.IDLE  # no 409: the demo is handed over
    snap = rt.snapshot()
    assert not snap.attract and snap.settings == MINE
    assert scripted_loop.calls[-1] == "ref 0.65"  # the loop follows the operator's reference
    run(rt, 150)  # the operator acted: no demo within the quiet ticks
    assert not rt.snapshot().attract and rt.snapshot().state is S.IDLE
    assert ask(rt, Action.SETTINGS, dataclasses.replace(MINE, mode="1d")).accepted
    run(rt, 150)  # a settings change restarted the wait
    assert not rt.snapshot().attract
    run(rt, 100)
    assert rt.snapshot().attract


def test_a_settings_change_during_the_demo_hands_over_onto_the_operators_settings(
    scripted_loop: ScriptedLoop,
) -> None:
    rt = station(scripted_loop)
    run(rt, 60)
    demo = rt.snapshot().settings
    assert rt.snapshot().attract
    # the page builds its change on the settings it shows (the demo's): drop height 0.25
    out = ask(rt, Action.SETTINGS, dataclasses.replace(demo, drop_height=0.25))
    assert out.accepted and out.state is S.IDLE  # mode and drop change in idle: no 409
    assert rt.snapshot().settings == dataclasses.replace(MINE, drop_height=0.25)


def test_a_demo_ended_by_an_estop_fault_gives_the_operators_settings_back(
    scripted_loop: ScriptedLoop,
) -> None:
    from app.plant import Fault

    rt = station(scripted_loop)
    run(rt, 60)
    assert rt.snapshot().attract
    scripted_loop.fault = Fault("plant.test", "a test e-stop", severity="estop")
    run(rt, 5)
    scripted_loop.fault = None
    snap = rt.snapshot()
    assert snap.state is S.ESTOP and not snap.attract and snap.settings == MINE


def test_apexes_keep_a_station_time_across_a_reset(scripted_loop: ScriptedLoop) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    ask(rt, Action.ARM)
    ask(rt, Action.DROP)
    run(rt, 2500)
    first = rt.apex_history()
    assert len(first) >= 2
    ask(rt, Action.STOP)
    assert ask(rt, Action.RESET).accepted
    scripted_loop.t = 0.0  # a reset restarts the plant's clock
    ask(rt, Action.ARM)
    ask(rt, Action.DROP)
    run(rt, 2500)
    second = rt.apex_history()
    assert len(second) >= 2
    assert second[0][0] > first[-1][0]  # newer than every apex before the reset
    assert [t for t, _, _ in second] == sorted(t for t, _, _ in second)
