"""The target's status bits as the station reads them (app.bridge.status)."""

from __future__ import annotations

from app.bridge.protocol import MsgType, Status
from app.bridge.status import StatusWatch

ON = Status.ENABLED | Status.TRACKING


def _codes(w: StatusWatch, status: int) -> set[str]:
    return {f.code for f in w.faults(status)}


def test_nothing_is_expected_before_the_enable_is_acknowledged() -> None:
    w = StatusWatch()
    assert _codes(w, 0) == set()
    w.commanded(MsgType.ENABLE, 7)
    assert _codes(w, 0) == set()  # queued, not applied yet
    w.acknowledged(6)
    assert _codes(w, 0) == set()  # another command's ack
    w.acknowledged(7)
    assert _codes(w, 0) == {"bridge.disabled"}
    w.observe(Status.ENABLED)
    assert _codes(w, Status.ENABLED) == set()  # enabled, no setpoint yet: not tracking


def test_disabled_or_no_longer_tracking_are_errors() -> None:
    w = StatusWatch()
    w.commanded(MsgType.ENABLE, 1)
    w.acknowledged(1)
    w.observe(ON)
    assert _codes(w, ON) == set()
    assert [(f.code, f.severity) for f in w.faults(Status.ENABLED)] == [
        ("bridge.not_tracking", "error")
    ]
    assert [(f.code, f.severity) for f in w.faults(Status.RAMPING)] == [
        ("bridge.disabled", "error")
    ]
    # a timeout or an e-stop names its own reason, once
    assert _codes(w, Status.ENABLED | Status.SETPOINT_TIMEOUT) == {"bridge.setpoint_timeout"}
    assert _codes(w, Status.ESTOP) == {"bridge.estop"}


def test_the_station_taking_the_robot_back_is_no_fault() -> None:
    for kind in (MsgType.DISABLE, MsgType.ESTOP, MsgType.RESET):
        w = StatusWatch()
        w.commanded(MsgType.ENABLE, 1)
        w.acknowledged(1)
        w.observe(ON)
        w.commanded(kind, 2)
        w.acknowledged(2)
        assert _codes(w, Status.RAMPING) == set(), kind
    w = StatusWatch()
    w.commanded(MsgType.ENABLE, 1)
    w.acknowledged(1)
    w.observe(ON)
    w.forget()  # a restarted target
    assert _codes(w, 0) == set()
