"""A station on the scripted loop served by uvicorn in a thread, on loopback."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from app.serve import BackgroundServer, assemble_station
from app.station.settings import StationSettings
from tests.conftest import ScriptedLoop, lumped_like_spec

PIN = "472913"


@contextmanager
def served(**overrides: Any) -> Iterator[BackgroundServer]:
    loop = ScriptedLoop(lumped_like_spec())
    values: dict[str, Any] = {
        "plant": "lumped",
        "operator_pin": PIN,
        "attract": False,
        "realtime": False,
        "viser_host": "127.0.0.1",
        "viser_port": 0,
    }
    settings = StationSettings.without_env_file(**(values | overrides))
    server = BackgroundServer(assemble_station(settings, loop, loop.spec)).start()
    try:
        yield server
    finally:
        server.stop()
