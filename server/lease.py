"""The pilot's lease: one holder at a time, identified by an unguessable token.

Only the holder's commands reach the loop. A forced claim takes the lease over; the previous
holder's token is remembered as *revoked* (with the reason), so its next request is told why
instead of being refused as unknown, and its teleop WebSockets are notified and closed.

An idle lease expires: when no command came and no teleop WebSocket was open for ``idle``
seconds, the lease is free again (a console whose tab died does not keep it for good). Expiry
is checked on every use of the lease, so no timer thread is needed.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

REVOKED_KEPT = 32  # revoked tokens remembered, so late commands get a reason

Listener = Callable[[str], None]


class LeaseError(Exception):
    """A lease operation was refused; ``status`` is the HTTP status that says why."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True, slots=True)
class LeaseView:
    """The lease as one caller sees it.

    Attributes:
        pilot: the holder's label, or None when free.
        held_for: seconds since it was granted.
        idle_for: seconds since its last command (or since its last teleop socket closed).
        expires_in: seconds left before an idle expiry; None while a teleop socket is open.
        yours: the caller's token holds it (None: the caller sent no token).
        revoked: why the caller's token no longer holds it ('' if it does or never did).
    """

    pilot: str | None
    held_for: float | None
    idle_for: float | None
    expires_in: float | None
    yours: bool | None
    revoked: str


class Lease:
    """Who may drive the vehicle.

    Args:
        idle: seconds without a command and without a teleop socket after which the lease expires.
    """

    def __init__(self, idle: float = 30.0) -> None:
        self.idle = idle
        self._lock = threading.Lock()
        self._token: str | None = None
        self._pilot: str | None = None
        self._since = 0.0
        self._active = 0.0  # monotonic time of the last command, claim or socket close
        self._sockets = 0  # teleop WebSockets open with the current token
        self._revoked: OrderedDict[str, str] = OrderedDict()
        self._listeners: dict[str, list[Listener]] = {}

    def claim(self, pilot: str, force: bool = False) -> tuple[str, str | None]:
        """Take the lease; returns (token, the pilot displaced or None).

        Raises:
            LeaseError: 409 if someone holds it and ``force`` is not set.
        """
        with self._lock:
            self._expire()
            previous, displaced = self._token, self._pilot
            if previous is not None and not force:
                raise LeaseError(
                    409,
                    f"the lease is held by {displaced!r}; it expires after {self.idle:g} s without a command "
                    "and without a teleop socket, or claim with force=true and the API key to take it over",
                )
            listeners: list[Listener] = []
            if previous is not None:
                listeners = self._revoke(previous, f"the lease was taken over by {pilot!r}")
            self._token = secrets.token_urlsafe(24)
            self._pilot = pilot
            self._since = self._active = time.monotonic()
            self._sockets = 0
            token = self._token
        for notify in listeners:  # outside the lock: a listener may call back into the lease
            notify(f"the lease was taken over by {pilot!r}")
        return token, displaced if previous is not None else None

    def release(self, token: str | None) -> None:
        """Give the lease back.

        Raises:
            LeaseError: the token is not the holder's.
        """
        with self._lock:
            self._check(token)
            assert token is not None
            self._revoke(token, "the lease was released")

    def check(self, token: str | None) -> None:
        """Whether ``token`` holds the lease.

        Raises:
            LeaseError: 403, saying why (revoked, expired, or unknown).
        """
        with self._lock:
            self._check(token)

    def holds(self, token: str | None) -> bool:
        """``token`` is the holder's (no exception, for policy checks)."""
        try:
            self.check(token)
        except LeaseError:
            return False
        return True

    def touch(self, token: str | None) -> None:
        """A command of the holder arrived: the lease is not idle.

        Raises:
            LeaseError: the token is not the holder's.
        """
        with self._lock:
            self._check(token)
            self._active = time.monotonic()

    def status(self, token: str | None = None) -> LeaseView:
        """The lease as seen by the holder of ``token`` (or by anyone, without one)."""
        with self._lock:
            self._expire()
            now = time.monotonic()
            held = self._token is not None
            yours = None if token is None else held and _same(token, self._token)
            idle_for = now - self._active if held else None
            expires_in = None
            if held and self._sockets == 0:
                expires_in = max(0.0, self.idle - (now - self._active))
            return LeaseView(
                pilot=self._pilot,
                held_for=now - self._since if held else None,
                idle_for=idle_for,
                expires_in=expires_in,
                yours=yours,
                revoked=self._revoked.get(token, "") if token is not None and not yours else "",
            )

    def attach(self, token: str, notify: Listener) -> Callable[[], None]:
        """A teleop socket opened with ``token``: the lease does not expire while it is open.

        ``notify(reason)`` is called if the lease is taken over meanwhile. Returns the detacher,
        to call when the socket closes (the idle time counts from then).

        Raises:
            LeaseError: the token does not hold the lease.
        """
        with self._lock:
            self._check(token)
            self._listeners.setdefault(token, []).append(notify)
            self._sockets += 1

        def detach() -> None:
            with self._lock:
                listeners = self._listeners.get(token)
                if listeners is not None and notify in listeners:
                    listeners.remove(notify)
                    if self._token is not None and _same(token, self._token):
                        self._sockets = max(0, self._sockets - 1)
                        self._active = time.monotonic()

        return detach

    # -- under the lock ---------------------------------------------------------------------------
    def _check(self, token: str | None) -> None:
        self._expire()
        if token is not None and self._token is not None and _same(token, self._token):
            return
        if token is not None and token in self._revoked:
            raise LeaseError(403, f"token: no longer valid, {self._revoked[token]}")
        raise LeaseError(403, "token: not the lease holder's; claim the lease with POST /api/teleop/claim")

    def _expire(self) -> None:
        if self._token is None or self._sockets > 0:
            return
        if time.monotonic() - self._active > self.idle:
            self._revoke(self._token, f"the lease expired after {self.idle:g} s without a command or teleop socket")

    def _revoke(self, token: str, reason: str) -> list[Listener]:
        """Forget ``token`` as the holder's, remembering why; returns its listeners to notify."""
        self._revoked[token] = reason
        while len(self._revoked) > REVOKED_KEPT:
            self._revoked.popitem(last=False)
        if self._token is not None and _same(token, self._token):
            self._token = self._pilot = None
            self._sockets = 0
        return self._listeners.pop(token, [])


def _same(a: str | None, b: str | None) -> bool:
    """Constant-time equality of two tokens (any text: compared as UTF-8 bytes)."""
    if a is None or b is None:
        return False
    return secrets.compare_digest(a.encode("utf-8", "surrogatepass"), b.encode("utf-8", "surrogatepass"))
