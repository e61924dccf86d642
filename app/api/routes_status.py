"""GET /api/status and GET /api/info: read-only, no session needed."""

from __future__ import annotations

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
    lim = rt.limits
    return InfoOut(
        plant=rt.spec.name,
        can_drop_ball=rt.spec.can_drop_ball,
        modes=list(lim.modes),
        drop_heights=list(lim.drop_heights),
        drop_min=lim.drop_min,
        drop_max=lim.drop_max,
        reference_min=lim.reference_min,
        reference_max=lim.reference_max,
        x_target_max=lim.x_target_max,
        viser_port=station.viser_port,
        boot_id=station.boot_id,
        telemetry_hz=station.settings.telemetry_hz,
        loop=LoopStatsOut.of(rt.period_stats()),
        scene_input=station.scene_input() if station.scene_input else {},
        http=book.counts() if (book := getattr(request.app.state, "connections", None)) else {},
    )
