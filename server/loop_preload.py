"""Imported once by the loop processes' fork server: the closed loop's kernels in memory before any fork.

Each loop process is a fork of that server (:func:`server.loop_process._context`), so it inherits
what this import loaded: a process that starts many servers (the tests, the API's restarts)
then builds each simulation in about 0.1 s instead of the ~3 s it takes a fresh process to
load some hundred kernels from numba's cache; a loop process of the default model and period
builds none and runs its copy of the warm-up's simulation (:data:`simulation`). Only when the
cache holds them all: on a first start they are compiled in the loop process itself, which
reports each kernel to the page and the terminal (the fork server cannot), and a later fork
server (the next ``uvms serve``) finds them cached.
"""

from __future__ import annotations

import logging
from typing import Any

log = logging.getLogger(__name__)


# the default model's simulation at the default period, built by the warm-up: a loop process of
# those settings runs its own copy of it (server.loop_process._prebuilt)
simulation: Any = None


def _warm() -> None:
    from server.startup import loop_cached, warm_loop

    global simulation
    if loop_cached():
        simulation = warm_loop()


try:
    _warm()
except Exception:  # never the fork server's end: a loop process then loads what it needs itself
    log.exception("could not load the closed loop's kernels in the fork server")
