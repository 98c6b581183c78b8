"""One error shape for every refusal, and no stack trace ever reaching a client.

Bad input is a 422 whose ``detail`` is a list of ``{loc, msg, type}`` naming the field and the
limit, whether pydantic or the library found the problem. The offending input is not echoed:
it may hold NaN or Infinity, which JSON cannot carry.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from server.models import ErrorItem

log = logging.getLogger(__name__)


def validation_items(errors: Sequence[Any], prefix: list[str | int] | None = None) -> list[ErrorItem]:
    """Pydantic's error dicts as :class:`ErrorItem` (``prefix`` prepended to each location)."""
    items = []
    for err in errors:
        loc = [x if isinstance(x, int) else str(x) for x in err.get("loc", ())]
        msg, kind = str(err.get("msg", "invalid")), str(err.get("type", ""))
        items.append(ErrorItem(loc=(prefix or []) + loc, msg=msg, type=kind))
    return items


def install(app: FastAPI) -> None:
    """Register the handlers on ``app``."""

    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        items = validation_items(exc.errors())
        return JSONResponse(status_code=422, content={"detail": [i.model_dump() for i in items]})

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        log.error("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
        return JSONResponse(status_code=500, content={"detail": "internal server error (logged on the server)"})
