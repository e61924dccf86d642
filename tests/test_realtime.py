"""The operating system's real-time calls (app.realtime), each in a child process so
that this one keeps its own scheduling and niceness."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from app.realtime import hold_cpu_wake_latency, request_fifo

_CHILD = """
import json, os, sys
from app import realtime
name, args, kwargs = json.loads(sys.argv[1])
said = getattr(realtime, name)(*args, **kwargs)
print(json.dumps([said, os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
                  os.nice(0)]))
"""


def _call(name: str, *args: object, **kwargs: object) -> tuple[Any, int, int, int]:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps([name, args, kwargs])],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    said, policy, priority, nice = json.loads(out.stdout)
    return said, int(policy), int(priority), int(nice)


def _permitted() -> bool:
    """Whether this machine grants SCHED_FIFO (root or CAP_SYS_NICE), asked of a child."""
    said, *_ = _call("request_fifo", 1)
    return bool(said[0])


def test_fifo_is_granted_at_the_priority_asked_or_it_says_why_not() -> None:
    said, policy, priority, _ = _call("request_fifo", 20)
    granted, how = said
    if granted:
        assert how == "SCHED_FIFO priority 20"
        assert (policy, priority) == (os.SCHED_FIFO, 20)
    else:
        assert how.startswith("normal (SCHED_FIFO not permitted: ")
        assert policy == os.SCHED_OTHER


def test_reset_on_fork_keeps_the_policy_from_the_processes_it_starts() -> None:
    said, policy, _, _ = _call("request_fifo", 20, reset_on_fork=True)
    if said[0]:
        assert policy == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
    else:
        assert policy == os.SCHED_OTHER


def test_no_priority_asks_nothing_of_the_os() -> None:
    assert request_fifo(None) == (False, "normal (no real-time priority asked)")
    assert request_fifo(0)[0] is False


def test_a_priority_out_of_range_is_refused_not_raised() -> None:
    said, policy, _, _ = _call("request_fifo", 150)
    assert said[0] is False and said[1].startswith("normal (SCHED_FIFO not permitted: ")
    assert policy == os.SCHED_OTHER


def test_niceness_is_raised_to_the_value_asked() -> None:
    said, _, _, nice = _call("set_niceness", 19)
    assert said == "niceness 19" and nice == 19


def test_the_server_process_gets_fifo_where_permitted_else_its_niceness() -> None:
    said, policy, priority, nice = _call("process_scheduling", 10, 7)
    if _permitted():
        assert said == "SCHED_FIFO priority 10" and (policy, priority) == (os.SCHED_FIFO, 10)
    else:
        assert said == "niceness 7" and nice == 7 and policy == os.SCHED_OTHER
    said, policy, _, nice = _call("process_scheduling", None, 19)
    assert (said, policy, nice) == ("niceness 19", os.SCHED_OTHER, 19)
    said, _, _, _ = _call("process_scheduling", None, 0)
    assert said == "niceness 0"


def test_the_cpu_wake_up_hold_writes_a_32_bit_microsecond_value(tmp_path: Path) -> None:
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    fd, how = hold_cpu_wake_latency(25, str(dev))
    assert fd is not None and how == "CPUs held in idle states waking within 25 us"
    os.close(fd)
    assert dev.read_bytes() == (25).to_bytes(4, "little")


def test_without_the_device_the_os_idle_states_stay_and_it_says_why(tmp_path: Path) -> None:
    fd, how = hold_cpu_wake_latency(0, str(tmp_path / "missing"))
    assert fd is None
    assert "as the OS sets them" in how and "missing" in how
