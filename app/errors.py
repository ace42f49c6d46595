"""Error replies that say what to fix without repeating a large or unencodable input back.

FastAPI's own 422 echoes each failing field's whole input: a 50 MB string came back whole, and a
NaN could not be encoded at all (a 500).  :func:`validation_error` keeps each error's location,
message and type, and the input only as a short, JSON-safe preview.
"""

from __future__ import annotations

import math

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

MAX_ERRORS = 10
"""Most validation errors one reply lists (a list of 100,000 wrong items gives 10 and a count)."""
PREVIEW_CHARS = 80
"""Longest preview of a failing input."""


def preview(value: object) -> object:
    """A short, JSON-encodable stand-in for a client's input: small scalars as they are, the rest as cut text."""
    if value is None or isinstance(value, bool | int) and abs(value) < 10**15:
        return value
    if isinstance(value, float) and math.isfinite(value):
        return value
    if isinstance(value, str) and len(value) <= PREVIEW_CHARS:
        return value
    if isinstance(value, str):
        return f"{value[:PREVIEW_CHARS]}... ({len(value)} characters)"
    if isinstance(value, dict | list | tuple):
        return f"{type(value).__name__} of {len(value)} items"
    text = repr(value)
    return text if len(text) <= PREVIEW_CHARS else text[:PREVIEW_CHARS] + "..."


async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    """422 with at most :data:`MAX_ERRORS` errors, each ``{loc, msg, type, input}`` with a preview of the input."""
    errors = exc.errors()
    detail = [
        {
            "loc": list(e.get("loc", ())),
            "msg": e.get("msg", ""),
            "type": e.get("type", ""),
            "input": preview(e.get("input")),
        }
        for e in errors[:MAX_ERRORS]
    ]
    body: dict[str, object] = {"detail": detail}
    if len(errors) > MAX_ERRORS:
        body["more_errors"] = len(errors) - MAX_ERRORS
    return JSONResponse(body, status_code=422)


def add_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, validation_error)
