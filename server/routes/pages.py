"""The landing page: where the API documentation and the 3D scene are (the pilot's console comes later)."""

from __future__ import annotations

import html
from typing import Annotated

from fastapi import APIRouter, Depends, Request
from fastapi.responses import HTMLResponse

from server.services import Services, services

router = APIRouter(tags=["pages"])


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def index(request: Request, svc: Annotated[Services, Depends(services)]) -> str:
    """A minimal page linking the API docs and the viser scene."""
    scene = "<p>The 3D scene is off (UVMS_VISER=0).</p>"
    if svc.scene is not None:
        # the scene is on the same host as this page, on its own port
        url = html.escape(f"http://{request.url.hostname}:{svc.scene.port}/")
        scene = f'<p>3D scene (viser): <a href="{url}">{url}</a></p>'
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>uvms simulator</title>
<style>body{{font-family:system-ui,sans-serif;max-width:40em;margin:3em auto;line-height:1.5}}</style></head>
<body><h1>uvms: underwater vehicle-manipulator simulator</h1>
<p>The simulation is running. The API is documented at <a href="/docs">/docs</a>
(OpenAPI schema: <a href="/openapi.json">/openapi.json</a>); the state is at
<a href="/api/state">/api/state</a>.</p>
{scene}
<p>To drive: <code>POST /api/teleop/claim</code>, then stream twists to
<code>/api/teleop/ws?token=...</code> or <code>POST /api/teleop/command</code>.</p>
</body></html>"""
