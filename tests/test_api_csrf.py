"""Cross-site requests are refused, and every page carries its security headers."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from tests.conftest import ScriptedLoop, lumped_like_spec
from tests.support.api import PIN, make_client

OWN = "http://testserver"


@pytest.fixture
def client() -> Iterator[TestClient]:
    with make_client(ScriptedLoop(lumped_like_spec())) as c:
        yield c


def bearer(client: TestClient) -> dict[str, str]:
    token = client.post("/api/login", json={"pin": PIN}).json()["token"]
    client.cookies.clear()  # a tool with its token only
    return {"Authorization": f"Bearer {token}"}


@pytest.mark.parametrize(
    "origin",
    [
        "http://evil.example",
        "null",
        "http://testserver:8001",
        "https://testserver",
        "http://testserver.evil.example",
        "http://user@testserver",
        "garbage",
    ],
)
def test_a_foreign_origin_changes_nothing(client: TestClient, origin: str) -> None:
    h = bearer(client)
    r = client.post("/api/arm", headers=h | {"origin": origin})
    assert r.status_code == 403 and "cross-site" in r.json()["detail"]
    r = client.put("/api/settings", headers=h | {"origin": origin}, json={"drop_height": 0.25})
    assert r.status_code == 403
    assert client.get("/api/status").json()["state"] == "idle"
    assert client.get("/api/settings").json()["drop_height"] != 0.25


def test_the_station_s_own_origin_passes(client: TestClient) -> None:
    h = bearer(client)
    assert client.post("/api/arm", headers=h | {"origin": OWN}).status_code == 200
    assert client.post("/api/stop", headers=h | {"origin": OWN + ":80"}).status_code == 200
    assert client.post("/api/reset", headers=h | {"referer": OWN + "/operator"}).status_code == 200


def test_a_foreign_referer_without_origin_is_refused(client: TestClient) -> None:
    h = bearer(client)
    r = client.post("/api/arm", headers=h | {"referer": "http://evil.example/page"})
    assert r.status_code == 403
    assert client.get("/api/status").json()["state"] == "idle"


def test_the_cookie_alone_needs_an_origin_a_token_does_not(client: TestClient) -> None:
    client.post("/api/login", json={"pin": PIN})  # no Origin, no cookie yet: a tool
    r = client.post("/api/arm")  # the cookie only, as a forged form would send it
    assert r.status_code == 403 and client.get("/api/status").json()["state"] == "idle"
    assert client.post("/api/arm", headers={"origin": OWN}).status_code == 200
    client.cookies.clear()
    h = bearer(client)
    assert client.post("/api/stop", headers=h).status_code == 200  # bearer, no Origin


def test_reads_are_not_checked(client: TestClient) -> None:
    assert client.get("/api/status", headers={"origin": "http://evil.example"}).status_code == 200


def test_a_telemetry_handshake_from_another_site_is_closed(client: TestClient) -> None:
    with (
        pytest.raises(WebSocketDisconnect) as exc,
        client.websocket_connect("/api/telemetry", headers={"origin": "http://evil.example"}),
    ):
        pass
    assert exc.value.code == 1008
    with client.websocket_connect("/api/telemetry", headers={"origin": OWN}) as ws:
        assert ws.receive_json()["type"] == "telemetry"


@pytest.mark.parametrize("path", ["/kiosk", "/operator", "/viser/", "/docs", "/api/status"])
def test_pages_carry_the_security_headers(client: TestClient, path: str) -> None:
    r = client.get(path)
    assert r.status_code == 200
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["x-frame-options"] == "SAMEORIGIN"
    csp = r.headers["content-security-policy"]
    assert "frame-ancestors 'self'" in csp and "object-src 'none'" in csp
    if path in ("/kiosk", "/operator"):
        assert "connect-src 'self' ws://testserver wss://testserver;" in csp
    if path == "/operator":  # the PIN's page: no inline, evaluated or foreign scripts
        assert "script-src 'self';" in csp


def test_the_scene_page_may_reach_viser_s_port_only(client: TestClient) -> None:
    csp = client.get("/viser/").headers["content-security-policy"]
    assert "ws://testserver:8765" in csp  # make_client's viser_port
    assert "https:" not in csp and "*" not in csp


def test_a_hostile_host_header_does_not_reach_the_policy(client: TestClient) -> None:
    r = client.get("/operator", headers={"host": "x; script-src *"})
    csp = r.headers["content-security-policy"]
    assert "script-src *" not in csp and "script-src 'self';" in csp
