"""The day log's API: today's summary, the runs since a time, and a CSV export
(:class:`app.recording.daylog.DayLog`). Read-only, like the status."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request, status
from fastapi.responses import PlainTextResponse

from app.recording.daylog import DayLog

router = APIRouter(prefix="/api", tags=["day log"])

NO_LOG = "this station keeps no day log: set its data folder (TFLEX_DATA_DIR)"


def _log(request: Request) -> DayLog:
    log: DayLog | None = request.app.state.day_log  # None: no data folder (create_app)
    if log is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, NO_LOG)
    return log


def _since(text: str | None) -> float:
    """A time as ISO 8601 (``2026-06-03T09:00``) or Unix seconds; none: the epoch."""
    if text is None:
        return 0.0
    try:
        return float(text)
    except ValueError:
        pass
    try:
        return datetime.fromisoformat(text).timestamp()
    except ValueError:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            "since: an ISO 8601 time (2026-06-03T09:00) or Unix seconds",
        ) from None


Since = Annotated[str | None, Query(max_length=40)]


@router.get("/day")
def day(request: Request) -> dict[str, Any]:
    """Today's runs, bounces, longest streak, how runs ended, faults by code, logins and
    uptime."""
    return _log(request).day()


@router.get("/runs")
def runs(request: Request, since: Since = None) -> list[dict[str, Any]]:
    """The runs that started at or after ``since``, oldest first."""
    from dataclasses import asdict

    return [asdict(r) for r in _log(request).runs(_since(since))]


@router.get("/runs.csv", response_class=PlainTextResponse)
def runs_csv(request: Request, since: Since = None) -> PlainTextResponse:
    """The same runs as CSV, for a spreadsheet."""
    text = _log(request).runs_csv(_since(since))
    return PlainTextResponse(
        text,
        media_type="text/csv",
        headers={"Content-Disposition": 'attachment; filename="runs.csv"'},
    )
