"""POST /api/login, POST /api/logout, and the operator-session dependency."""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, Response, status

from app.api.auth import COOKIE
from app.api.deps import StationDep
from app.api.models import LoginIn, LoginOut, PinReportOut

router = APIRouter(prefix="/api", tags=["session"])


def session_token(request: Request) -> str | None:
    auth = request.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    return request.cookies.get(COOKIE)


def require_operator(request: Request, station: StationDep) -> str:
    token = session_token(request)
    if not station.sessions.valid(token):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "an operator session is required: POST /api/login with the PIN",
            headers={"WWW-Authenticate": "Bearer"},
        )
    assert token is not None
    return token


Operator = Annotated[str, Depends(require_operator)]


_LOCKED = {
    "client": "too many wrong PINs from this device; try again in {} s",
    "station": "too many wrong PINs at this station; new logins are refused for {} s",
}


@router.post(
    "/login",
    responses={
        401: {"description": "wrong PIN"},
        429: {"description": "too many wrong PINs, from this client or at the station"},
    },
)
def login(body: LoginIn, request: Request, response: Response, station: StationDep) -> LoginOut:
    """A session for the right PIN. Wrong PINs are limited per client address and for
    the whole station (10 a minute, whatever the addresses); past a limit every login is
    429 with ``Retry-After``. Sessions already logged in are not affected."""
    client = request.client.host if request.client else "unknown"
    sessions = station.sessions
    got = sessions.attempt(client, body.pin)
    if got.wait_s > 0:
        wait = math.ceil(got.wait_s)
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            _LOCKED[got.limit].format(wait),
            headers={"Retry-After": str(wait)},
        )
    if got.token is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong PIN")
    response.set_cookie(
        COOKIE,
        got.token,
        max_age=int(sessions.ttl_s),
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
    )
    if (log := request.app.state.day_log) is not None:
        log.action("login", client)
    report = sessions.report()
    return LoginOut(
        token=got.token,
        expires_in=sessions.ttl_s,
        wrong_pins_last_hour=report.wrong_pins_last_hour,
    )


@router.get("/session")
def session(_: Operator, station: StationDep) -> PinReportOut:
    """For the operator page: wrong PINs and refused logins at the station in the last
    hour, and how long new logins stay refused (0: they are accepted)."""
    r = station.sessions.report()
    return PinReportOut(
        wrong_pins_last_hour=r.wrong_pins_last_hour,
        refused_last_hour=r.refused_last_hour,
        logins_locked_for_s=r.logins_locked_for_s,
    )


@router.post("/logout")
def logout(
    token: Operator, request: Request, response: Response, station: StationDep
) -> dict[str, bool]:
    station.sessions.logout(token)
    response.delete_cookie(
        COOKIE, httponly=True, samesite="strict", secure=request.url.scheme == "https"
    )
    return {"ok": True}
