"""The pilot's lease: one holder at a time, identified by an unguessable token.

Only the holder's commands reach the loop. A forced claim takes the lease over; the previous
holder's token is remembered as *revoked* (with who took over), so its next command is told why
instead of being refused as unknown, and its teleop WebSockets are notified and closed.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable

REVOKED_KEPT = 32  # revoked tokens remembered, so late commands get a reason

Listener = Callable[[str], None]


class LeaseError(Exception):
    """A lease operation was refused; ``status`` is the HTTP status that says why."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


class Lease:
    """Who may drive the vehicle."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._token: str | None = None
        self._pilot: str | None = None
        self._since = 0.0
        self._revoked: OrderedDict[str, str] = OrderedDict()
        self._listeners: dict[str, list[Listener]] = {}

    def claim(self, pilot: str, force: bool = False) -> tuple[str, str | None]:
        """Take the lease; returns (token, the pilot displaced or None).

        Raises:
            LeaseError: 409 if someone holds it and ``force`` is not set.
        """
        with self._lock:
            previous, displaced = self._token, self._pilot
            if previous is not None and not force:
                raise LeaseError(409, f"the lease is held by {displaced!r}; claim with force=true to take it over")
            listeners: list[Listener] = []
            if previous is not None:
                self._remember_revoked(previous, f"the lease was taken over by {pilot!r}")
                listeners = self._listeners.pop(previous, [])
            self._token = secrets.token_urlsafe(24)
            self._pilot = pilot
            self._since = time.monotonic()
            token = self._token
        for notify in listeners:  # outside the lock: a listener may call back into the lease
            notify(f"the lease was taken over by {pilot!r}")
        return token, displaced if previous is not None else None

    def release(self, token: str) -> None:
        """Give the lease back.

        Raises:
            LeaseError: the token is not the holder's.
        """
        with self._lock:
            self._check(token)
            self._remember_revoked(token, "the lease was released")
            self._listeners.pop(token, None)
            self._token = self._pilot = None

    def check(self, token: str | None) -> None:
        """Whether ``token`` holds the lease.

        Raises:
            LeaseError: 409 if it was revoked (the message says by whom), 403 if unknown.
        """
        with self._lock:
            self._check(token)

    def status(self) -> tuple[str | None, float | None]:
        """(holder's pilot label, seconds held), or (None, None) when free."""
        with self._lock:
            if self._token is None:
                return None, None
            return self._pilot, time.monotonic() - self._since

    def listen(self, token: str, notify: Listener) -> Callable[[], None]:
        """Call ``notify(reason)`` when ``token`` loses the lease by takeover; returns the unsubscriber.

        Raises:
            LeaseError: the token does not hold the lease.
        """
        with self._lock:
            self._check(token)
            self._listeners.setdefault(token, []).append(notify)

        def unsubscribe() -> None:
            with self._lock:
                listeners = self._listeners.get(token, [])
                if notify in listeners:
                    listeners.remove(notify)

        return unsubscribe

    def _check(self, token: str | None) -> None:
        if token is not None and self._token is not None and secrets.compare_digest(token, self._token):
            return
        if token is not None and token in self._revoked:
            raise LeaseError(409, f"token: no longer valid, {self._revoked[token]}")
        raise LeaseError(403, "token: not the lease holder's; claim the lease with POST /api/teleop/claim")

    def _remember_revoked(self, token: str, reason: str) -> None:
        self._revoked[token] = reason
        while len(self._revoked) > REVOKED_KEPT:
            self._revoked.popitem(last=False)
