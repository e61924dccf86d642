"""The station runtime's state machine, ticked by hand on a scripted loop."""

from __future__ import annotations

import time
from typing import Any

import pytest

from app.plant import Fault
from app.station.attract import AttractPlan
from app.station.runtime import NOTE_HOLD_S, StationRuntime
from app.station.state import Action, OperatorSettings, Request, StationState
from tests.conftest import ScriptedLoop, lumped_like_spec

S = StationState


def ask(rt: StationRuntime, action: Action, settings: OperatorSettings | None = None):
    fut = rt.submit(Request(action, settings))
    rt.tick_once()
    return fut.result(timeout=0)


def run(rt: StationRuntime, ticks: int) -> None:
    for _ in range(ticks):
        rt.tick_once()


def test_request_is_applied_at_the_next_tick_not_before(scripted_loop: ScriptedLoop) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    fut = rt.submit(Request(Action.ARM))
    assert not fut.done()
    assert scripted_loop.calls == []
    rt.tick_once()
    assert fut.result(timeout=0).accepted
    # arming hands the loop the operator's reference first, then the drop height
    assert scripted_loop.calls == ["ref 0.5", "arm"]
    assert rt.snapshot().state is S.ARMED


def test_full_cycle_idle_armed_bouncing_stopped_idle(scripted_loop: ScriptedLoop) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    assert ask(rt, Action.ARM).state is S.ARMED
    assert ask(rt, Action.DROP).state is S.BOUNCING
    run(rt, 2500)  # 0.5 m drop, 0.5 m reference: a bounce every ~0.64 s
    snap = rt.snapshot()
    assert snap.bounces == scripted_loop.bounces >= 3
    assert len(snap.last_apexes) >= 2
    assert snap.last_apexes[-1] == pytest.approx(0.5, abs=0.01)
    t_o, z_o, v_o = snap.ball_flight or (0.0, 1.0, 0.0)
    assert z_o == 0.0 and v_o == pytest.approx((2 * 9.81 * 0.5) ** 0.5) and t_o <= 2.5
    assert ask(rt, Action.STOP).state is S.STOPPED
    assert rt.snapshot().ball_flight is None  # no flight to show once stopped
    assert ask(rt, Action.RESET).state is S.IDLE
    kinds = [e["kind"] for e in rt.events_since(0)[0]]
    assert {"impact", "apex", "state"} <= set(kinds)


def test_lost_ball_goes_to_lost_then_reset_to_idle(scripted_loop: ScriptedLoop) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    scripted_loop.lose_after = 2
    ask(rt, Action.ARM)
    ask(rt, Action.DROP)
    run(rt, 3000)
    assert rt.snapshot().state is S.LOST
    assert "stop" in scripted_loop.calls
    assert not ask(rt, Action.ARM).accepted  # lost needs a reset first
    assert ask(rt, Action.RESET).state is S.IDLE


@pytest.mark.parametrize(
    ("state_actions", "refused"),
    [
        ((), [Action.DROP, Action.STOP, Action.RESET]),
        ((Action.ARM,), [Action.ARM, Action.RESET]),
        ((Action.ARM, Action.DROP), [Action.ARM, Action.DROP, Action.RESET]),
        ((Action.ARM, Action.STOP), [Action.ARM, Action.DROP, Action.STOP]),
        ((Action.ESTOP,), [Action.ARM, Action.DROP, Action.STOP]),
    ],
)
def test_actions_the_state_does_not_allow_are_refused_and_change_nothing(
    scripted_loop: ScriptedLoop, state_actions: tuple[Action, ...], refused: list[Action]
) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    for a in state_actions:
        assert ask(rt, a).accepted
    before = rt.snapshot().state
    calls = list(scripted_loop.calls)
    for a in refused:
        out = ask(rt, a)
        assert not out.accepted
        assert str(a) in out.reason and str(before) in out.reason
    assert rt.snapshot().state is before
    assert scripted_loop.calls == calls


def test_estop_from_every_state_needs_a_reset(scripted_loop: ScriptedLoop) -> None:
    for prefix in ((), (Action.ARM,), (Action.ARM, Action.DROP)):
        loop = ScriptedLoop(lumped_like_spec())
        rt = StationRuntime(loop, loop.spec)
        for a in prefix:
            ask(rt, a)
        assert ask(rt, Action.ESTOP).state is S.ESTOP
        run(rt, 100)
        assert rt.snapshot().state is S.ESTOP
        assert ask(rt, Action.RESET).state is S.IDLE


def test_error_fault_latches_fault_state_until_reset_after_it_clears(
    scripted_loop: ScriptedLoop,
) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    ask(rt, Action.ARM)
    ask(rt, Action.DROP)
    scripted_loop.fault = Fault("watchdog", "no sample for 20 ms", "error")
    rt.tick_once()
    snap = rt.snapshot()
    assert snap.state is S.FAULT
    assert [f.code for f in snap.faults] == ["watchdog"]
    assert "stop" in scripted_loop.calls
    ask(rt, Action.RESET)
    rt.tick_once()
    assert rt.snapshot().state is S.FAULT  # the plant still reports it: back to fault
    scripted_loop.fault = None
    assert ask(rt, Action.RESET).state is S.IDLE
    assert rt.snapshot().faults == ()


def test_estop_severity_fault_enters_estop_and_warning_only_reports(
    scripted_loop: ScriptedLoop,
) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    scripted_loop.fault = Fault("limit.velocity", "limited", "warning")
    run(rt, 3)
    assert rt.snapshot().state is S.IDLE
    assert [f.code for f in rt.snapshot().faults] == ["limit.velocity"]
    scripted_loop.fault = None
    run(rt, round(NOTE_HOLD_S / scripted_loop.spec.tick) + 1)
    assert rt.snapshot().faults == ()  # a warning is shown for a while, then drops off
    scripted_loop.fault = Fault("bridge.estop", "target e-stop pressed", "estop")
    rt.tick_once()
    assert rt.snapshot().state is S.ESTOP


def test_settings_mode_and_drop_height_only_in_idle_reference_any_time(
    scripted_loop: ScriptedLoop,
) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    s = OperatorSettings("1d", 0.75, 0.6, 0.0)
    assert ask(rt, Action.SETTINGS, s).accepted
    assert "ref 0.6" in scripted_loop.calls
    ask(rt, Action.ARM)
    assert scripted_loop.drop_height == 0.75
    out = ask(rt, Action.SETTINGS, OperatorSettings("1d", 1.0, 0.6, 0.0))
    assert not out.accepted and "idle" in out.reason
    assert rt.snapshot().settings == s
    assert ask(rt, Action.SETTINGS, OperatorSettings("1d", 0.75, 0.8, 0.0)).accepted
    assert scripted_loop.ref == 0.8


def test_robot_drop_waits_for_the_first_impact() -> None:
    loop = ScriptedLoop(lumped_like_spec(can_drop_ball=False))
    rt = StationRuntime(loop, loop.spec)
    ask(rt, Action.ARM)
    assert ask(rt, Action.DROP).state is S.ARMED
    assert rt.snapshot().awaiting_pin
    loop.z, loop.v = 0.5, 0.0  # the operator pulls the pin
    run(rt, 400)
    snap = rt.snapshot()
    assert snap.state is S.BOUNCING and snap.bounces == 1 and not snap.awaiting_pin


def test_attract_mode_starts_when_idle_and_yields_to_the_operator(
    scripted_loop: ScriptedLoop,
) -> None:
    plan = AttractPlan(idle_ticks=50, run_ticks=3000, quiet_ticks=200)
    rt = StationRuntime(scripted_loop, scripted_loop.spec, attract=plan)
    run(rt, 60)
    snap = rt.snapshot()
    assert snap.attract and snap.state is S.BOUNCING
    run(rt, 2000)
    assert rt.snapshot().bounces >= 1
    # the operator takes over: attract ends, station idle, the arm is applied
    assert ask(rt, Action.ARM).state is S.ARMED
    assert not rt.snapshot().attract
    assert ask(rt, Action.STOP).accepted and ask(rt, Action.RESET).accepted
    run(rt, 100)  # quiet period after an operator request
    assert not rt.snapshot().attract


def test_attract_mode_cycles_after_its_run(scripted_loop: ScriptedLoop) -> None:
    plan = AttractPlan(idle_ticks=10, run_ticks=500)
    rt = StationRuntime(scripted_loop, scripted_loop.spec, attract=plan)
    refs = set()
    for _ in range(2000):
        rt.tick_once()
        if rt.snapshot().attract:
            refs.add(rt.snapshot().settings.reference_height)
    assert len(refs) >= 2


def test_no_attract_on_a_plant_that_cannot_drop() -> None:
    loop = ScriptedLoop(lumped_like_spec(can_drop_ball=False))
    rt = StationRuntime(loop, loop.spec, attract=AttractPlan(idle_ticks=5, run_ticks=100))
    run(rt, 50)
    assert not rt.snapshot().attract and rt.snapshot().state is S.IDLE


def test_paced_thread_ticks_at_the_period_and_reports_statistics(
    scripted_loop: ScriptedLoop,
) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec, realtime=False)
    t0 = time.monotonic()
    rt.start()
    try:
        fut = rt.submit(Request(Action.ARM))
        assert fut.result(timeout=2).accepted
        deadline = time.monotonic() + 5
        while rt.snapshot().seq < 200 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        rt.close()
    elapsed = time.monotonic() - t0
    st = rt.period_stats()
    assert st.count >= 199
    # paced on absolute deadlines: never more ticks than periods elapsed (a free-running
    # loop would do thousands in this time)
    assert rt.snapshot().seq <= elapsed / scripted_loop.spec.tick + 1
    assert st.scheduling.startswith("normal")
    assert "stop" in scripted_loop.calls  # closing sends the platform to neutral


def test_force_trace_returns_only_new_samples(scripted_loop: ScriptedLoop) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    run(rt, 10)
    t, _f, cur = rt.force_trace.since(0)
    assert len(t) == 10 and cur == 10
    run(rt, 5)
    t2, _, cur2 = rt.force_trace.since(cur)
    assert len(t2) == 5 and t2[0] > t[-1] and cur2 == 15


def test_latency_histogram_percentiles_match_numpy_within_a_bin() -> None:
    import numpy as np

    from app.station.timing import LatencyHistogram

    rng = np.random.default_rng(3)
    ns = (rng.gamma(20.0, 50_000.0, size=20_000)).astype(np.int64)  # ~1 ms periods
    h = LatencyHistogram()
    for x in ns:
        h.add(int(x))
    for q in (50, 99):
        exact = float(np.percentile(ns, q)) / 1e6
        assert exact - 1e-6 <= h.percentile_ms(q) <= exact + 0.0101
    assert h.max_ns == ns.max() and h.count == len(ns)
    assert abs(h.mean_ms() - ns.mean() / 1e6) < 1e-9


def test_a_loop_that_cannot_keep_up_is_reported() -> None:
    class SlowLoop(ScriptedLoop):
        def step(self):
            time.sleep(0.003)  # 3 ms per 1 ms tick
            return super().step()

    loop = SlowLoop(lumped_like_spec())
    rt = StationRuntime(loop, loop.spec, realtime=False)
    rt.start()
    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not rt.snapshot().faults:
            time.sleep(0.02)
    finally:
        rt.close()
    codes = [f.code for f in rt.snapshot().faults]
    assert codes == ["loop.late"] and rt.snapshot().state is S.IDLE
    assert rt.period_stats().overruns > 0


def test_an_exception_in_the_control_loop_is_a_fault_not_a_dead_thread(
    scripted_loop: ScriptedLoop, capsys: pytest.CaptureFixture[str]
) -> None:
    rt = StationRuntime(scripted_loop, scripted_loop.spec)
    ask(rt, Action.ARM)
    ask(rt, Action.DROP)
    original = scripted_loop.step
    scripted_loop.step = lambda: 1 / 0  # type: ignore[method-assign,assignment,return-value]
    run(rt, 3)
    snap = rt.snapshot()
    assert snap.state is S.FAULT
    assert [f.code for f in snap.faults] == ["loop.exception"]
    assert "ZeroDivisionError" in snap.faults[0].message
    assert capsys.readouterr().err.count("Traceback") == 1  # printed once, not every tick
    scripted_loop.step = original  # type: ignore[method-assign]
    assert ask(rt, Action.RESET).state is S.IDLE
    run(rt, 3)
    assert rt.snapshot().state is S.IDLE and rt.snapshot().faults == ()


def test_a_plant_behind_a_link_shows_its_counters_and_only_a_paced_one_skips_its_backlog(
    scripted_loop: ScriptedLoop,
) -> None:
    from dataclasses import dataclass

    from app.plant import LinkStats, PacedPlant

    @dataclass(frozen=True)
    class Counters:
        lost: int
        latency_ms: float
        state: str  # not a number: not shown

    class LinkedPlant:
        def __init__(self, paces: bool) -> None:
            self.paces_loop = paces
            self.reads = 0

        def stats(self) -> Counters:
            return Counters(3, 0.25, "up")

        def read(self) -> Any:
            self.reads += 1
            return scripted_loop.step().batch  # one sample a read: no backlog

    for paces, reads in ((True, 1), (False, 0)):
        plant = LinkedPlant(paces)
        assert isinstance(plant, PacedPlant) and isinstance(plant, LinkStats)
        scripted_loop.plant = plant  # type: ignore[attr-defined]
        rt = StationRuntime(scripted_loop, scripted_loop.spec)
        assert rt.snapshot().link == (("lost", 3.0), ("latency_ms", 0.25))
        rt._skip_backlog()
        assert plant.reads == reads
    del scripted_loop.plant  # type: ignore[attr-defined]
    rt = StationRuntime(scripted_loop, scripted_loop.spec)  # a loop without a plant
    assert rt.snapshot().link == ()
