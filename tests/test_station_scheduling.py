"""The server process's scheduling (settings.server_priority, serve.apply_process_nice),
checked in child processes so that this one keeps its own."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pydantic import ValidationError

from app.station.settings import StationSettings

_CHILD = """
import json, os, sys
from app.serve import apply_process_nice
from app.station.settings import StationSettings
s = StationSettings.without_env_file(**json.loads(sys.argv[1]))
said = apply_process_nice(s)
print(json.dumps([said, os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
                  os.nice(0)]))
"""


def _apply(**values: object) -> tuple[str, int, int, int]:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps(values)],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    said, policy, priority, nice = json.loads(out.stdout)
    return str(said), int(policy), int(priority), int(nice)


def test_server_threads_get_fifo_below_the_loop_or_say_why_not() -> None:
    import os

    said, policy, priority, _ = _apply(realtime=True, server_priority=10)
    if said.startswith("SCHED_FIFO"):
        assert (policy, priority) == (os.SCHED_FIFO, 10)
    else:  # not permitted on this machine: niceness instead, and it says which
        assert policy == os.SCHED_OTHER and said.startswith("niceness")


def test_without_realtime_the_server_keeps_normal_scheduling() -> None:
    import os

    said, policy, _, nice = _apply(realtime=False, server_priority=10, process_nice=19)
    assert policy == os.SCHED_OTHER
    assert said == "niceness 19" and nice == 19  # raising it needs no permission


def test_server_priority_must_be_below_the_loops() -> None:
    with pytest.raises(ValidationError, match="server_priority 50 must be below"):
        StationSettings.without_env_file(server_priority=50, realtime_priority=50)
