"""From loop snapshots to the state payload, and the fan-out of new snapshots to WebSocket subscribers.

The hot path of a pilot's latency. The reader of the loop process's pipe tells
:class:`SnapshotHub` of each new snapshot (one ``call_soon_threadsafe``, nothing polls); each
subscriber sends the *latest* snapshot only (one that is superseded before its turn is never
sent); the JSON of a snapshot is built once however many clients read it, in the loop process
(:class:`StateCache` there; the server forwards its text), from a plain dict by msgspec's
encoder (about ten times pydantic's ``model_dump_json`` on this payload; the pydantic
:class:`~server.models.StateSnapshot` stays the schema, and the tests check the one against
the other). A subscriber's rate is kept by :class:`StreamPacer`: a token bucket that keeps one
message in reserve for the state that first shows something new (a pilot command, the e-stop,
a hold, a pause), which then goes out at once instead of waiting for the next slot.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from typing import Any

import msgspec

from server.loop import RealTimeLoop, Snapshot
from server.loop_process import LoopProcess
from server.models import PublishedState, StateSnapshot
from uvms import telemetry

_ENCODER = msgspec.json.Encoder()


def state_payload(snap: Snapshot, loop: RealTimeLoop | LoopProcess) -> dict[str, Any]:
    """The state API's view of a snapshot, as plain JSON values (the loop statistics are read now).

    Its keys and types are those of :class:`StateSnapshot`: the loop's, and the telemetry's
    (``uvms.telemetry.wire_values``).
    """
    # tick first: the head of the text says which state it is
    out: dict[str, Any] = {"tick": snap.tick, "wall": snap.published - loop.started}
    out.update(telemetry.wire_values(snap.telemetry, snap.workspace))
    out.update(
        command_seq=snap.command_seq,
        command_wall=None if snap.command_arrival is None else snap.command_arrival - loop.started,
        estop=snap.estop,
        paused=snap.paused,
        diverged=snap.diverged,
        reason=snap.reason,
        loop=loop.stats()._asdict(),
    )
    return out


def state_model(snap: Snapshot, loop: RealTimeLoop | LoopProcess) -> PublishedState:
    """The same, checked against the schema (tests; the hot path sends :func:`state_payload`)."""
    return StateSnapshot.model_validate(state_payload(snap, loop))


class StateCache:
    """The JSON text of the latest snapshot, built at most once per snapshot."""

    def __init__(self, loop: RealTimeLoop | LoopProcess) -> None:
        self.loop = loop
        self._lock = threading.Lock()
        self._snap: Snapshot | None = None
        self._text = ""

    def get(self, snap: Snapshot | None = None) -> tuple[Snapshot, str]:
        """(snapshot, its JSON) for ``snap`` (default: the loop's latest)."""
        if snap is None:
            snap = self.loop.snapshot
        if snap.wire:  # encoded by the loop process already
            return snap, snap.wire
        with self._lock:
            if snap is not self._snap:
                self._text = _ENCODER.encode(state_payload(snap, self.loop)).decode()
                self._snap = snap
            return snap, self._text


def news(snap: Snapshot) -> tuple[Any, ...]:
    """What a subscriber must see at once when it changes (a state showing it is never held back)."""
    return (snap.command_seq, snap.estop, snap.paused, snap.diverged, snap.telemetry.hold_reason)


class StreamPacer:
    """A subscriber's rate: at most ``rate`` messages a second on average, bursts of at most three.

    A token bucket of three, refilled at ``rate``. A routine state (nothing new in it) goes out
    only when the bucket is full, so two tokens are always in reserve; a state with news (see
    :func:`news`) needs one token. In steady state routine states go out at ``rate``, and the
    first state showing a new pilot command is sent at once rather than at the next slot. Two in
    reserve, not one: a pilot commanding at the subscriber's own rate (60 Hz) brings news as fast
    as the bucket refills, and with one in reserve the routine states taken between two jittery
    commands left ~40 % of new commands waiting up to 10 ms for a token (``uvms bench server``,
    8 ms period, 10 subscribers); with two, none did.

    Args:
        rate: messages per second [Hz].
        now: the clock's value at creation (tests pass their own clock).
    """

    BURST = 3.0

    def __init__(self, rate: float, now: float | None = None) -> None:
        self.rate = rate
        self.tokens = self.BURST
        self._at = time.perf_counter() if now is None else now

    def _refill(self, now: float) -> None:
        self.tokens = min(self.BURST, self.tokens + (now - self._at) * self.rate)
        self._at = now

    def wait(self, urgent: bool, now: float | None = None) -> float:
        """Seconds until a state may go out (0: now); ``urgent``: it carries news."""
        now = time.perf_counter() if now is None else now
        self._refill(now)
        need = 1.0 if urgent else self.BURST
        return max(0.0, (need - self.tokens) / self.rate)

    def sent(self, now: float | None = None) -> None:
        """Book one message sent now."""
        self._refill(time.perf_counter() if now is None else now)
        self.tokens -= 1.0


class Subscription:
    """One state subscriber's place at the hub: its pacer, and the state it is to send next.

    The hub offers each new snapshot (:meth:`offer`, in the event loop); the subscriber's task
    sleeps in :meth:`next` until a state is due by its pacer, so it wakes at its own rate, not
    at every tick of the loop (500 times a second at a 2 ms period).
    """

    def __init__(self, hub: SnapshotHub, rate: float) -> None:
        self.hub = hub
        self.pacer = StreamPacer(rate)
        self.last: Snapshot | None = None  # the latest state sent
        self.last_news: tuple[Any, ...] | None = None
        self.closed = False
        self._waiter: asyncio.Future[Snapshot | None] | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._due = 0.0  # when the timer fires [perf_counter s]

    def offer(self, snap: Snapshot, snap_news: tuple[Any, ...], now: float) -> None:
        """The loop published ``snap``: hand it over if the subscriber waits and its pacer allows."""
        waiter = self._waiter
        if waiter is None or waiter.done() or snap is self.last:
            return
        delay = self.pacer.wait(snap_news != self.last_news, now)
        if delay > 0.0:
            # not yet: look again when the slot comes (a newer snapshot may come first and be sent)
            if self._timer is None or now + delay < self._due:
                self._cancel_timer()
                self._timer, self._due = self.hub.call_later(delay, self._retry), now + delay
            return
        self._cancel_timer()
        self._waiter = None
        self.last, self.last_news = snap, snap_news
        self.pacer.sent(now)
        waiter.set_result(snap)

    def _retry(self) -> None:
        self._timer = None
        snap = self.hub.loop.snapshot
        self.offer(snap, news(snap), time.perf_counter())

    def _cancel_timer(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    async def next(self) -> Snapshot | None:
        """The next state to send (the latest when it is due); None once the subscription is closed."""
        if self.closed:
            return None
        waiter = self._waiter = asyncio.get_running_loop().create_future()
        self._retry()  # the latest state may be due already
        try:
            return await waiter
        finally:
            self._waiter = None

    def close(self) -> None:
        """End the subscription (the client left): :meth:`next` returns None."""
        self.closed = True
        self._cancel_timer()
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)
        self.hub.unsubscribe(self)


class SnapshotHub:
    """Offers every new snapshot of the loop to the state subscribers (pushed, not polled).

    The loop process's reader thread calls :meth:`published`, which hands over to the event loop
    with one ``call_soon_threadsafe`` (only while someone subscribes, and at most one pending).
    There the snapshot's :func:`news` is computed once and each subscription decides by its
    pacer whether its task is woken with it.
    """

    def __init__(self, loop: RealTimeLoop | LoopProcess) -> None:
        self.loop = loop
        self._aio: asyncio.AbstractEventLoop | None = None
        self._subs: list[Subscription] = []
        self._scheduled = False

    def start(self) -> None:
        """Start listening (call from the event loop)."""
        self._aio = asyncio.get_running_loop()
        self.loop.on_publish(self.published)

    async def stop(self) -> None:
        """Stop offering snapshots; every subscription is closed."""
        self._aio = None
        for sub in list(self._subs):
            sub.close()

    def subscribe(self, rate: float) -> Subscription:
        """A new subscriber of at most ``rate`` states a second (call from the event loop)."""
        sub = Subscription(self, rate)
        self._subs.append(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        """Forget a subscription (its :meth:`Subscription.close` calls this)."""
        if sub in self._subs:
            self._subs.remove(sub)

    def call_later(self, delay: float, callback: Callable[[], None]) -> asyncio.TimerHandle | None:
        """Run ``callback`` in the event loop after ``delay`` seconds (None once stopped)."""
        return None if self._aio is None else self._aio.call_later(delay, callback)

    def published(self) -> None:
        """A new snapshot is out (called in the reader thread of the loop process's pipe)."""
        aio = self._aio
        if aio is None or not self._subs or self._scheduled:
            return
        self._scheduled = True
        try:
            aio.call_soon_threadsafe(self._offer)
        except RuntimeError:  # the event loop is closing
            self._scheduled = False

    def _offer(self) -> None:
        self._scheduled = False
        snap = self.loop.snapshot
        snap_news, now = news(snap), time.perf_counter()
        for sub in self._subs:
            sub.offer(snap, snap_news, now)
