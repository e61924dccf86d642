"""The loop in its own process, driven through :class:`LoopProcess` on the lumped plant."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable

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


def _wait(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def test_a_loop_process_killed_shows_as_a_fault_and_a_reset_starts_a_new_one() -> None:
    """Issue 16 section 4: ``kill -9`` of the loop process while armed. The server shows
    ``fault`` / ``loop.ended`` (in the telemetry the pages read, and as an event), reaps
    the child (no zombie), answers every action but reset as unavailable (503), and a
    reset starts the new loop process that its supervisor built: idle, with the
    operator's settings, and it bounces."""
    from app.api.telemetry import _state

    s = OperatorSettings("1d", 0.5, 0.75, 0.0)
    lp = LoopProcess("lumped", realtime=False, initial=s)
    try:
        lp.start()
        assert lp.submit(Request(Action.ARM)).result(timeout=5).accepted
        dead = lp.pid
        os.kill(dead, signal.SIGKILL)  # the loop process crashes
        assert wait_for_state(lp, StationState.FAULT, 10.0)
        snap = lp.snapshot()
        assert snap.faults[-1].code == "loop.ended" and snap.allowed == ("reset",)
        shown = _state(lp, "boot", 0)  # what the kiosk and the operator page get
        assert shown["state"] == "fault" and "loop.ended" in {f["code"] for f in shown["faults"]}
        assert "loop.ended" in {e.get("code") for e in lp.events_since(0)[0]}
        assert _wait(lambda: lp.exit_codes == [-signal.SIGKILL], 10.0)  # reaped:
        with pytest.raises(ChildProcessError):
            os.waitpid(dead, os.WNOHANG)  # no zombie left to wait for
        for action in (Action.STOP, Action.ESTOP, Action.ARM):
            out = lp.submit(Request(action)).result(timeout=1)
            assert not out.accepted and out.unavailable and "reset" in out.reason
        assert lp.running  # the API passes a reset on
        out = lp.submit(Request(Action.RESET)).result(timeout=120)
        assert out.accepted and out.state is StationState.IDLE, out
        assert lp.pid != dead and lp.alive and lp.restarts == 1
        assert lp.snapshot().settings == s and not lp.snapshot().faults
        seq = lp.event_seq
        assert lp.submit(Request(Action.ARM)).result(timeout=5).accepted
        assert lp.submit(Request(Action.DROP)).result(timeout=5).accepted
        assert _wait(lambda: lp.snapshot().bounces >= 1, 30.0)
        kinds = [e["kind"] for e in lp.events_since(seq)[0]]  # numbered on from the old
        assert "state" in kinds and "impact" in kinds
    finally:
        lp.close()
    assert not lp.alive and not lp.running
