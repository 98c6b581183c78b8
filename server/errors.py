"""One error shape for every refusal, and no stack trace ever reaching a client.

Bad input is a 422 whose ``detail`` is a list of ``{loc, msg, type}`` naming the field and the
limit, whether pydantic or the library found the problem. The offending input is not echoed:
it may hold NaN or Infinity, which JSON cannot carry, and no message carries a server path.
A body that is not even text (invalid UTF-8) is a 400. A 405 lists in ``Allow`` every method
the path has (Starlette's default names only those of the first route matching it).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.models import ErrorItem, ErrorResponse
from server.services import scrub_paths

# answers any operation may give before its own code runs (the body parser, server.guard)
COMMON_RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorResponse, "description": "a body that is not UTF-8 JSON, or an untrusted Host header"},
    413: {"model": ErrorResponse, "description": "the request body is too large"},
    415: {"model": ErrorResponse, "description": "a state-changing request's body must be application/json"},
    422: {"model": ErrorResponse, "description": "invalid input: each item names the field and its limit"},
}

log = logging.getLogger(__name__)


def validation_items(errors: Sequence[Any], prefix: list[str | int] | None = None) -> list[ErrorItem]:
    """Pydantic's error dicts as :class:`ErrorItem` (``prefix`` prepended to each location)."""
    items = []
    for err in errors:
        loc = [x if isinstance(x, int) else str(x) for x in err.get("loc", ())]
        msg, kind = scrub_paths(str(err.get("msg", "invalid"))), str(err.get("type", ""))
        items.append(ErrorItem(loc=(prefix or []) + loc, msg=msg, type=kind))
    return items


def install(app: FastAPI) -> None:
    """Register the handlers on ``app``."""

    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        items = validation_items(exc.errors())
        return JSONResponse(status_code=422, content={"detail": [i.model_dump() for i in items]})

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(allowed_methods(request))
        return JSONResponse(status_code=exc.status_code, content={"detail": exc.detail}, headers=headers)

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        log.error("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
        return JSONResponse(status_code=500, content={"detail": "internal server error (logged on the server)"})


def allowed_methods(request: Request) -> list[str]:
    """Every method some route of the app answers at the request's path."""
    path = request.scope.get("path", "")
    methods: set[str] = set()
    for route in request.app.router.routes:
        # an included router (FastAPI >= 0.16x) holds its routes as candidates; a plain route is its own
        for candidate in getattr(route, "_effective_candidates", None) or [route]:
            regex, verbs = getattr(candidate, "path_regex", None), getattr(candidate, "methods", None)
            if regex is not None and verbs and regex.match(path):
                methods |= set(verbs)
    return sorted(methods)
