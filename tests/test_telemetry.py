"""Telemetry gives each client the latest frame only: one frame built for all clients,
frames a client was not ready for merged into its next message (no sample lost, none
twice), acknowledging clients never sent more than one unacknowledged message, the
kiosk and operators first, and other clients limited."""

from __future__ import annotations

import itertools
import json
from typing import Any

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app.api.telemetry import Client, TelemetryHub
from app.station.runtime import StationRuntime
from tests.conftest import ScriptedLoop, lumped_like_spec
from tests.support.served import PIN, served


def hub_on_a_bouncing_ball() -> tuple[TelemetryHub, StationRuntime, ScriptedLoop]:
    loop = ScriptedLoop(lumped_like_spec())
    rt = StationRuntime(loop, loop.spec, realtime=False)
    loop.z, loop.v = 0.3, 0.0  # a ball in flight: force samples and events every tick
    return TelemetryHub(rt, "boot", 50.0, max_others=2), rt, loop


def ticks(rt: StationRuntime, n: int) -> None:
    for _ in range(n):
        rt.tick_once()


def test_a_client_in_step_gets_the_shared_text_and_one_behind_gets_the_frames_merged() -> None:
    hub, rt, _ = hub_on_a_bouncing_ball()
    prompt, behind = Client(None, False), Client(None, False)  # type: ignore[arg-type]
    ticks(rt, 20)
    hub.build()
    first = json.loads(hub.text_for(prompt) or "")
    prompt.last_n = behind.last_n = hub.frames[-1].n
    seen = list(first["force"]["t"])
    for _ in range(5):
        ticks(rt, 20)
        frame = hub.build()
        assert hub.text_for(prompt) is frame.text  # built once, shared
        prompt.last_n = frame.n
        seen += json.loads(frame.text)["force"]["t"]
    merged = json.loads(hub.text_for(behind) or "")  # five frames in one message
    assert merged["n"] == hub.frames[-1].n and merged["seq"] == json.loads(frame.text)["seq"]
    assert first["force"]["t"] + merged["force"]["t"] == seen  # nothing lost, none twice
    steps = [round(b - a, 6) for a, b in itertools.pairwise(seen)]
    assert set(steps) == {0.001}  # every 1 ms sample, in order


def test_a_new_client_s_first_message_carries_recent_history() -> None:
    hub, rt, _loop = hub_on_a_bouncing_ball()
    ticks(rt, 600)  # a bounce or two: impacts and apexes
    hub.build()
    first = json.loads(hub.text_for(Client(None, False)) or "")  # type: ignore[arg-type]
    assert len(first["force"]["t"]) == 600
    assert {e["kind"] for e in first["events"]} >= {"impact"}
    assert first["apexes"] == [list(a) for a in rt.apex_history()]


def test_the_kiosk_and_operators_come_first_and_others_are_limited() -> None:
    import asyncio

    async def admit() -> list[bool]:
        hub, _, _ = hub_on_a_bouncing_ball()
        clients = [Client(None, p) for p in (False, True, False, False, True)]  # type: ignore[arg-type]
        got = [hub.admit(c) for c in clients]
        assert [c.priority for c in hub.clients] == [True, True, False, False]
        hub.clients.clear()
        return got

    assert asyncio.run(admit()) == [True, True, True, False, True]


def test_an_acknowledging_client_is_sent_nothing_more_until_it_acknowledges() -> None:
    with served() as st, connect(f"ws://{st.host}:{st.port}/api/telemetry?ack=1") as ws:
        m0 = json.loads(ws.recv(timeout=10))
        with pytest.raises(TimeoutError):
            ws.recv(timeout=0.5)  # 25 frames built meanwhile: none sent, none queued
        ws.send(str(m0["n"]))
        m1 = json.loads(ws.recv(timeout=10))
        assert m1["n"] >= m0["n"] + 10  # the newest frame, not the next one
        ws.send(str(m1["n"]))
        m2 = json.loads(ws.recv(timeout=10))
        assert m2["n"] > m1["n"]
        t = m0["force"]["t"] + m1["force"]["t"] + m2["force"]["t"]
        assert t == sorted(set(t))  # the skipped frames' samples arrived, once each


def test_other_clients_are_limited_the_kiosk_and_a_logged_in_operator_never() -> None:
    with served(telemetry_max_clients=2, priority_clients="127.0.0.9") as st:
        url = f"ws://{st.host}:{st.port}/api/telemetry"
        a, b = connect(url), connect(url)
        try:
            for ws in (a, b):
                assert json.loads(ws.recv(timeout=10))["type"] == "telemetry"
            with pytest.raises(InvalidStatus):
                connect(url, open_timeout=10)
            cookie = _login_cookie(st.url)
            with connect(url, additional_headers={"cookie": cookie}) as op:
                assert json.loads(op.recv(timeout=10))["type"] == "telemetry"
        finally:
            a.close()
            b.close()


def _login_cookie(url: str) -> str:
    import urllib.request

    req = urllib.request.Request(
        f"{url}/api/login",
        data=json.dumps({"pin": PIN}).encode(),
        headers={"content-type": "application/json"},
    )
    with urllib.request.urlopen(req, timeout=10) as r:
        header: Any = r.headers["set-cookie"]
    return str(header).split(";", 1)[0]
