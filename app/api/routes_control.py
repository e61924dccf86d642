"""POST /api/arm, /api/drop, /api/stop, /api/estop, /api/reset, PUT /api/settings.

Each request is queued to the loop and answered once the loop applied or refused it at
a tick boundary: refused by the state machine is 409 with the reason; refused by the
plant or the robot (a reset that did not take: it still reports its fault, or does not
answer) is 503 with the reason; an operator value outside the plant's limits is 422
naming the allowed range, and nothing changes.
"""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, HTTPException, status

from app.api.deps import Station, StationDep
from app.api.models import ActionOut, SettingsIn, SettingsOut
from app.api.routes_auth import Operator
from app.station.state import Action, Outcome, Request

router = APIRouter(prefix="/api", tags=["control"])

ANSWER_TIMEOUT_S = 2.0  # the loop answers within a tick; 2 s means it is not running


async def ask(station: Station, req: Request) -> Outcome:
    rt = station.runtime
    if not rt.running:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, "the station loop is not running")
    fut = rt.submit(req)
    try:
        return await asyncio.wait_for(asyncio.wrap_future(fut), ANSWER_TIMEOUT_S)
    except TimeoutError as exc:
        raise HTTPException(
            status.HTTP_503_SERVICE_UNAVAILABLE, "the station loop did not answer"
        ) from exc


async def act(station: Station, action: Action) -> ActionOut:
    out = await ask(station, Request(action))
    if not out.accepted:
        code = status.HTTP_503_SERVICE_UNAVAILABLE if out.unavailable else status.HTTP_409_CONFLICT
        raise HTTPException(code, out.reason)
    return ActionOut(accepted=True, state=str(out.state))


_CONFLICT: dict[int | str, dict[str, Any]] = {
    409: {"description": "the current state does not allow this action"}
}


@router.post("/arm", responses=_CONFLICT)
async def arm(_: Operator, station: StationDep) -> ActionOut:
    """Get ready for a drop from the set drop height (idle only)."""
    return await act(station, Action.ARM)


@router.post("/drop", responses=_CONFLICT)
async def drop(_: Operator, station: StationDep) -> ActionOut:
    """Simulator: release the ball. Robot: the operator pulls the pin; the first impact
    starts the bouncing (``awaiting_pin`` in the status until then)."""
    return await act(station, Action.DROP)


@router.post("/stop", responses=_CONFLICT)
async def stop(_: Operator, station: StationDep) -> ActionOut:
    """Platform back to neutral, controller idle (armed or bouncing)."""
    return await act(station, Action.STOP)


@router.post("/estop")
async def estop(_: Operator, station: StationDep) -> ActionOut:
    """Emergency stop: accepted in every state; only a reset leaves it."""
    return await act(station, Action.ESTOP)


@router.post(
    "/reset",
    responses={
        **_CONFLICT,
        503: {"description": "the reset did not take: the plant's fault, or no answer"},
    },
)
async def reset(_: Operator, station: StationDep) -> ActionOut:
    """After lost, stopped, fault or e-stop: plant and controller back to idle, answered
    once the plant's next samples show no fault."""
    return await act(station, Action.RESET)


@router.get("/settings")
def get_settings(station: StationDep) -> SettingsOut:
    s = station.runtime.snapshot().settings
    return SettingsOut(**dataclasses.asdict(s))


@router.put(
    "/settings",
    responses={
        409: {"description": "mode or drop height while not idle"},
        422: {"description": "a value outside the plant's limits"},
    },
)
async def put_settings(body: SettingsIn, _: Operator, station: StationDep) -> SettingsOut:
    rt = station.runtime
    lim = rt.limits
    errors = []
    checks: tuple[tuple[str, Any, Callable[[Any], str | None]], ...] = (
        ("mode", body.mode, lambda v: lim.check_mode(v)),
        ("drop_height", body.drop_height, lambda v: lim.check_drop(v, rt.spec.can_drop_ball)),
        ("reference_height", body.reference_height, lim.check_reference),
        ("x_target", body.x_target, lim.check_x_target),
    )
    for name, value, check in checks:
        if value is not None and (msg := check(value)) is not None:
            errors.append({"loc": ["body", name], "msg": msg, "type": "value_error.range"})
    if errors:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, errors)
    current = rt.snapshot().settings
    new = dataclasses.replace(
        current, **{k: v for k, v in body.model_dump().items() if v is not None}
    )
    out = await ask(station, Request(Action.SETTINGS, new))
    if not out.accepted:
        raise HTTPException(status.HTTP_409_CONFLICT, out.reason)
    return SettingsOut(**dataclasses.asdict(new))
