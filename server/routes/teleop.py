"""Teleoperation: the pilot's lease, twist commands over REST and WebSocket, the e-stop.

The teleop WebSocket reads messages as fast as they come and keeps only the latest (coalescing):
a burst of queued commands is never replayed one by one, and the deadman counts from when a
message was *received*, so a command that waited longer than the deadman is dropped (answered
``stale``), not applied. A message stamped with its client's send time (``TeleopFrame.sent``)
is aged from its sending (:class:`SendClock`): one that sat queued while this process or the
network stalled is dropped too, rather than setting a UVMS that the deadman stopped meanwhile
moving again.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import time
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Query, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from server.auth import REFUSALS, AccessError, Credential, check_claim, check_pilot, http_error, presented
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
    TeleopFrame,
    TwistMessage,
    WsError,
)
from server.services import Services, await_action, services, ws_services
from uvms.control.command import tool_twist

router = APIRouter(prefix="/api/teleop", tags=["teleop"])

WS_REVOKED = 4409  # close code: the lease was taken over (4000 + the HTTP status)
WS_UNSUPPORTED = 1003  # close code: a binary frame (the protocol is JSON text)
READ_SLICE = 0.002  # s the reader may drain queued messages before it lets other tasks run
_IDENTITY = np.eye(3)


def _lease_error(exc: LeaseError) -> HTTPException:
    return http_error(AccessError(exc.status, str(exc))) if exc.status == 403 else HTTPException(exc.status, str(exc))


class SendClock:
    """A teleop client's send times on this process' clock (``time.perf_counter``), one per connection.

    The client stamps a message with ``sent`` on its own monotonic clock, whose origin is unknown
    here: received - sent = offset + delay, with delay >= 0 the time the message spent in
    transit and queued. The smallest received - sent of the last ``WINDOW`` seconds estimates
    offset (NTP's minimum filter: the quickest message waited least), so sent + offset is when
    the message was sent, late by at most the quickest transit (a fraction of a millisecond on
    loopback). The window lets the estimate follow a route that became slower for good, or a
    client clock that stood still (a browser's ``performance.now`` does not advance while its
    machine sleeps): until its quicker stamps are older than the window, such a client's commands
    read as late and are dropped, the safe side. A stall longer than the window is not seen
    through (its backlog reads as on time, as without stamps).
    """

    WINDOW = 10.0  # s: a stall it sees through; how long a clock that stood still loses commands

    def __init__(self) -> None:
        # (received, received - sent), both increasing from the oldest: the front is the minimum
        self._best: collections.deque[tuple[float, float]] = collections.deque()

    def sent(self, sent: float, received: float) -> float:
        """When a message received at ``received`` was sent (<= received), from its stamp ``sent``."""
        lag, best = received - sent, self._best
        while best and best[-1][1] >= lag:
            best.pop()
        best.append((received, lag))
        while best[0][0] < received - self.WINDOW:
            best.popleft()
        return min(received, sent + best[0][1])


def accept_command(
    svc: Services, msg: TwistMessage, arrival: float | None = None, coalesced: int = 0, sent: float | None = None
) -> CommandAck:
    """Clip a validated twist to the configured maxima and hand it to the loop.

    Args:
        svc: the services.
        msg: the command.
        arrival: ``time.perf_counter()`` when it was received (default: now).
        coalesced: earlier messages it replaced unanswered.
        sent: when it was sent, on the same clock (:class:`SendClock`; default: at its arrival).
            The deadman counts from there.
    """
    kc = svc.loop.config.kinematic  # a frozen dataclass: safe to read from this thread
    # Norms do not depend on the axes they are written in, so clipping in the pilot's own frame
    # (passed as "tool", i.e. unrotated) is exactly the library's clipping in the tool frame.
    twist, clipped = tool_twist(msg.twist, "tool", _IDENTITY, _IDENTITY, (kc.max_ee_speed, kc.max_ee_rate))
    snap = svc.loop.snapshot
    now = time.perf_counter()
    arrival = now if arrival is None else arrival
    sent = arrival if sent is None else min(sent, arrival)
    stale = now - sent > svc.channel.deadman
    if not snap.estop and not stale:
        svc.channel.put(twist, msg.frame, msg.seq, snap.telemetry.t, arrival, sent)
    origin = svc.loop.started  # the clock of the states' `wall`: a client relates the two
    return CommandAck(
        seq=msg.seq, twist=twist.tolist(), frame=msg.frame, clipped=clipped,
        max_ee_speed=kc.max_ee_speed, max_ee_rate=kc.max_ee_rate, estop=snap.estop, stale=stale,
        coalesced=coalesced, received=arrival - origin, answered=time.perf_counter() - origin,
    )  # fmt: skip


Svc = Annotated[Services, Depends(services)]


@router.post("/claim", responses={**REFUSALS, 409: {"model": ErrorResponse}})
def claim(svc: Svc, creds: Credential, body: ClaimRequest | None = None) -> ClaimResponse:
    """Become the pilot (an empty body takes the defaults). 409 if someone else is.

    ``force`` takes over (the displaced pilot is notified) and needs the API key; on a server
    with a key, every claim does.
    """
    body = body or ClaimRequest()
    try:
        check_claim(svc, presented(creds), body.force)
    except AccessError as exc:
        raise http_error(exc) from None
    try:
        token, displaced = svc.lease.claim(body.pilot, body.force)
    except LeaseError as exc:
        raise _lease_error(exc) from None
    if displaced is not None:
        svc.channel.stop()  # the new pilot starts from rest, not from the old pilot's last twist
    return ClaimResponse(token=token, pilot=body.pilot, took_over_from=displaced, idle_expiry=svc.lease.idle)


def _token(creds: Any, body_token: str | None) -> str | None:
    """The lease token: the body's if it has one, else the bearer token."""
    return body_token if body_token is not None else presented(creds)


@router.post("/release", responses=REFUSALS)
def release(svc: Svc, creds: Credential, body: ReleaseRequest | None = None) -> LeaseStatus:
    """Give the lease back; the commanded twist goes to zero."""
    token = _token(creds, body.token if body is not None else None)
    if token is None:
        raise http_error(AccessError(401, "releasing the lease needs its token: send Authorization: Bearer <token>"))
    try:
        svc.lease.release(token)
    except LeaseError as exc:
        raise _lease_error(exc) from None
    svc.channel.stop()
    return LeaseStatus(held=False)


@router.get("/lease")
def lease(svc: Svc, creds: Credential) -> LeaseStatus:
    """Who holds the lease, for how long, and when it expires if idle; with a bearer token, whether it is yours."""
    view = svc.lease.status(presented(creds))
    return LeaseStatus(
        held=view.pilot is not None, pilot=view.pilot, held_for=view.held_for, idle_for=view.idle_for,
        expires_in=view.expires_in, yours=view.yours, revoked=view.revoked,
    )  # fmt: skip


@router.post("/command", responses=REFUSALS)
def command(body: TeleopCommand, svc: Svc, creds: Credential) -> CommandAck:
    """Set the pilot's twist (latest wins; it decays to zero after the deadman time).

    The lease token comes as the bearer token or in the body.
    """
    token = _token(creds, body.token)
    if token is None:
        raise http_error(AccessError(401, "token: a command needs the lease token (bearer or in the body)"))
    try:
        svc.lease.touch(token)
    except LeaseError as exc:
        raise _lease_error(exc) from None
    return accept_command(svc, body)


def _estop_status(svc: Services) -> EstopStatus:
    snap = svc.loop.snapshot
    return EstopStatus(engaged=snap.estop, tick=snap.tick, t=snap.telemetry.t)


@router.post("/estop", responses=REFUSALS)
async def estop(svc: Svc, creds: Credential, body: EstopRequest | None = None) -> EstopStatus:
    """Engage the e-stop (anyone may; in effect at the next tick, ahead of any queued action) or release it.

    Engaged, the command is zeroed and the vehicle held. Only the pilot (the lease holder's
    token) may release it.
    """
    engaged = (body or EstopRequest()).engaged
    if not engaged:
        try:
            check_pilot(svc, presented(creds), "releasing the e-stop")
        except AccessError as exc:
            raise http_error(exc) from None
    snap = await await_action(svc.loop.set_estop(engaged))
    return EstopStatus(engaged=snap.estop, tick=snap.tick, t=snap.telemetry.t)


@router.get("/estop")
def estop_status(svc: Svc) -> EstopStatus:
    """Whether the e-stop is engaged."""
    return _estop_status(svc)


@dataclass
class _Inbox:
    """The latest unhandled message of a teleop socket (the reader writes, the handler takes)."""

    text: str | None = None
    received: float = 0.0
    coalesced: int = 0
    closed: bool = False
    binary: bool = False


async def _read(websocket: WebSocket, inbox: _Inbox, arrived: asyncio.Event) -> None:
    """Read messages as they come, keeping only the latest; yields to other tasks every READ_SLICE."""
    slice_end = time.perf_counter() + READ_SLICE
    while True:
        message = await websocket.receive()
        now = time.perf_counter()
        if message["type"] == "websocket.disconnect":
            inbox.closed = True
            arrived.set()
            return
        text = message.get("text")
        if text is None:
            inbox.binary = True
            arrived.set()
            return
        if inbox.text is not None:
            inbox.coalesced += 1
        inbox.text, inbox.received = text, now
        arrived.set()
        if now > slice_end:  # a flood must not hold the event loop (the e-stop rides on it too)
            await asyncio.sleep(0)
            slice_end = time.perf_counter() + READ_SLICE


@router.websocket("/ws")
async def teleop_ws(websocket: WebSocket, token: Annotated[str | None, Query(max_length=128)] = None) -> None:
    """Stream :class:`TeleopFrame` JSON (no token); each handled one is answered with a :class:`CommandAck`.

    The token comes in the query (``?token=``, browsers cannot set headers on a WebSocket) or as the
    bearer token. Refused before the handshake (HTTP 403) without the holder's token. Messages
    that arrive faster than they are handled are coalesced (the latest wins, ``coalesced`` counts
    the others). Closing the socket zeroes the command at once; a takeover sends
    :class:`LeaseRevoked` and closes with code 4409; a binary frame closes with 1003.
    """
    svc = ws_services(websocket)
    auth = websocket.headers.get("authorization", "")
    if token is None and auth.lower().startswith("bearer "):
        token = auth[7:].strip()[:128] or None
    aio = asyncio.get_running_loop()
    revoked: asyncio.Future[Any] = aio.create_future()

    def settle(reason: str) -> None:
        if not revoked.done():
            revoked.set_result(reason)

    def on_revoked(reason: str) -> None:
        aio.call_soon_threadsafe(settle, reason)

    try:
        if token is None:
            raise LeaseError(401, "token: the teleop socket needs the lease token (?token=...)")
        detach = svc.lease.attach(token, on_revoked)
    except LeaseError as exc:
        await websocket.close(code=4000 + exc.status, reason=str(exc)[:120])
        return
    inbox, arrived, clock = _Inbox(), asyncio.Event(), SendClock()
    reader: asyncio.Task[None] | None = None
    try:
        await websocket.accept()
        reader = asyncio.create_task(_read(websocket, inbox, arrived))
        while True:
            waiting: asyncio.Future[Any] = asyncio.ensure_future(arrived.wait())
            await asyncio.wait((waiting, revoked), return_when=asyncio.FIRST_COMPLETED)
            waiting.cancel()
            if revoked.done():
                reader.cancel()
                with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect):
                    await reader
                await websocket.send_text(LeaseRevoked(reason=revoked.result()).model_dump_json())
                await websocket.close(code=WS_REVOKED, reason="lease taken over")
                return
            arrived.clear()
            if inbox.closed:
                return
            if inbox.binary:
                await websocket.close(code=WS_UNSUPPORTED, reason="binary frames are not accepted: send JSON text")
                return
            text, received, coalesced = inbox.text, inbox.received, inbox.coalesced
            inbox.text, inbox.coalesced = None, 0
            if text is not None:
                await websocket.send_text(_handle_message(svc, text, received, coalesced, clock))
    except (WebSocketDisconnect, ConnectionError, RuntimeError):
        pass  # the client left mid-answer
    finally:
        if reader is not None:
            reader.cancel()
        detach()
        with contextlib.suppress(LeaseError):
            svc.lease.check(token)  # only the holder's close may stop the vehicle, not a displaced one's
            svc.channel.stop()


def _handle_message(svc: Services, text: str, received: float, coalesced: int, clock: SendClock) -> str:
    """Validate one WebSocket message and apply it; the answer's JSON."""
    try:
        msg = TeleopFrame.model_validate_json(text)
    except ValidationError as exc:
        return WsError(status=422, detail=validation_items(exc.errors(), ["body"])).model_dump_json()
    sent = None if msg.sent is None else clock.sent(msg.sent, received)
    return accept_command(svc, msg, received, coalesced, sent).model_dump_json()
