"""Teleoperation: the pilot's lease, twist commands over REST and WebSocket, the e-stop."""

from __future__ import annotations

import asyncio
import contextlib
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Query, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from server.errors import validation_items
from server.lease import LeaseError
from server.models import (
    ClaimRequest,
    ClaimResponse,
    CommandAck,
    ErrorResponse,
    EstopRequest,
    EstopStatus,
    LeaseRevoked,
    LeaseStatus,
    ReleaseRequest,
    TeleopCommand,
    TwistMessage,
    WsError,
)
from server.services import Services, await_action, services, ws_services
from uvms.simulation import tool_twist

router = APIRouter(prefix="/api/teleop", tags=["teleop"])

WS_REVOKED = 4409  # close code: the lease was taken over (4000 + the HTTP status)
_IDENTITY = np.eye(3)


def _lease_error(exc: LeaseError) -> HTTPException:
    return HTTPException(exc.status, detail=str(exc))


def accept_command(svc: Services, msg: TwistMessage) -> CommandAck:
    """Clip a validated twist to the configured maxima and hand it to the loop."""
    kc = svc.loop.sim.config.kinematic  # a frozen dataclass: safe to read from this thread
    # Norms do not depend on the axes they are written in, so clipping in the pilot's own frame
    # (passed as "tool", i.e. unrotated) is exactly the library's clipping in the tool frame.
    twist, clipped = tool_twist(msg.twist, "tool", _IDENTITY, _IDENTITY, (kc.max_ee_speed, kc.max_ee_rate))
    estop = svc.loop.snapshot.estop
    if not estop:
        svc.channel.put(twist, msg.frame, msg.seq)
    return CommandAck(
        seq=msg.seq, twist=twist.tolist(), frame=msg.frame, clipped=clipped,
        max_ee_speed=kc.max_ee_speed, max_ee_rate=kc.max_ee_rate, estop=estop,
    )  # fmt: skip


Svc = Annotated[Services, Depends(services)]
REFUSED: dict[int | str, dict[str, Any]] = {403: {"model": ErrorResponse}, 409: {"model": ErrorResponse}}


@router.post("/claim", responses={409: {"model": ErrorResponse}})
def claim(body: ClaimRequest, svc: Svc) -> ClaimResponse:
    """Become the pilot. 409 if someone else is; ``force`` takes over and notifies them."""
    try:
        token, displaced = svc.lease.claim(body.pilot, body.force)
    except LeaseError as exc:
        raise _lease_error(exc) from None
    if displaced is not None:
        svc.channel.stop()  # the new pilot starts from rest, not from the old pilot's last twist
    return ClaimResponse(token=token, pilot=body.pilot, took_over_from=displaced)


@router.post("/release", responses=REFUSED)
def release(body: ReleaseRequest, svc: Svc) -> LeaseStatus:
    """Give the lease back; the commanded twist goes to zero."""
    try:
        svc.lease.release(body.token)
    except LeaseError as exc:
        raise _lease_error(exc) from None
    svc.channel.stop()
    return LeaseStatus(held=False)


@router.get("/lease")
def lease(svc: Svc) -> LeaseStatus:
    """Who holds the lease, and for how long."""
    pilot, held_for = svc.lease.status()
    return LeaseStatus(held=pilot is not None, pilot=pilot, held_for=held_for)


@router.post("/command", responses=REFUSED)
def command(body: TeleopCommand, svc: Svc) -> CommandAck:
    """Set the pilot's twist (latest wins; it decays to zero after the deadman time)."""
    try:
        svc.lease.check(body.token)
    except LeaseError as exc:
        raise _lease_error(exc) from None
    return accept_command(svc, body)


@router.post("/estop")
async def estop(body: EstopRequest, svc: Svc) -> EstopStatus:
    """Engage (anyone may) or release the e-stop: the command is zeroed and the vehicle held."""
    snap = await await_action(svc.loop.set_estop(body.engaged))
    return EstopStatus(engaged=snap.estop)


@router.get("/estop")
def estop_status(svc: Svc) -> EstopStatus:
    """Whether the e-stop is engaged."""
    return EstopStatus(engaged=svc.loop.snapshot.estop)


@router.websocket("/ws")
async def teleop_ws(websocket: WebSocket, token: Annotated[str, Query(max_length=128)]) -> None:
    """Stream :class:`TwistMessage` JSON (no token); each is answered with a :class:`CommandAck`.

    Refused before the handshake (HTTP 403) without the holder's token. Closing the socket zeroes
    the command at once; a takeover sends :class:`LeaseRevoked` and closes with code 4409.
    """
    svc = ws_services(websocket)
    try:
        svc.lease.check(token)
    except LeaseError as exc:
        await websocket.close(code=4000 + exc.status, reason=str(exc)[:120])
        return
    await websocket.accept()
    aio = asyncio.get_running_loop()
    revoked: asyncio.Future[str] = aio.create_future()

    def settle(reason: str) -> None:
        if not revoked.done():
            revoked.set_result(reason)

    def on_revoked(reason: str) -> None:
        aio.call_soon_threadsafe(settle, reason)

    try:
        unsubscribe = svc.lease.listen(token, on_revoked)
    except LeaseError as exc:  # taken over between the check and here
        await websocket.close(code=4000 + exc.status, reason=str(exc)[:120])
        return
    try:
        while True:
            receive = asyncio.ensure_future(websocket.receive_text())
            await asyncio.wait({receive, revoked}, return_when=asyncio.FIRST_COMPLETED)
            if revoked.done():
                receive.cancel()
                with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect):
                    await receive
                await websocket.send_text(LeaseRevoked(reason=revoked.result()).model_dump_json())
                await websocket.close(code=WS_REVOKED, reason="lease taken over")
                return
            await websocket.send_text(_handle_message(svc, receive.result()))
    except WebSocketDisconnect:
        pass
    finally:
        unsubscribe()
        with contextlib.suppress(LeaseError):
            svc.lease.check(token)  # only the holder's close may stop the vehicle, not a displaced one's
            svc.channel.stop()


def _handle_message(svc: Services, text: str) -> str:
    """Validate one WebSocket message and apply it; the answer's JSON."""
    try:
        msg = TwistMessage.model_validate_json(text)
    except ValidationError as exc:
        return WsError(status=422, detail=validation_items(exc.errors(), ["body"])).model_dump_json()
    return accept_command(svc, msg).model_dump_json()
