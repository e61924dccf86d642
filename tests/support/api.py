"""What the API tests share: the operator PIN, a TestClient on a scripted station, and a
login's bearer header."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.api import create_app
from app.station.runtime import StationRuntime
from app.station.settings import StationSettings
from tests.conftest import ScriptedLoop

PIN = "472913"


def make_client(loop: ScriptedLoop, **overrides: object) -> TestClient:
    settings = StationSettings.without_env_file(
        operator_pin=PIN, attract=False, realtime=False, **overrides
    )
    rt = StationRuntime(loop, loop.spec, realtime=False)
    return TestClient(create_app(settings, rt, pin=PIN, viser_port=8765))


def auth(client: TestClient) -> dict[str, str]:
    r = client.post("/api/login", json={"pin": PIN})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}
