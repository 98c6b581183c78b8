"""Reading the simulation: health, the latest state, and a state stream over WebSocket."""

from __future__ import annotations

import asyncio
import time
from typing import Annotated

from fastapi import APIRouter, Depends, Query, WebSocket, WebSocketDisconnect
from fastapi.responses import Response

from server.loop import Snapshot
from server.models import Health, StateSnapshot
from server.services import Services, services, ws_services

router = APIRouter(prefix="/api", tags=["state"])

Svc = Annotated[Services, Depends(services)]
MAX_STATE_RATE = 60.0  # Hz; the ceiling, also a display's refresh rate


@router.get("/health")
def health(svc: Svc) -> Health:
    """Whether the loop thread (and the 3D scene) are up."""
    alive = svc.loop.alive
    return Health(
        status="ok" if alive else "degraded",
        loop_alive=alive,
        scene=svc.scene is not None,
        viser_port=svc.scene.port if svc.scene is not None else None,
        t=svc.loop.snapshot.telemetry.t,
    )


@router.get("/state", response_model=StateSnapshot)
def state(svc: Svc) -> Response:
    """The latest published state (see :class:`StateSnapshot` for the keys, frames and units)."""
    _, text = svc.cache.get()
    return Response(text, media_type="application/json")


@router.websocket("/state/ws")
async def state_ws(
    websocket: WebSocket,
    rate: Annotated[float, Query(gt=0.0, le=MAX_STATE_RATE, description="messages per second [Hz]")] = 30.0,
) -> None:
    """Stream :class:`StateSnapshot` JSON: each new state, at most ``rate`` times a second."""
    svc = ws_services(websocket)
    await websocket.accept()
    period = 1.0 / min(rate, svc.settings.state_ws_max_rate)
    # the client has nothing to send; reading anyway is how its leaving is noticed while paused
    closed = asyncio.ensure_future(websocket.receive())
    last: Snapshot | None = None
    due = time.perf_counter()
    try:
        while True:
            # sends are due on a fixed grid of the period: waiting for a new state does not push
            # the next send back, so a state waits at most one period plus one tick to go out
            await asyncio.sleep(max(0.0, due - time.perf_counter()))
            newer = asyncio.ensure_future(svc.hub.wait_newer(last))
            await asyncio.wait({newer, closed}, return_when=asyncio.FIRST_COMPLETED)
            if closed.done():
                if closed.result()["type"] == "websocket.disconnect":
                    newer.cancel()
                    return
                closed = asyncio.ensure_future(websocket.receive())  # a client message: ignored
            if not newer.done():
                newer.cancel()
                continue
            last, text = svc.cache.get(newer.result())
            await websocket.send_text(text)
            due = max(due + period, time.perf_counter() - period)
    except (WebSocketDisconnect, ConnectionError):
        return
    finally:
        closed.cancel()
