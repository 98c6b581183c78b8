"""Who may do what: the lease token, the API key, and the policy the routes and the viser panel share.

Credentials travel as ``Authorization: Bearer <lease token or API key>``. The policy:

* reading (state, settings, runs, the lease) is open;
* engaging the e-stop is open to anyone; releasing it is the pilot's (the lease holder's token);
* changing the simulation (pause, resume, step, reset, speed, current, settings) and starting or
  deleting runs takes the lease holder's token or the API key;
* claiming a free lease is open when the server has no API key (loopback only), and takes the key
  when it has one; a forced takeover always takes the key.

Refusals are 401 when no credential came, 403 when it is the wrong one.
"""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, HTTPException, Request, Security
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from server.lease import LeaseError
from server.models import ErrorResponse
from server.services import Services, services

bearer = HTTPBearer(
    auto_error=False,
    scheme_name="bearer",
    description="the lease token from POST /api/teleop/claim, or the server's API key (--api-key / UVMS_API_KEY)",
)
Credential = Annotated[HTTPAuthorizationCredentials | None, Security(bearer)]
REFUSALS: dict[int | str, dict[str, object]] = {401: {"model": ErrorResponse}, 403: {"model": ErrorResponse}}


class AccessError(Exception):
    """A refusal by the policy; ``status`` is 401 (no credential) or 403 (the wrong one)."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def http_error(exc: AccessError) -> HTTPException:
    """The HTTP answer of a refusal (401 carries ``WWW-Authenticate: Bearer``)."""
    headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else None
    return HTTPException(
        exc.status, detail=[{"loc": ["header", "authorization"], "msg": str(exc), "type": "refused"}], headers=headers
    )


def presented(creds: HTTPAuthorizationCredentials | None) -> str | None:
    """The bearer value sent, or None."""
    return creds.credentials if creds is not None and creds.credentials else None


def is_api_key(svc: Services, value: str | None) -> bool:
    """``value`` is the server's API key (constant-time comparison)."""
    key = svc.settings.api_key
    return key is not None and value is not None and secrets.compare_digest(value.encode(), key.encode())


def check_control(svc: Services, value: str | None, what: str = "this request changes the simulation") -> None:
    """The lease holder's token or the API key.

    Raises:
        AccessError: 401 without a credential, 403 with another one.
    """
    if value is None:
        raise AccessError(
            401, f"{what}: send Authorization: Bearer <the lease token from POST /api/teleop/claim, or the API key>"
        )
    if is_api_key(svc, value):
        return
    try:
        svc.lease.check(value)
    except LeaseError as exc:
        raise AccessError(403, f"{what}: {exc}") from None


def check_pilot(svc: Services, value: str | None, what: str) -> None:
    """The lease holder's token (the API key is not enough: only the pilot may do ``what``).

    Raises:
        AccessError: 401 without a credential, 403 with another one.
    """
    if value is None:
        raise AccessError(401, f"{what}: only the pilot may, send Authorization: Bearer <lease token>")
    try:
        svc.lease.check(value)
    except LeaseError as exc:
        raise AccessError(403, f"{what}: only the pilot (the lease holder) may; {exc}") from None


def check_claim(svc: Services, value: str | None, force: bool) -> None:
    """Claiming: open on a server without a key unless forced; otherwise the API key.

    Raises:
        AccessError: 401 without a credential, 403 with another one.
    """
    key = svc.settings.api_key
    if key is None and not force:
        return
    why = "a forced takeover" if force else "claiming the lease on this server"
    if key is None:
        raise AccessError(
            401 if value is None else 403,
            f"{why} needs the API key, and this server has none (start it with --api-key); "
            f"an idle lease expires after {svc.lease.idle:g} s",
        )
    if value is None:
        raise AccessError(401, f"{why} needs the API key: send Authorization: Bearer <API key>")
    if not is_api_key(svc, value):
        raise AccessError(403, f"{why} needs the API key; the credential sent is not it")


def require_control(request: Request, creds: Credential) -> None:
    """FastAPI dependency: :func:`check_control` on the bearer token."""
    try:
        check_control(services(request), presented(creds))
    except AccessError as exc:
        raise http_error(exc) from None


Control = Depends(require_control)
