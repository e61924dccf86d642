"""POST /api/login, POST /api/logout, and the operator-session dependency."""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, Response, status

from app.api.auth import COOKIE
from app.api.deps import StationDep
from app.api.models import LoginIn, LoginOut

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


@router.post("/login", responses={401: {}, 429: {}})
def login(body: LoginIn, request: Request, response: Response, station: StationDep) -> LoginOut:
    client = request.client.host if request.client else "unknown"
    sessions = station.sessions
    wait = sessions.locked_for(client)
    if wait > 0:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"too many wrong PINs; try again in {math.ceil(wait)} s",
            headers={"Retry-After": str(math.ceil(wait))},
        )
    token = sessions.login(client, body.pin)
    if token is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong PIN")
    response.set_cookie(
        COOKIE, token, max_age=int(sessions.ttl_s), httponly=True, samesite="strict"
    )
    return LoginOut(token=token, expires_in=sessions.ttl_s)


@router.post("/logout")
def logout(token: Operator, response: Response, station: StationDep) -> dict[str, bool]:
    station.sessions.logout(token)
    response.delete_cookie(COOKIE)
    return {"ok": True}
