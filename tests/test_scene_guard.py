"""The scene's websocket opens no door: no share tunnel on a visitor's request, and
malformed messages dropped, counted and logged once per client, never a traceback."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from typing import ClassVar

import msgspec
import pytest
import viser
import viser._viser
from websockets.sync.client import ClientConnection, connect

from app.scene import HexapodShape, StationScene
from app.scene.guard import REFUSED, SceneInputGuard
from app.station.runtime import StationRuntime
from benchmarks.scene_input import CAMERA, MALFORMED
from tests.conftest import ScriptedLoop, lumped_like_spec

enc = msgspec.msgpack.encode


class Tunnels:
    """Stands in for viser's share tunnel: records every one asked for."""

    made: ClassVar[list[tuple[object, ...]]] = []

    def __init__(self, *args: object, **kwargs: object) -> None:
        Tunnels.made.append(args)

    def get_status(self) -> str:
        return "failed"

    def get_url(self) -> None:
        return None

    def close(self) -> None:
        pass

    def on_connect(self, f: Callable[..., None]) -> Callable[..., None]:
        return f

    def on_disconnect(self, f: Callable[..., None]) -> Callable[..., None]:
        return f


@pytest.fixture
def scene(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[viser.ViserServer, SceneInputGuard]]:
    Tunnels.made = []
    monkeypatch.setattr(viser._viser, "ViserTunnel", Tunnels)
    loop = ScriptedLoop(lumped_like_spec())
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        sc = StationScene(server, StationRuntime(loop, loop.spec), HexapodShape())
        yield server, sc.input_guard
    finally:
        server.stop()


def client(server: viser.ViserServer) -> ClientConnection:
    return connect(
        f"ws://127.0.0.1:{server.get_port()}",
        subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
        max_size=None,
    )


def wait_for(pred: Callable[[], bool], seconds: float = 10.0) -> None:
    deadline = time.monotonic() + seconds
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.02)


def test_a_share_url_request_opens_no_tunnel(
    scene: tuple[viser.ViserServer, SceneInputGuard],
) -> None:
    server, guard = scene
    with client(server) as ws:
        ws.send(enc({"type": "ShareUrlRequest"}))
        ws.send(enc({"type": "ShareUrlDisconnect"}))
        wait_for(lambda: guard.counts()["refused"] == 2)
        ws.send(enc(CAMERA))  # the connection carries on
        ws.ping().wait(5)
    assert guard.counts()["refused"] == 2
    time.sleep(0.2)  # a tunnel request would be on viser's thread pool by now
    assert Tunnels.made == []
    assert server.request_share_url() is None and Tunnels.made == []
    assert not any(cls in server._websock_server._incoming_handlers for cls in REFUSED)


def test_malformed_messages_are_dropped_counted_and_logged_once_per_client(
    scene: tuple[viser.ViserServer, SceneInputGuard], caplog: pytest.LogCaptureFixture
) -> None:
    server, guard = scene
    caplog.set_level(logging.WARNING)
    with client(server) as a, client(server) as b:
        for _ in range(30):
            for m in MALFORMED:
                a.send(m)
        a.send("a text frame")
        for m in MALFORMED:
            b.send(m)
        n = 30 * len(MALFORMED) + 1 + len(MALFORMED)
        wait_for(lambda: guard.counts()["malformed"] == n)
        a.send(enc(CAMERA))
        a.ping().wait(5)  # both connections still open
        b.ping().wait(5)
    assert guard.counts() == {"malformed": n, "refused": 0, "clients_logged": 2}
    ours = [r for r in caplog.records if r.name == "tflex.scene"]
    assert len(ours) == 2 and all("malformed" in r.getMessage() for r in ours)
    assert not [r for r in caplog.records if r.exc_info or "Traceback" in r.getMessage()]


def test_the_station_reports_what_the_scene_dropped() -> None:
    from tests.support.served import served

    with served() as st:
        vport = st.station.viser_server.get_port()
        with connect(
            f"ws://127.0.0.1:{vport}",
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
        ) as ws:
            ws.send(b"\x00")
            ws.send(enc({"type": "ShareUrlRequest"}))
            guard = st.station.scene.input_guard
            wait_for(lambda: guard.counts()["refused"] == 1)
        import json
        import urllib.request

        with urllib.request.urlopen(f"{st.url}/api/info", timeout=10) as r:
            info = json.loads(r.read())
    assert info["scene_input"] == {"malformed": 1, "refused": 1, "clients_logged": 1}
