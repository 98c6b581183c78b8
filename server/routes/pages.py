"""The pilot's web console (``/``), the runs page (``/runs``) and their static files (``/web/...``)."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles

import server

# web/ sits next to server/ in the repository; a wheel may ship it inside the package instead
_PACKAGE = Path(server.__file__).resolve().parent
WEB_DIR = _PACKAGE / "web" if (_PACKAGE / "web").is_dir() else _PACKAGE.parent / "web"

router = APIRouter(tags=["pages"])


def _page(name: str) -> FileResponse:
    # no-cache: a pilot reloading after an upgrade must not drive with a stale console
    return FileResponse(WEB_DIR / name, media_type="text/html", headers={"Cache-Control": "no-cache"})


@router.get("/", response_class=FileResponse, include_in_schema=False)
def index() -> FileResponse:
    """The pilot's console: the 3D scene, the controls and the HUD (it links /docs and /api/state)."""
    return _page("index.html")


@router.get("/runs", response_class=FileResponse, include_in_schema=False)
def runs_page() -> FileResponse:
    """Stored scenario runs with their metrics and plots, and a form to start one."""
    return _page("runs.html")


# A router's mounts are dropped by ``app.include_router``, so the static files are served by a
# route that hands the path to StaticFiles (which refuses anything outside WEB_DIR).
_static = StaticFiles(directory=WEB_DIR, check_dir=False)


@router.get("/web/{path:path}", include_in_schema=False)
async def web_file(path: str, request: Request) -> Response:
    """A file of the console (scripts, styles); 404 outside web/."""
    return await _static.get_response(path, request.scope)
