"""The command channel between the web handlers and the real-time loop thread.

Three lanes, all thread-safe and non-blocking for the writer:

* the pilot's twist: latest wins, stamped with its arrival in wall time *and* in sim time, so the
  loop applies the deadman on both clocks (at a speed above 1 one command cannot run far);
* the e-stop: a flag the loop looks at before every tick, also in the middle of a multi-tick
  step and between queued actions, so it takes effect at the next tick whatever is queued;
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
        arrival_sim: the simulation time when it was received [s].
        sent: when it was sent, on the clock of ``arrival`` (<= arrival; None: the client did not
            say, its arrival counts): the deadman's wall-time start.
    """

    twist: np.ndarray
    frame: str
    arrival: float
    seq: int | None = None
    arrival_sim: float = 0.0
    sent: float | None = None


Action = Callable[[], Any]


class CommandChannel:
    """Latest-wins pilot command with a deadman, an e-stop flag, and a queue of control actions.

    Args:
        deadman: a command older than this [s], in wall time or in sim time, reads as zero.
    """

    def __init__(self, deadman: float) -> None:
        self.deadman = deadman
        self._lock = threading.Lock()
        self._command: Command | None = None
        self._actions: queue.SimpleQueue[tuple[Action, Future[Any]]] = queue.SimpleQueue()
        self._estops: list[Future[Any]] = []  # e-stop requests the loop has not applied yet
        self.wake = threading.Event()  # set on every new action so a sleeping loop runs it at once
        self.taken_arrival: float | None = None  # arrival of the command the last take() returned

    # -- pilot twist ------------------------------------------------------------------------------
    def put(
        self,
        twist: np.ndarray,
        frame: str,
        seq: int | None = None,
        sim_time: float = 0.0,
        arrival: float | None = None,
        sent: float | None = None,
    ) -> None:
        """Replace the pilot's command (the previous one is dropped, never queued).

        Args:
            twist: (6,) [m/s, rad/s], already clipped.
            frame: the axes it is written in.
            seq: the client's sequence number.
            sim_time: the simulation time now (the loop's latest snapshot) [s].
            arrival: ``time.perf_counter()`` when the message was received (default: now); the
                deadman counts from there, not from when it was handled.
            sent: when the client sent it, on the same clock (``server.routes.teleop.SendClock``);
                the deadman then counts from there (a message that sat queued is older than its arrival).
        """
        arrival = time.perf_counter() if arrival is None else arrival
        command = Command(twist, frame, arrival, seq, sim_time, None if sent is None else min(sent, arrival))
        with self._lock:
            self._command = command

    def stop(self) -> None:
        """Zero the command now (release, WebSocket close, e-stop, reset)."""
        with self._lock:
            self._command = None

    def take(self, now: float, sim_time: float = 0.0) -> tuple[np.ndarray, str, int | None]:
        """The twist to apply at wall time ``now`` and sim time ``sim_time``: zero once the deadman expired.

        The deadman runs on both clocks: wall time (a silent pilot) and sim time (at a speed above
        1, or over a multi-tick step, one command moves the vehicle for at most ``deadman`` sim
        seconds). A dead command keeps its ``seq`` so a client can see which message was last used.
        """
        with self._lock:
            command = self._command
        self.taken_arrival = None if command is None else command.arrival
        if command is None:
            return ZERO_TWIST, "tool", None
        start = command.arrival if command.sent is None else command.sent
        if now - start > self.deadman or sim_time - command.arrival_sim > self.deadman:
            return ZERO_TWIST, "tool", command.seq
        return command.twist, command.frame, command.seq

    # -- e-stop -----------------------------------------------------------------------------------
    def request_estop(self) -> Future[Any]:
        """Engage the e-stop at the loop's next tick; the future resolves once it is in effect.

        The command is zeroed at once, here, before the loop even sees the request.
        """
        future: Future[Any] = Future()
        with self._lock:
            self._command = None
            self._estops.append(future)
        self.wake.set()
        return future

    def take_estops(self) -> list[Future[Any]]:
        """The e-stop requests not applied yet (the loop engages the e-stop and resolves them)."""
        with self._lock:
            if not self._estops:
                return []
            pending, self._estops = self._estops, []
        return pending

    # -- control actions --------------------------------------------------------------------------
    def submit(self, action: Action) -> Future[Any]:
        """Queue ``action`` for the loop thread; its result (or exception) lands in the future."""
        future: Future[Any] = Future()
        self._actions.put((action, future))
        self.wake.set()
        return future

    def run_actions(self, between: Callable[[], Any] | None = None) -> int:
        """Run every queued action in the calling (loop) thread; returns how many ran.

        Args:
            between: called before each action (the loop services the e-stop there).
        """
        n = 0
        while True:
            if between is not None:
                between()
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
        """Cancel the actions and e-stop requests still queued (at shutdown)."""
        for future in self.take_estops():
            future.cancel()
        while True:
            try:
                _, future = self._actions.get_nowait()
            except queue.Empty:
                return
            future.cancel()
