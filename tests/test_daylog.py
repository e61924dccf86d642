"""The day log: runs, bounces, faults, logins and uptime in a real SQLite file, fed from a
real runtime's event records, read over the API; it survives a restart, a power cut and a
corrupt file."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
from datetime import datetime
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.recording.daylog import DayLog
from app.station.daylog_feed import DayLogFeed
from app.station.runtime import StationRuntime
from app.station.settings import StationSettings
from app.station.state import Action, OperatorSettings, Request
from tests.conftest import ScriptedLoop, lumped_like_spec

PIN = "640218"


class Clock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def noon() -> float:
    return datetime.now().replace(hour=12, minute=0, second=0, microsecond=0).timestamp()


def test_runs_bounces_and_endings_make_the_day_s_summary(tmp_path: Path) -> None:
    clock = Clock(noon())
    log = DayLog(tmp_path / "day.sqlite", clock=clock)
    for bounces, how in ((5, "stopped"), (12, "lost"), (3, "estop")):
        log.run_started({"mode": "1d", "drop_height": 0.5, "reference_height": 0.6})
        for _ in range(bounces):
            log.bounce()
        clock.t += 60.0
        log.run_ended(how)
    log.fault("limit.stroke", "setpoint limited", "warning")
    log.action("login", "10.0.0.5")
    clock.t += 30.0
    log.alive()
    day = log.day()
    assert day["runs"] == 3 and day["bounces"] == 20 and day["longest_streak"] == 12
    assert day["ended"] == {"stopped": 1, "lost": 1, "fault": 0, "estop": 1, "idle": 0}
    assert day["faults"] == {"limit.stroke": 1} and day["logins"] == 1
    assert day["uptime_s"] == pytest.approx(210.0)
    log.bounce()  # no run running: nothing counted
    assert log.day()["bounces"] == 20
    with pytest.raises(ValueError, match="a run ends in one of"):
        log.run_ended("exploded")
    csv = log.runs_csv().splitlines()
    assert csv[0].startswith("id,start,end,mode") and len(csv) == 4
    assert ",lost," in csv[2]
    log.close()


def test_the_log_survives_a_restart_and_moves_a_corrupt_file_aside(tmp_path: Path) -> None:
    path = tmp_path / "day.sqlite"
    log = DayLog(path, clock=Clock(noon()))
    log.run_started({"mode": "2d"})
    log.run_ended("stopped")
    log.close()
    again = DayLog(path, clock=Clock(noon() + 100))
    assert [r.mode for r in again.runs()] == ["2d"]
    assert again._db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    again.close()
    for side in tmp_path.glob("day.sqlite-*"):
        side.unlink()
    path.write_bytes(b"this is not a database" * 100)
    fresh = DayLog(path, clock=Clock(noon() + 200))
    assert fresh.moved_aside is not None and fresh.moved_aside.exists()
    assert fresh.runs() == [] and fresh.day()["runs"] == 0
    fresh.close()


WRITER = """
import os, signal, sys
from app.recording.daylog import DayLog
log = DayLog(sys.argv[1])
for i in range(40):
    log.fault(f"f{i}")
print("written", flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_every_event_written_before_a_kill_is_there_after_it(tmp_path: Path) -> None:
    path = tmp_path / "day.sqlite"
    proc = subprocess.run(
        [sys.executable, "-c", WRITER, str(path)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == -signal.SIGKILL and "written" in proc.stdout
    db = sqlite3.connect(path)
    assert db.execute("SELECT count(*) FROM faults").fetchone()[0] == 40
    db.close()
    assert os.path.exists(path)


def test_a_real_runtime_s_run_lands_in_the_log(tmp_path: Path) -> None:
    loop = ScriptedLoop(lumped_like_spec())
    rt = StationRuntime(loop, loop.spec, realtime=False)
    feed = DayLogFeed(DayLog(tmp_path / "day.sqlite"), rt)
    settings = OperatorSettings(mode="1d", drop_height=0.5, reference_height=0.6)
    for action, s in ((Action.SETTINGS, settings), (Action.ARM, None), (Action.DROP, None)):
        rt.submit(Request(action, s))
        rt.tick_once()
    for _ in range(2500):
        rt.tick_once()
    rt.submit(Request(Action.STOP))
    rt.tick_once()
    feed.poll()
    (run,) = feed.log.runs()
    assert run.ended == "stopped" and run.bounces == rt.snapshot().bounces >= 3
    assert (run.mode, run.drop_height, run.reference_height) == ("1d", 0.5, 0.6)
    assert not run.attract


def test_the_api_gives_the_day_the_runs_and_a_csv_and_logs_logins(tmp_path: Path) -> None:
    loop = ScriptedLoop(lumped_like_spec())
    settings = StationSettings.without_env_file(
        operator_pin=PIN, attract=False, realtime=False, data_dir=tmp_path
    )
    rt = StationRuntime(loop, loop.spec, realtime=False)
    with TestClient(create_app(settings, rt, pin=PIN)) as c:
        assert c.post("/api/login", json={"pin": PIN}).status_code == 200
        day = c.get("/api/day").json()
        assert day["logins"] == 1 and day["runs"] == 0
        assert c.get("/api/runs", params={"since": "2026-01-01T09:00"}).json() == []
        bad = c.get("/api/runs", params={"since": "yesterday"})
        assert bad.status_code == 422 and "ISO 8601" in bad.text
        got = c.get("/api/runs.csv")
        assert got.headers["content-type"].startswith("text/csv")
        assert got.text.startswith("id,start,end")
    assert (tmp_path / "day.sqlite").exists()


def test_without_a_data_folder_the_day_log_says_so() -> None:
    loop = ScriptedLoop(lumped_like_spec())
    settings = StationSettings.without_env_file(operator_pin=PIN, attract=False, realtime=False)
    rt = StationRuntime(loop, loop.spec, realtime=False)
    with TestClient(create_app(settings, rt, pin=PIN)) as c:
        got = c.get("/api/day")
        assert got.status_code == 404 and "TFLEX_DATA_DIR" in got.json()["detail"]


def test_tflex_report_draws_a_scripted_day_without_writing_to_it(tmp_path: Path) -> None:
    from app.cli import main

    clock = Clock(noon() - 3 * 3600)
    log = DayLog(tmp_path / "day.sqlite", clock=clock)
    for _hour in range(3):
        for bounces, how in ((40, "stopped"), (7, "lost")):
            log.run_started({"mode": "1d"})
            for _ in range(bounces):
                log.bounce()
            clock.t += 600
            log.run_ended(how)
        log.fault("bridge.watchdog", "no sample", "error")
        clock.t += 2400
    log.close()
    before = (tmp_path / "day.sqlite").read_bytes()
    png = tmp_path / "day.png"
    assert main(["report", str(tmp_path / "day.sqlite"), "--plot", str(png)]) == 0
    assert png.stat().st_size > 10_000
    from app.headless.day_report import read_day, summary

    got = summary(read_day(tmp_path / "day.sqlite"))
    assert got["runs"] == 6 and got["bounces"] == 141 and got["longest_streak"] == 40
    assert got["ended"] == {"stopped": 3, "lost": 3} and got["faults"] == {"bridge.watchdog": 3}
    assert sum(got["bounces_per_hour"].values()) == 141
    assert (tmp_path / "day.sqlite").read_bytes() == before  # read only
    assert main(["report", str(tmp_path / "nope.sqlite")]) == 2
