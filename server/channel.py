"""The command channel between the web handlers and the real-time loop thread.

Two lanes, both thread-safe and non-blocking for the writer:

* the pilot's twist: latest wins, stamped with its arrival time so the loop applies the deadman;
* control actions (pause, reset, settings, ...): a FIFO of callables the loop runs between two
  ticks, each with a :class:`concurrent.futures.Future` the caller may await for the result.

The web side never touches the :class:`uvms.Simulation`; the loop never touches asyncio.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np

ZERO_TWIST = np.zeros(6)
ZERO_TWIST.flags.writeable = False


@dataclass(frozen=True, slots=True)
class Command:
    """A pilot twist as the loop will use it (already validated and clipped).

    Attributes:
        twist: (6,) [m/s, rad/s] in ``frame``.
        frame: "tool", "vehicle" or "world".
        arrival: ``time.perf_counter()`` when it was received.
        seq: the client's sequence number, if it sent one.
    """

    twist: np.ndarray
    frame: str
    arrival: float
    seq: int | None = None


Action = Callable[[], Any]


class CommandChannel:
    """Latest-wins pilot command with a deadman, plus a queue of control actions.

    Args:
        deadman: a command older than this [s] reads as the zero twist.
    """

    def __init__(self, deadman: float) -> None:
        self.deadman = deadman
        self._lock = threading.Lock()
        self._command: Command | None = None
        self._actions: queue.SimpleQueue[tuple[Action, Future[Any]]] = queue.SimpleQueue()
        self.wake = threading.Event()  # set on every new action so a sleeping loop runs it at once

    # -- pilot twist ------------------------------------------------------------------------------
    def put(self, twist: np.ndarray, frame: str, seq: int | None = None) -> None:
        """Replace the pilot's command (the previous one is dropped, never queued)."""
        command = Command(twist, frame, time.perf_counter(), seq)
        with self._lock:
            self._command = command

    def stop(self) -> None:
        """Zero the command now (release, WebSocket close, e-stop, reset)."""
        with self._lock:
            self._command = None

    def take(self, now: float) -> tuple[np.ndarray, str, int | None]:
        """The twist to apply at ``now``: the latest command, or zero once the deadman expired.

        A dead command keeps its ``seq`` so a client can still see which message was last used.
        """
        with self._lock:
            command = self._command
        if command is None:
            return ZERO_TWIST, "tool", None
        if now - command.arrival > self.deadman:
            return ZERO_TWIST, "tool", command.seq
        return command.twist, command.frame, command.seq

    # -- control actions --------------------------------------------------------------------------
    def submit(self, action: Action) -> Future[Any]:
        """Queue ``action`` for the loop thread; its result (or exception) lands in the future."""
        future: Future[Any] = Future()
        self._actions.put((action, future))
        self.wake.set()
        return future

    def run_actions(self) -> int:
        """Run every queued action in the calling (loop) thread; returns how many ran."""
        n = 0
        while True:
            try:
                action, future = self._actions.get_nowait()
            except queue.Empty:
                return n
            n += 1
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(action())
            except Exception as exc:  # handed to the caller, who decides; the loop goes on
                future.set_exception(exc)

    def cancel_pending(self) -> None:
        """Cancel the actions still queued (at shutdown)."""
        while True:
            try:
                _, future = self._actions.get_nowait()
            except queue.Empty:
                return
            future.cancel()
