"""The API's 422 answer: the location, message and type of each error, never the input.

FastAPI's own handler echoes the offending input back; an input JSON cannot carry (NaN,
Infinity, a lone surrogate, in a value or in a key that ends up in ``loc``) then fails to
serialise and the request ends in a 500. This handler answers with plain, UTF-8-safe
text only, whatever the body held.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

MAX_ERRORS = 20
"""A body can fail on every field; the answer stays short."""
MAX_TEXT = 200


def safe_text(value: object) -> str:
    """``value`` as a short string that encodes to UTF-8 (lone surrogates escaped)."""
    text = value if isinstance(value, str) else str(value)
    text = text.encode("utf-8", "backslashreplace").decode("utf-8")
    return text if len(text) <= MAX_TEXT else text[: MAX_TEXT - 1] + "…"


def _safe_loc(loc: Iterable[object]) -> list[str | int]:
    out: list[str | int] = []
    for part in loc:
        if isinstance(part, int) and not isinstance(part, bool):
            out.append(part)
        else:
            out.append(safe_text(part))
    return out


def clean_errors(errors: Sequence[Any]) -> list[dict[str, Any]]:
    """pydantic's error dicts reduced to ``loc``, ``msg`` and ``type``, all JSON-safe."""
    out: list[dict[str, Any]] = []
    for err in list(errors)[:MAX_ERRORS]:
        if not isinstance(err, dict):
            err = {"msg": err}
        out.append(
            {
                "loc": _safe_loc(err.get("loc", ())),
                "msg": safe_text(err.get("msg", "invalid value")),
                "type": safe_text(err.get("type", "value_error")),
            }
        )
    return out


async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    """422 with the cleaned errors (registered for ``RequestValidationError``)."""
    return JSONResponse(status_code=422, content={"detail": clean_errors(exc.errors())})
