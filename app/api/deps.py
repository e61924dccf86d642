"""Shared dependencies as ``Annotated`` aliases (style.md 7)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

from fastapi import Depends, Request

from app.api.auth import Sessions
from app.station.contracts import RuntimeView
from app.station.settings import StationSettings

if TYPE_CHECKING:
    from app.api.telemetry import TelemetryHub


@dataclass
class Station:
    """What the routers share, kept on ``app.state.station``."""

    settings: StationSettings
    runtime: RuntimeView
    sessions: Sessions
    viser_port: int | None
    boot_id: str
    """New at every start: a page that sees it change knows the station restarted."""
    scene_input: Callable[[], dict[str, int]] | None = None
    """What the scene's guard dropped from its clients (malformed, refused)."""
    telemetry_hub: TelemetryHub | None = None
    """The telemetry frames' builder (:class:`app.api.telemetry.TelemetryHub`), made by
    the first telemetry client."""


def get_station(request: Request) -> Station:
    station: Station = request.app.state.station
    return station


StationDep = Annotated[Station, Depends(get_station)]
