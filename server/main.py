"""``uvms serve``: the app under uvicorn, with the URLs printed once everything is up."""

from __future__ import annotations

import argparse
import logging
import socket
import time
from typing import TYPE_CHECKING

from server.loop_process import LoopProcess
from server.priority import set_priority
from server.settings import Settings

if TYPE_CHECKING:
    from server.services import Services


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on (host, port); port 0 picks a free one."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # IPPROTO_TCP, not the default 0: asyncio turns Nagle's algorithm off (TCP_NODELAY) only on
    # sockets whose proto says TCP, and accepted sockets inherit it. With proto 0 a state message's
    # last segment waited for the client's delayed ACK: 20-30 ms on one state in twenty.
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def serve(args: argparse.Namespace) -> int:
    """Run the server until interrupted; returns the exit code.

    Raises:
        ConfigError: a setting (flag or environment variable) is malformed.
    """
    settings = Settings.from_sources(args)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    # bound here, before uvicorn starts, so that the printed URL has the real port even for port 0
    try:
        sock = bind(settings.host, settings.port)
    except OSError as exc:
        print(f"uvms serve: error: cannot listen on {settings.host}:{settings.port}: {exc.strerror}")
        return 2
    settings = settings.model_copy(update={"port": sock.getsockname()[1]})

    began = time.perf_counter()
    # first thing: the loop process imports the library and builds the simulation while this
    # process imports the web stack (two cores, two interpreters); spawned, as the only loop
    # process this server starts (no fork server beside it)
    loop = LoopProcess(
        settings.model, settings.control_period, settings.deadman, compile_helper=settings.compile_helper,
        priority=settings.priority, spawn=True,
    )  # fmt: skip
    loop.start()
    import uvicorn

    from server.app import create_app
    from server.guard import MAX_BODY

    def say(line: str) -> None:
        print(line, flush=True)

    def announce(svc: Services) -> None:
        if svc.scene is not None:
            say(f"uvms serve: 3D scene at http://{settings.host}:{svc.scene.port}/")
        if svc.foxglove is not None:
            say(f"uvms serve: Foxglove at ws://{settings.host}:{svc.foxglove.port} (open a WebSocket connection)")
        # this process relays the pilot's commands and the states: as prompt as the loop (server.priority)
        mine = set_priority(settings.priority)
        say(f"uvms serve: ready, the loop runs (started in {time.perf_counter() - began:.1f} s)")
        say(f"uvms serve: scheduling priority: loop process {loop.priority}; this process {mine}")

    config = uvicorn.Config(
        create_app(settings, on_ready=announce, say=say, loop=loop), log_level="warning",
        ws_max_size=MAX_BODY,  # bytes: a WebSocket message is bounded like a request body
        server_header=False,
        # a state message is ~3 kB of JSON sent up to 60 times a second to every subscriber:
        # deflating it once per subscriber cost more CPU than sending it (loopback and LAN)
        ws_per_message_deflate=False,
    )  # fmt: skip
    base = f"http://{settings.host}:{settings.port}"
    # the socket listens already: the page and /api/health answer while the kernels load or compile
    say(f"uvms serve: simulator at {base}/  (API docs: {base}/docs)")
    say("uvms serve: starting (a first start after an install or an edit compiles the kernels: one to two minutes)")
    server = uvicorn.Server(config)
    server.run(sockets=[sock])
    return 0
