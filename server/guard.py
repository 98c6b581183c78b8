"""The outer gate of every HTTP request and WebSocket handshake, before any route runs.

* ``Host`` must name a trusted host (the loopback names, the bound address, ``allowed_hosts``):
  a DNS-rebinding page whose own name resolves to 127.0.0.1 is refused (400).
* A WebSocket handshake and every state-changing request (POST, PUT, PATCH, DELETE) that carries
  an ``Origin`` must come from this server's own origin (403): another web page open in the
  pilot's browser cannot steer, nor read the state stream. Scripts send no ``Origin``.
* A state-changing request's body, if it has a content type, must be ``application/json`` (415):
  the content types a cross-site form can send without a CORS preflight are all refused.
* Bodies are at most :data:`MAX_BODY` bytes (413).

Refusals have the API's error shape (``{"detail": [{loc, msg, type}]}``). Who may do what (the
lease token and the API key) is decided per route, in :mod:`server.auth`.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import urlsplit

from starlette.datastructures import Headers

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

MAX_BODY = 256 * 1024  # bytes: a settings patch or run overrides are a few kB
UNSAFE = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def host_name(host: str) -> str:
    """The name part of a ``Host`` header value (no port; IPv6 without brackets), lower case."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1:].partition("]")[0]
    return host.rpartition(":")[0] if host.count(":") == 1 else host


class Guard:
    """ASGI middleware enforcing the checks above.

    Args:
        app: the application behind it.
        trusted_hosts: host names (no port) a ``Host`` header may name.
        max_body: largest request body accepted [bytes].
    """

    def __init__(self, app: ASGIApp, trusted_hosts: frozenset[str], max_body: int = MAX_BODY) -> None:
        self.app = app
        self.trusted_hosts = trusted_hosts
        self.max_body = max_body

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Check one request or handshake, then pass it on (or answer the refusal)."""
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        host = headers.get("host", "")
        websocket = scope["type"] == "websocket"
        unsafe = websocket or scope["method"] in UNSAFE
        if host_name(host) not in self.trusted_hosts:
            await self._refuse(scope, receive, send, 400, "host", f"{host!r} is not a trusted host of this server")
            return
        origin = headers.get("origin")
        if unsafe and origin is not None and not _same_origin(origin, host):
            msg = f"cross-origin request from {origin[:80]!r} refused: only this server's own pages may use it"
            await self._refuse(scope, receive, send, 403, "origin", msg)
            return
        if websocket or scope["method"] not in UNSAFE:
            await self.app(scope, receive, send)
            return
        ctype = headers.get("content-type")
        if ctype is not None and ctype.partition(";")[0].strip().lower() != "application/json":
            msg = f"expected application/json, got {ctype[:60]!r}"
            await self._refuse(scope, receive, send, 415, "content-type", msg)
            return
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body):
            await self._refuse(scope, receive, send, 413, "body", f"a request body is at most {self.max_body} bytes")
            return
        body, more = b"", True
        while more:  # read (bounded) before the app sees it, so an oversized stream is a 413 too
            message = await receive()
            if message["type"] != "http.request":
                return  # the client left
            body += message.get("body", b"")
            more = message.get("more_body", False)
            if len(body) > self.max_body:
                await self._refuse(
                    scope, receive, send, 413, "body", f"a request body is at most {self.max_body} bytes"
                )
                return
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, status: int, where: str, msg: str) -> None:
        if scope["type"] == "websocket":
            await receive()  # websocket.connect
            await send({"type": "websocket.close", "code": 1008, "reason": msg[:120]})  # handshake answered 403
            return
        loc = ["header", where] if where != "body" else ["body"]
        body = json.dumps({"detail": [{"loc": loc, "msg": msg, "type": "refused"}]}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
            }
        )
        await send({"type": "http.response.body", "body": body})


def _same_origin(origin: str, host: str) -> bool:
    """``origin`` (scheme://host[:port]) names the server the request was sent to (its ``Host``)."""
    parts = urlsplit(origin)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        return False
    default = "80" if parts.scheme == "http" else "443"
    a = parts.netloc.lower()
    b = host.strip().lower()
    return _with_port(a, default) == _with_port(b, default)


def _with_port(netloc: str, default: str) -> str:
    if netloc.startswith("["):
        return netloc if "]:" in netloc else f"{netloc}:{default}"
    return netloc if netloc.count(":") == 1 else f"{netloc}:{default}"
