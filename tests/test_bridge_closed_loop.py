"""1D bouncing through the bridge, the target stepped in lockstep with the station.

The virtual target serves the thesis's lumped 1D plant; the station's own loop
(app.station.loop.ControlLoop with the Bouncer) drives it over loopback UDP, optionally
through the fault relay. All of them run on one simulated clock (app.bridge.lockstep):
the target reads its plant one tick at a time while the station waits for the batch, so
every assertion holds or fails whatever the machine's load. The bounces are judged from
what crossed the bridge: the contact force in the samples (``tau_z = -F_c``), its
contact onsets and the flight times between them. The same runs in real time, target
and relay in processes of their own: ``python -m benchmarks.bridge_closed_loop``.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.bounce.bouncer import BounceParams, Bouncer
from app.bridge.client import BridgePlant, connect
from app.bridge.lockstep import Lockstep
from app.bridge.protocol import Status
from app.bridge.relay import FaultRelay, LinkFaults, RelayConfig
from app.bridge.target import VirtualTarget
from app.station.loop import ControlLoop
from benchmarks.bridge_closed_loop import Run, bounce_on, sustained
from sim.lumped import LumpedParams, LumpedPlant1D

pytestmark = pytest.mark.slow


def _target(world: Lockstep, port: int = 0, boot: int | None = None) -> VirtualTarget:
    return VirtualTarget(LumpedPlant1D(LumpedParams()), port=port, clock=world, boot=boot).start()


def _loop(bp: BridgePlant) -> ControlLoop:
    return ControlLoop(bp, Bouncer(BounceParams(), bp.spec.limits, bp.spec.tick))


def _assert_sustained(run: Run, seconds: float, allow_lost: bool = False) -> None:
    """Bouncing went on to the end near the reference (benchmarks.bridge_closed_loop's
    floors, which the real-time run is held to as well)."""
    problems = sustained(run, seconds, allow_lost=allow_lost)
    assert not problems, f"{problems}; link: {run.stats}"


def test_bouncing_1d_through_the_bridge_for_20_s() -> None:
    world = Lockstep()
    target = _target(world)
    bp = connect(target.address, clock=world)
    try:
        run = bounce_on(_loop(bp), bp, 20.0)
    finally:
        bp.close()
        target.stop()
    s = run.stats
    # in lockstep on loopback nothing is lost, late or out of order: every tick arrives
    assert np.allclose(np.diff(run.t), 0.001) and len(run.t) >= 19_990
    assert s.garbage == s.batches_lost == s.samples_missing == s.reordered == 0
    assert s.watchdog_trips == 0 and target.stats().timeouts == 0
    _assert_sustained(run, 20.0)


def test_the_lockstep_run_is_the_same_run_every_time() -> None:
    runs = []
    for _ in range(2):
        world = Lockstep()
        target = _target(world, boot=7)
        bp = connect(target.address, clock=world)
        try:
            runs.append(bounce_on(_loop(bp), bp, 2.0))
        finally:
            bp.close()
            target.stop()
    a, b = runs
    assert len(a.impacts()) >= 2  # the ball was dropped and bounced
    assert np.array_equal(a.t, b.t) and np.array_equal(a.force, b.force)


def test_bouncing_through_a_faulty_link_and_again_after_a_target_restart() -> None:
    """5 % loss and 2 ms delay each way, with some reordering, duplicates and garbage;
    then the target restarts mid-run: the station sees it, resets, and bounces again."""
    world = Lockstep()
    target = _target(world)
    port = target.address[1]
    faults = LinkFaults(loss=0.05, delay=0.002, reorder=0.01, duplicate=0.01, garbage=0.01)
    relay = FaultRelay(target.address, config=RelayConfig(faults, faults, seed=3), clock=world)
    relay.start()
    try:
        bp = connect(relay.address, clock=world)
        try:
            run = bounce_on(_loop(bp), bp, 10.0)
        finally:
            bp.close()
        assert 0.02 < run.stats.loss < 0.1
        assert run.stats.garbage > 0 and run.stats.duplicates > 0
        _assert_sustained(run, 10.0, allow_lost=True)

        bp = connect(relay.address, clock=world)  # a station running when it restarts
        try:
            loop = _loop(bp)
            seen: set[str] = set()
            for _ in range(200):
                seen |= {f.code for f in loop.step().faults}
            assert not seen
            target.stop()  # the target restarts: away for 0.3 s, then the same address
            end = world.now() + 0.3
            while world.now() < end:
                seen |= {f.code for f in loop.step().faults}
            assert "bridge.watchdog" in seen and "bridge.restart" not in seen
            target = _target(world, port)
            end = world.now() + 2.0
            while "bridge.restart" not in seen and world.now() < end:
                seen |= {f.code for f in loop.step().faults}
            assert "bridge.restart" in seen and bp.stats().restarts == 1
            again = bounce_on(loop, bp, 6.0)  # reset, arm, drop: bouncing again
        finally:
            bp.close()
        _assert_sustained(again, 6.0, allow_lost=True)
    finally:
        relay.stop()
        target.stop()


def test_a_target_that_stops_on_its_own_puts_the_bouncing_station_in_fault_at_once() -> None:
    """Issue 13: the station runtime on the bridge, bouncing; the target disables itself
    (its own stop). The tick that reads the first batch showing it is the tick the
    station leaves ``bouncing`` for ``fault``, and no bounce is counted after it."""
    from app.station.runtime import StationRuntime
    from app.station.state import Action, Request, StationState

    world = Lockstep()
    target = _target(world)
    bp = connect(target.address, clock=world)
    try:
        rt = StationRuntime(_loop(bp), bp.spec, realtime=False)
        for action in (Action.ARM, Action.DROP):
            fut = rt.submit(Request(action))
            rt.tick_once()
            assert fut.result(0).accepted
        end = world.now() + 3.0
        while world.now() < end:
            rt.tick_once()
        snap = rt.snapshot()
        assert snap.state is StationState.BOUNCING and snap.bounces >= 3
        target.local_stop()
        t_stop = world.now()
        while bp.stats().target_status & Status.ENABLED:
            assert rt.snapshot().state is StationState.BOUNCING
            rt.tick_once()
        assert rt.snapshot().state is StationState.FAULT  # the same tick
        assert world.now() == pytest.approx(t_stop + 0.001)  # the target's next tick
        bounces = rt.snapshot().bounces
        end = world.now() + 2.0
        while world.now() < end:
            rt.tick_once()
        assert rt.snapshot().state is StationState.FAULT and rt.snapshot().bounces == bounces
    finally:
        bp.close()
        target.stop()
