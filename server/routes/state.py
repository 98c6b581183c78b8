"""Reading the simulation: health, the latest state, and a state stream over WebSocket."""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import Response

from server import priority as scheduling
from server.models import Health, StateSnapshot, TelemetryFields
from server.services import STARTING, Services, services, ws_services
from server.state import Subscription
from uvms import telemetry

router = APIRouter(prefix="/api", tags=["state"])

Svc = Annotated[Services, Depends(services)]
MAX_STATE_RATE = 60.0  # Hz; the ceiling, also a display's refresh rate


@router.get("/health")
def health(request: Request) -> Health:
    """Whether the loop process (and the 3D scene) are up; while the server starts, how far it is."""
    startup = request.app.state.startup
    svc: Services | None = getattr(request.app.state, "services", None)
    if svc is None:
        failed = bool(startup.status().error)
        return Health(
            status="failed" if failed else "starting", loop_alive=False, scene=False, viser_port=None, t=0.0,
            startup=startup.status(),
        )  # fmt: skip
    alive = svc.loop.alive
    return Health(
        status="ok" if alive else "degraded",
        loop_alive=alive,
        scene=svc.scene is not None,
        viser_port=svc.scene.port if svc.scene is not None else None,
        t=svc.loop.snapshot.telemetry.t,
        priority=f"loop process {svc.loop.priority}; server {scheduling.current}",
        startup=startup.status(),
    )


@router.get("/state", response_model=StateSnapshot, responses=STARTING)
def state(svc: Svc) -> Response:
    """The latest published state (see :class:`StateSnapshot` for the keys, frames and units)."""
    _, text = svc.cache.get()
    return Response(text, media_type="application/json")


@router.get("/state/fields")
def state_fields() -> TelemetryFields:
    """The telemetry keys of the state, with their shapes, units and meanings (``uvms.telemetry``).

    Those with a ``hud`` label are what the pilot's HUD shows. Answered from the start on: the list
    does not depend on the simulation.
    """
    return TELEMETRY_FIELDS


TELEMETRY_FIELDS = TelemetryFields.of(telemetry.WIRE)


@router.websocket("/state/ws")
async def state_ws(
    websocket: WebSocket,
    rate: Annotated[float, Query(gt=0.0, le=MAX_STATE_RATE, description="messages per second [Hz]")] = 30.0,
) -> None:
    """Stream :class:`StateSnapshot` JSON: the latest state, at most ``rate`` times a second on average.

    Pushed as the loop publishes; a state superseded before its turn is skipped. A state with
    news (a new pilot command, the e-stop, a hold, a pause) goes out at once, on a one-message
    reserve (``server.state.StreamPacer``: bursts of at most three). Closed with 1013 while the
    server is still starting.
    """
    svc = ws_services(websocket)
    await websocket.accept()
    sub = svc.hub.subscribe(min(rate, svc.settings.state_ws_max_rate))
    # the client has nothing to send; reading anyway is how its leaving is noticed while paused
    reader = asyncio.create_task(_read_until_closed(websocket, sub))
    try:
        while (snap := await sub.next()) is not None:
            _, text = svc.cache.get(snap)
            await websocket.send_text(text)
    except (WebSocketDisconnect, ConnectionError):
        return
    finally:
        sub.close()
        reader.cancel()


async def _read_until_closed(websocket: WebSocket, sub: Subscription) -> None:
    """Read (and ignore) what the client sends; close the subscription when it leaves."""
    try:
        while (await websocket.receive())["type"] != "websocket.disconnect":
            pass
    except (WebSocketDisconnect, ConnectionError, RuntimeError):
        pass
    finally:
        sub.close()
