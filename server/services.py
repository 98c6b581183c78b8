"""The long-lived services the app's lifespan starts, and what the routes share to reach them."""

from __future__ import annotations

import asyncio
import re
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

from fastapi import HTTPException, Request, WebSocket, WebSocketException

from server.lease import Lease
from server.loop import LoopStateError
from server.loop_process import CommandLink, LoopProcess, LoopProcessGone
from server.models import ErrorResponse
from server.settings import Settings
from server.state import SnapshotHub, StateCache
from uvms.control.config import ControlConfig
from uvms.errors import UVMSError

if TYPE_CHECKING:
    from server.foxglove_bridge import FoxgloveBridge
    from server.runs import RunManager
    from server.scene import Scene
    from server.views import ModelView

T = TypeVar("T")

WS_TRY_AGAIN = 1013  # close code: the server is starting
ACTION_TIMEOUT = 30.0  # s a handler waits for the loop to run its action (a long single-step run)


@dataclass
class Services:
    """Everything the routes use, built and torn down by the lifespan."""

    settings: Settings
    model: ModelView  # what this process knows of the simulated model (the loop process has the model)
    loop: LoopProcess
    channel: CommandLink
    lease: Lease
    cache: StateCache
    hub: SnapshotHub
    default_config: ControlConfig = field(default_factory=ControlConfig)
    scene: Scene | None = None
    runs: RunManager | None = None
    foxglove: FoxgloveBridge | None = None
    settings_lock: asyncio.Lock = field(default_factory=asyncio.Lock)


STARTING: dict[int | str, dict[str, Any]] = {
    503: {"model": ErrorResponse, "description": "the server is still starting (compiling its kernels)"}
}


def _starting(app: Any) -> str:
    status = app.state.startup.status()
    if status.error:
        return f"the simulator failed to start: {status.error}"
    return f"the simulator is starting ({status.phase}, {status.elapsed:.0f} s); see /api/health"


def services(request: Request) -> Services:
    """FastAPI dependency: the app's services (503 while the server is still starting)."""
    svc = getattr(request.app.state, "services", None)
    if svc is None:
        raise HTTPException(503, detail=_starting(request.app), headers={"Retry-After": "1"})
    return svc


def ws_services(websocket: WebSocket) -> Services:
    """The same for WebSocket routes (closed with 1013, try again later, while starting)."""
    svc = getattr(websocket.app.state, "services", None)
    if svc is None:
        raise WebSocketException(code=WS_TRY_AGAIN, reason=_starting(websocket.app)[:120])
    return svc


# an absolute path (at least one folder deep): the server's layout is nobody else's business
_ABSOLUTE_PATH = re.compile(r"(?<![\w.~])(?:[A-Za-z]:)?[/\\](?:[\w.\-]+[/\\])+([\w.\-]+)")


def scrub_paths(msg: str) -> str:
    """``msg`` with every absolute path cut down to its last part (the file name)."""
    return _ABSOLUTE_PATH.sub(r"\1", msg)


def error(status: int, loc: list[str | int], msg: str, kind: str = "value_error") -> HTTPException:
    """An HTTPException whose body has the same shape as a request validation error (paths scrubbed)."""
    return HTTPException(status, detail=[{"loc": loc, "msg": scrub_paths(msg), "type": kind}])


def uvms_error_loc(exc: UVMSError, prefix: list[str | int]) -> tuple[list[str | int], str]:
    """A library error's structured location under ``prefix``, and its message.

    The payloads of the settings routes are the parameter file's ``[control]`` table, so a
    location that starts with that section loses it (``control.smc.lambda`` -> ``smc.lambda``).
    """
    loc = list(exc.loc)
    if loc[:1] == ["control"]:
        loc = loc[1:]
    return prefix + loc, exc.msg


async def await_action(future: Future[T], loc: list[str | int] | None = None) -> T:
    """Wait for a loop action and turn its failure into the right HTTP answer.

    Raises:
        HTTPException: 409 if the loop's state forbids the action, 422 for a library input error
            (located under ``loc``), 503 if the loop did not answer in time or its process ended.
    """
    try:
        return await asyncio.wait_for(asyncio.wrap_future(future), ACTION_TIMEOUT)
    except LoopProcessGone as exc:
        raise HTTPException(503, detail=str(exc)) from None
    except LoopStateError as exc:
        raise HTTPException(409, detail=str(exc)) from None
    except UVMSError as exc:
        where, msg = uvms_error_loc(exc, loc or ["body"])
        raise error(422, where, msg) from None
    except TimeoutError:
        future.cancel()
        raise HTTPException(503, detail="the simulation loop did not answer in time") from None
