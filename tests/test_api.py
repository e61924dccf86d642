"""The station API through TestClient: auth, validation, state transitions, WebSocket."""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.plant import Fault
from app.station.runtime import StationRuntime
from app.station.settings import StationSettings
from tests.conftest import ScriptedLoop, lumped_like_spec
from tests.support.api import PIN, auth, make_client


@pytest.fixture
def loop() -> ScriptedLoop:
    return ScriptedLoop(lumped_like_spec())


@pytest.fixture
def client(loop: ScriptedLoop) -> Iterator[TestClient]:
    with make_client(loop) as c:
        yield c


def wait_for(client: TestClient, pred, timeout: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        st = client.get("/api/status").json()
        if pred(st) or time.monotonic() > deadline:
            return st
        time.sleep(0.02)


def test_status_has_the_fields_the_pages_need(client: TestClient) -> None:
    st = client.get("/api/status").json()
    for key in (
        "state", "mode", "drop_height", "reference_height", "bounces",
        "last_apexes", "plant", "faults", "allowed",
    ):  # fmt: skip
        assert key in st
    assert st["state"] == "idle" and st["plant"] == "scripted"
    assert st["allowed"] == ["arm", "estop", "settings"]
    info = client.get("/api/info").json()
    assert info["viser_port"] == 8765 and info["drop_heights"] == [0.25, 0.5, 0.75, 1.0]
    assert info["loop"]["count"] > 0


def test_wrong_pin_is_401_and_repeated_wrong_pins_are_429(client: TestClient) -> None:
    for _ in range(5):
        assert client.post("/api/login", json={"pin": "000000"}).status_code == 401
    r = client.post("/api/login", json={"pin": PIN})  # locked even with the right PIN
    assert r.status_code == 429 and "try again" in r.json()["detail"]
    assert int(r.headers["retry-after"]) > 0


def test_every_write_needs_a_session(client: TestClient) -> None:
    writes = [("post", f"/api/{a}") for a in ("arm", "drop", "stop", "estop", "reset")]
    writes.append(("put", "/api/settings"))
    for method, path in writes:
        body = {"reference_height": 0.6} if method == "put" else None
        r = client.request(method, path, json=body)
        assert r.status_code == 401, path
        r = client.request(method, path, headers={"Authorization": "Bearer nope"}, json=body)
        assert r.status_code == 401, path
    assert client.get("/api/status").json()["state"] == "idle"


def test_session_cookie_also_works(client: TestClient) -> None:
    client.post("/api/login", json={"pin": PIN})  # sets the cookie on the client
    page = {"origin": "http://testserver"}  # as the operator page's browser sends it
    assert client.post("/api/arm", headers=page).status_code == 200
    client.post("/api/logout", headers=page)
    assert client.post("/api/stop", headers=page).status_code == 401


def test_settings_out_of_range_is_422_naming_the_range_and_changes_nothing(
    client: TestClient,
) -> None:
    h = auth(client)
    before = client.get("/api/settings").json()
    r = client.put("/api/settings", headers=h, json={"drop_height": 2.0, "reference_height": 0.7})
    assert r.status_code == 422
    msgs = [d["msg"] for d in r.json()["detail"]]
    assert msgs == ["drop_height 2.0 m is outside the allowed range [0.25, 1.0] m"]
    r = client.put("/api/settings", headers=h, json={"reference_height": 0.01})
    assert r.status_code == 422 and "[0.15, 1.2]" in r.json()["detail"][0]["msg"]
    r = client.put("/api/settings", headers=h, json={"mode": "2d"})
    assert r.status_code == 422 and "allowed: 1d" in r.json()["detail"][0]["msg"]
    r = client.put("/api/settings", headers=h, json={"mode": "3d"})  # not even a mode
    assert r.status_code == 422
    r = client.put("/api/settings", headers=h, json={"drop_height": "high"})
    assert r.status_code == 422
    assert client.get("/api/settings").json() == before


def test_settings_apply_and_mode_is_refused_while_bouncing(
    client: TestClient, loop: ScriptedLoop
) -> None:
    h = auth(client)
    r = client.put("/api/settings", headers=h, json={"drop_height": 0.25, "reference_height": 0.4})
    assert r.status_code == 200
    assert r.json() == {"mode": "1d", "drop_height": 0.25, "reference_height": 0.4, "x_target": 0}
    assert loop.ref == 0.4
    client.post("/api/arm", headers=h)
    r = client.put("/api/settings", headers=h, json={"drop_height": 0.5})
    assert r.status_code == 409 and "idle" in r.json()["detail"]
    assert client.put("/api/settings", headers=h, json={"reference_height": 0.6}).status_code == 200


def test_every_state_transition_and_409s(client: TestClient, loop: ScriptedLoop) -> None:
    h = auth(client)

    def post(action: str, expect: int) -> dict:
        r = client.post(f"/api/{action}", headers=h)
        assert r.status_code == expect, (action, r.text)
        return r.json()

    post("drop", 409)
    post("reset", 409)
    assert post("arm", 200)["state"] == "armed"
    post("arm", 409)
    assert post("stop", 200)["state"] == "stopped"
    post("drop", 409)
    assert post("reset", 200)["state"] == "idle"
    post("arm", 200)
    assert post("drop", 200)["state"] == "bouncing"
    st = wait_for(client, lambda s: s["bounces"] >= 2)
    assert st["bounces"] >= 2 and st["allowed"] == ["estop", "settings", "stop"]
    assert "armed" not in client.post("/api/arm", headers=h).json()["detail"]
    loop.lose_after = loop.bounces + 1
    st = wait_for(client, lambda s: s["state"] == "lost")
    assert st["state"] == "lost"
    post("reset", 200)
    assert post("estop", 200)["state"] == "estop"
    post("arm", 409)
    assert post("estop", 200)["state"] == "estop"  # always accepted
    assert post("reset", 200)["state"] == "idle"
    loop.fault = Fault("watchdog", "no sample for 20 ms", "error")
    st = wait_for(client, lambda s: s["state"] == "fault")
    assert st["state"] == "fault" and st["faults"][0]["code"] == "watchdog"
    loop.fault = None
    post("reset", 200)
    st = wait_for(client, lambda s: s["state"] == "idle")
    # gone; a loaded test machine may add a loop.late warning, which changes no state
    assert [f for f in st["faults"] if f["severity"] != "warning"] == []


def test_websocket_streams_state_force_and_events(client: TestClient) -> None:
    h = auth(client)
    client.post("/api/arm", headers=h)
    client.post("/api/drop", headers=h)
    kinds: set[str] = set()
    forces: list[float] = []
    seqs: list[int] = []
    event_ids: list[tuple[str, float]] = []
    with client.websocket_connect("/api/telemetry") as ws:
        for _ in range(60):
            msg = ws.receive_json()
            assert msg["type"] == "telemetry"
            seqs.append(msg["seq"])
            event_ids += [(e["kind"], e["wall_time"]) for e in msg["events"]]
            kinds |= {e["kind"] for e in msg["events"]}
            forces += msg["force"]["f"]
            if "impact" in kinds and "apex" in kinds:
                break
    assert {"state", "impact", "apex"} <= kinds
    assert msg["state"] == "bouncing" and msg["bounces"] >= 1
    assert max(forces) > 1.0  # the impact shows in the force trace
    assert msg["ball"] is not None and len(msg["platform_pose"]) == 6
    # states in order, and no event sent twice (the rate, >= 20 Hz, is measured by
    # python -m benchmarks.station_loop, not asserted here)
    assert all(b >= a for a, b in itertools.pairwise(seqs)) and seqs[-1] > seqs[0]
    assert len(event_ids) == len(set(event_ids))


def test_pages_and_docs_are_served(client: TestClient) -> None:
    for path, needle in (
        ("/kiosk", "kiosk"),
        ("/operator", "operator"),
        ("/docs", "swagger"),
        ("/viser/", "<html"),
    ):
        r = client.get(path)
        assert r.status_code == 200 and needle in r.text.lower(), path
    assert client.get("/", follow_redirects=False).status_code in (302, 307)
    paths = client.get("/openapi.json").json()["paths"]
    assert {"/api/status", "/api/login", "/api/settings", "/api/arm"} <= set(paths)


def test_no_default_pin_exists() -> None:
    s = StationSettings.without_env_file(operator_pin=None)
    pin_a, made_a = s.resolved_pin()
    assert made_a and len(pin_a) == 6 and pin_a.isdigit()
    assert len({s.resolved_pin()[0] for _ in range(3)}) > 1  # random, not a default
    assert StationSettings.without_env_file(operator_pin="880011").resolved_pin() == (
        "880011",
        False,
    )
    with pytest.raises(ValueError, match="PIN"):
        create_app(s, StationRuntime(ScriptedLoop(lumped_like_spec()), lumped_like_spec()), pin="")


def test_accepted_ranges_and_info_come_from_the_one_table(loop: ScriptedLoop) -> None:
    """The API's accepted ranges and GET /api/info read the runtime's OperatorLimits: a
    narrower table narrows both, with no bound restated elsewhere."""
    from app.station.limits import OperatorLimits

    narrow = dataclasses.replace(
        OperatorLimits.from_spec(loop.spec),
        drop_heights=(0.5, 0.75),
        drop_min=0.5,
        drop_max=0.75,
        reference_min=0.3,
        reference_max=0.9,
    )
    with make_client(loop) as client:
        client.app.state.station.runtime.limits = narrow  # type: ignore[attr-defined]
        info = client.get("/api/info").json()
        table = {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(narrow).items()
        }
        assert {k: info[k] for k in table} == table
        h = auth(client)

        def put(body: dict[str, object]) -> Any:
            return client.put("/api/settings", headers=h, json=body)

        assert put({"reference_height": info["reference_max"]}).status_code == 200
        assert put({"drop_height": info["drop_max"]}).status_code == 200
        r = put({"reference_height": 1.0})  # inside the plant's own range, outside the table
        assert r.status_code == 422
        assert r.json()["detail"][0]["msg"].endswith("allowed range [0.3, 0.9] m")
        r = put({"drop_height": 0.25})
        assert r.status_code == 422 and "[0.5, 0.75]" in r.json()["detail"][0]["msg"]
        r = put({"mode": "2d"})
        assert r.status_code == 422 and "allowed: 1d" in r.json()["detail"][0]["msg"]
