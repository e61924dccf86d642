"""The loop in its own process, driven through :class:`LoopProcess` on the lumped plant."""

from __future__ import annotations

import time

import pytest

from app.station.process import LoopProcess, wait_for_state
from app.station.state import Action, OperatorSettings, Request, StationState


def test_loop_process_arms_drops_bounces_and_closes() -> None:
    lp = LoopProcess("lumped", realtime=False)
    try:
        assert lp.spec.can_drop_ball and lp.limits.reference_max > 0.5
        assert not lp.submit(Request(Action.ARM)).result(timeout=1).accepted  # not started
        lp.start()
        s = OperatorSettings("1d", 0.5, 0.5, 0.0)
        assert lp.submit(Request(Action.SETTINGS, s)).result(timeout=5).accepted
        assert lp.snapshot().settings == s  # the answer comes after the snapshot showing it
        assert lp.submit(Request(Action.ARM)).result(timeout=5).state is StationState.ARMED
        assert lp.snapshot().state is StationState.ARMED
        refused = lp.submit(Request(Action.RESET)).result(timeout=5)
        assert not refused.accepted and "armed" in refused.reason
        assert lp.submit(Request(Action.DROP)).result(timeout=5).state is StationState.BOUNCING
        deadline = time.monotonic() + 20
        while lp.snapshot().bounces < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        snap = lp.snapshot()
        assert snap.bounces >= 2 and snap.settings == s
        kinds = {e["kind"] for e in lp.events_since(0)[0]}
        assert {"state", "impactstart", "impact", "settings"} <= kinds
        t, f, _ = lp.force_trace.since(0)
        assert len(t) > 500 and f.max() > 5.0  # impacts seen through the plant's sensing
        assert lp.period_stats().count > 0
        assert lp.submit(Request(Action.ESTOP)).result(timeout=5).state is StationState.ESTOP
        assert wait_for_state(lp, StationState.ESTOP, 2.0)
    finally:
        lp.close()
    assert not lp.running
    assert not lp.alive
    out = lp.submit(Request(Action.RESET)).result(timeout=1)
    assert not out.accepted and "not running" in out.reason


def test_a_plant_that_cannot_be_built_is_a_clear_error() -> None:
    with pytest.raises(RuntimeError, match="unknown plant"):
        LoopProcess("no-such-plant", realtime=False)


def test_a_loop_process_that_dies_shows_as_a_fault() -> None:
    lp = LoopProcess("lumped", realtime=False)
    try:
        lp.start()
        assert lp.submit(Request(Action.ARM)).result(timeout=5).accepted
        lp._proc.kill()  # the loop process crashes
        assert wait_for_state(lp, StationState.FAULT, 10.0)
        snap = lp.snapshot()
        assert snap.faults[-1].code == "loop.ended" and snap.allowed == ()
        out = lp.submit(Request(Action.STOP)).result(timeout=1)
        assert not out.accepted and "not running" in out.reason
    finally:
        lp.close()
