"""The operator's black-box files: listed, and one opened in a replay station of its own
(a real subprocess on its own ports) whose replay can be paused and stepped; its controls
are off."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.headless.run import run_scenario
from app.headless.scenarios import load_scenario
from app.recording.recorder import Recorder
from app.station.runtime import StationRuntime
from app.station.settings import StationSettings
from tests.conftest import ScriptedLoop, lumped_like_spec

PIN = "640218"
BOX = "blackbox-20261225-101500-lost.mcap"


def client(record_dir: Path | None) -> TestClient:
    loop = ScriptedLoop(lumped_like_spec())
    settings = StationSettings.without_env_file(
        operator_pin=PIN, attract=False, realtime=False, record_dir=record_dir
    )
    rt = StationRuntime(loop, loop.spec, realtime=False)
    return TestClient(create_app(settings, rt, pin=PIN))


def login(c: TestClient) -> dict[str, str]:
    got = c.post("/api/login", json={"pin": PIN})
    assert got.status_code == 200
    c.cookies.clear()  # the bearer token, not the cookie (which needs the page's Origin)
    return {"Authorization": f"Bearer {got.json()['token']}"}


def test_the_black_boxes_are_listed_newest_first(tmp_path: Path) -> None:
    for name in (BOX, "blackbox-20261225-120000-limit.stroke.mcap", "ring-20261225-1.mcap"):
        (tmp_path / name).write_bytes(b"x" * 10)
    with client(tmp_path) as c:
        got = c.get("/api/recordings").json()
    assert [g["name"] for g in got] == ["blackbox-20261225-120000-limit.stroke.mcap", BOX]
    assert got[1] == {"name": BOX, "reason": "lost", "time": "2026-12-25T10:15:00", "bytes": 10}
    with client(None) as c:
        off = c.get("/api/recordings")
        assert off.status_code == 404 and "TFLEX_RECORD_DIR" in off.json()["detail"]


def test_a_replay_is_for_the_operator_and_only_of_a_black_box(tmp_path: Path) -> None:
    with client(tmp_path) as c:
        assert c.post("/api/replays", json={"name": BOX}).status_code == 401
        h = login(c)
        assert (
            c.post("/api/replays", json={"name": "../../etc/passwd"}, headers=h).status_code == 422
        )
        missing = c.post("/api/replays", json={"name": BOX}, headers=h)
        assert missing.status_code == 404 and BOX in missing.json()["detail"]


def test_a_black_box_opens_in_a_replay_that_pauses_and_steps(tmp_path: Path) -> None:
    scenario = load_scenario("thesis-1d", {"duration": 3.0})
    meta = {"kind": "blackbox", "reason": "lost", "plant": scenario.plant}
    with Recorder(tmp_path / BOX, metadata=meta) as rec:
        run_scenario(scenario, on_tick=rec.tick)
    with client(tmp_path) as c:
        opened = c.post("/api/replays", json={"name": BOX}, headers=login(c))
        assert opened.status_code == 200, opened.text
        base = opened.json()["kiosk"].removesuffix("/kiosk").replace("testserver", "127.0.0.1")
        with httpx.Client(base_url=base, timeout=20.0) as replay:
            status = replay.get("/api/replay").json()
            assert status["file"] == BOX and status["speed"] == 1.0
            assert status["paused"] and status["t"] == 0.0  # held at its start until resumed
            stepped = replay.post("/api/replay/step").json()
            assert stepped["paused"] and stepped["t"] == pytest.approx(0.001, abs=1e-9)
            assert replay.get("/api/status").json()["state"] == "bouncing"
            resumed = replay.post("/api/replay/pause", json={"paused": False}).json()
            assert not resumed["paused"]
            assert replay.post("/api/replay/step").status_code == 409  # not paused
            paused = replay.post("/api/replay/pause", json={"paused": True}).json()
            stepped = replay.post("/api/replay/step").json()
            assert stepped["paused"] and stepped["t"] == pytest.approx(
                paused["t"] + 0.001, abs=0.01
            )
        assert c.app.state.replay_process.proc.poll() is None  # type: ignore[attr-defined]
    assert c.app.state.replay_process.proc is None  # type: ignore[attr-defined]  # closed with the station
