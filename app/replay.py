"""``tflex replay``: a recording played back through the station's own runtime, viser
scene, kiosk and operator pages, with the controls off (:mod:`app.station.replay`)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import uvicorn
from fastapi import APIRouter, HTTPException
from pydantic import BaseModel

from app.plant import PlantSpec
from app.plants import canonical, make_plant
from app.recording.reader import metadata
from app.serve import Station, _with_scene_and_app, http_config
from app.station.replay import ReplayControls, ReplayLoop, start_playback
from app.station.runtime import StationRuntime
from app.station.settings import PlantName, StationSettings


def recorded_plant(path: str | Path) -> str:
    """The plant a recording was made on (its metadata), by the registry's name."""
    meta = metadata(path)
    name = meta.get("run", {}).get("plant")
    if not name:
        raise ValueError(f"{Path(path).name}: the recording does not say which plant it is of")
    return canonical(name)


def _station_plant(name: str) -> PlantName:
    return "hexapod" if name == "hexapod" else "bridge" if name == "bridge" else "lumped"


def build_replay_station(
    path: str | Path, settings: StationSettings, speed: float = 1.0, start: float | None = None
) -> tuple[Station, ReplayLoop]:
    """The station around a replay of ``path``; nothing started."""
    name = recorded_plant(path)
    spec = _spec_of(name)
    loop = ReplayLoop(path, spec, speed=speed, start=start)
    settings = settings.model_copy(update={"plant": _station_plant(name), "attract": False})
    runtime = StationRuntime(
        loop, spec, period_s=spec.tick, realtime=settings.realtime, attract=None
    )
    station = _with_scene_and_app(settings, ReplayControls(runtime))
    station.scene.show_estimate = True  # the truth ball and the estimated flight side by side
    station.app.include_router(replay_router(loop, Path(path).name))
    return station, loop


def _spec_of(name: str) -> PlantSpec:
    if name == "bridge":  # the robot is not here: its spec is the virtual target's
        name = "hexapod"
    plant = make_plant(name)
    try:
        return plant.spec
    finally:
        plant.close()


def replay(path: str, speed: float, start: float | None, paused: bool = False, **given: Any) -> int:
    """Serve the replay until interrupted; ``paused``: held at its first moment until the
    operator page resumes it (a replay opened from the page is watched from its start)."""
    overrides = {k: v for k, v in given.items() if v is not None}
    station, loop = build_replay_station(path, StationSettings(**overrides), speed, start)
    loop.paused = paused
    settings = station.settings
    print(f"T-Flex demo station: replay of {Path(path).name} at {speed:g}x")
    print(f"  kiosk     http://{settings.host}:{settings.port}/kiosk")
    print(f"  operator  http://{settings.host}:{settings.port}/operator (controls off)")
    sys.stdout.flush()
    server = uvicorn.Server(http_config(station.app, settings, settings.host, settings.port))
    assert isinstance(station.runtime, ReplayControls)
    start_playback(station.runtime.inner)
    try:
        server.run()
    except KeyboardInterrupt:
        pass
    finally:
        station.viser_server.stop()
    print(f"replayed to {loop.t - loop.t_first:.1f} s of the recording")
    return 0 if server.started else 1


class PauseIn(BaseModel):
    paused: bool


def replay_router(loop: ReplayLoop, name: str) -> APIRouter:
    """The replay's own controls: where it is, pause, and one step while paused."""
    router = APIRouter(prefix="/api/replay", tags=["replay"])

    def where() -> dict[str, Any]:
        return {
            "file": name,
            "t": loop.t - loop.t_first,
            "speed": loop.speed,
            "paused": loop.paused,
            "ended": loop.ended,
        }

    @router.get("")
    def status() -> dict[str, Any]:
        return where()

    @router.post("/pause")
    def pause(body: PauseIn) -> dict[str, Any]:
        loop.paused = body.paused
        return where()

    @router.post("/step")
    def step() -> dict[str, Any]:
        if not loop.paused:
            raise HTTPException(409, "pause the replay first, then step it")
        loop.step_once()
        return where()

    return router
