"""GET /api/status and GET /api/info: read-only, no session needed."""

from __future__ import annotations

import dataclasses

from fastapi import APIRouter, Request

from app.api.deps import StationDep
from app.api.models import InfoOut, LoopStatsOut, StatusOut

router = APIRouter(prefix="/api", tags=["status"])


@router.get("/status")
def get_status(station: StationDep) -> StatusOut:
    rt = station.runtime
    return StatusOut.of(rt.snapshot(), rt.spec.name)


@router.get("/info")
def get_info(station: StationDep, request: Request) -> InfoOut:
    rt = station.runtime
    return InfoOut(
        plant=rt.spec.name,
        can_drop_ball=rt.spec.can_drop_ball,
        **dataclasses.asdict(rt.limits),  # the one table of the operator's ranges
        viser_port=station.viser_port,
        boot_id=station.boot_id,
        telemetry_hz=station.settings.telemetry_hz,
        loop=LoopStatsOut.of(rt.period_stats()),
        scene_input=station.scene_input() if station.scene_input else {},
        http=book.counts() if (book := getattr(request.app.state, "connections", None)) else {},
    )
