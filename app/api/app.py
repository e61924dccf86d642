"""create_app(settings, runtime): the station's FastAPI application.

The lifespan starts the loop thread (and the scene, when given) and stops both at
shutdown; the routers only read snapshots and queue requests.
"""

from __future__ import annotations

import secrets
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Protocol

from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.staticfiles import StaticFiles

from app.api import (
    pages,
    routes_auth,
    routes_control,
    routes_day,
    routes_recordings,
    routes_status,
    telemetry,
)
from app.api.auth import Sessions
from app.api.deps import Station
from app.api.errors import validation_error
from app.api.middleware import StationGuard
from app.recording.daylog import DayLog
from app.station.contracts import RuntimeView
from app.station.daylog_feed import DayLogFeed
from app.station.settings import StationSettings


class InputCounts(Protocol):
    """The scene's input guard: what its clients sent and the guard dropped, by kind."""

    def counts(self) -> dict[str, int]: ...


class Scene(Protocol):
    """What the app needs of the booth's 3D scene (``app.scene.StationScene``): started
    and stopped with the app, and its input guard's counts for ``/api/info``."""

    @property
    def input_guard(self) -> InputCounts: ...

    def start(self) -> None: ...
    def stop(self) -> None: ...


def create_app(
    settings: StationSettings,
    runtime: RuntimeView,
    *,
    pin: str,
    viser_port: int | None = None,
    scene: Scene | None = None,
) -> FastAPI:
    """The app around a built (not yet started) runtime. ``pin`` is the operator PIN
    (:meth:`StationSettings.resolved_pin`); ``viser_port`` is where the kiosk finds the
    scene."""
    if not pin:
        raise ValueError("create_app: an operator PIN is required")
    sessions = Sessions(
        pin=pin,
        ttl_s=settings.session_ttl_s,
        max_failures=settings.login_max_failures,
        window_s=settings.login_window_s,
        station_max_failures=settings.login_station_max_failures,
    )

    day_log = DayLog(settings.data_dir / "day.sqlite") if settings.data_dir else None
    feed = DayLogFeed(day_log, runtime) if day_log is not None else None
    replay_process = routes_recordings.ReplayProcess()  # a black box opened in replay

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        runtime.start()
        if feed is not None:
            feed.start()
        if scene is not None:
            scene.start()
        try:
            yield
        finally:
            if scene is not None:
                scene.stop()
            runtime.close()
            replay_process.close()
            if feed is not None:
                feed.stop()
                feed.log.close()

    app = FastAPI(
        title="T-Flex bouncing demo station",
        description="Operator API, telemetry and pages of the ball-bouncing booth.",
        version="0.1.0",
        lifespan=lifespan,
    )
    app.state.station = Station(
        settings,
        runtime,
        sessions,
        viser_port,
        secrets.token_hex(8),
        scene_input=scene.input_guard.counts if scene is not None else None,
    )
    app.state.day_log = day_log
    app.state.replay_process = replay_process
    routers = (routes_auth, routes_status, routes_control, routes_day, routes_recordings)
    for r in (*routers, telemetry, pages):
        app.include_router(r.router)
    app.mount("/static", StaticFiles(directory=pages.STATIC), name="static")
    app.add_exception_handler(RequestValidationError, validation_error)  # type: ignore[arg-type]
    app.add_middleware(
        StationGuard,
        max_body=settings.max_body_bytes,
        viser_port=viser_port,
        max_anonymous=settings.max_anonymous_requests,
    )
    return app
