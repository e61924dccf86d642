"""The kiosk and operator pages, their static files, and viser's web client."""

from __future__ import annotations

from pathlib import Path

import viser
from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse, RedirectResponse

STATIC = Path(__file__).resolve().parents[2] / "static"
VISER_CLIENT = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"

router = APIRouter(tags=["pages"], include_in_schema=False)


@router.get("/")
def root() -> RedirectResponse:
    return RedirectResponse("/operator")


@router.get("/kiosk")
def kiosk() -> FileResponse:
    return FileResponse(STATIC / "kiosk.html")


@router.get("/operator")
def operator() -> FileResponse:
    return FileResponse(STATIC / "operator.html")


@router.get("/viser/")
def viser_client() -> FileResponse:
    """viser's self-contained client; the kiosk loads it with ``?websocket=ws://HOST:PORT``
    so that it is same-origin with the kiosk page."""
    if not VISER_CLIENT.is_file():
        raise HTTPException(404, "viser's web client is not installed")
    return FileResponse(VISER_CLIENT)
