"""Helpers of the server tests (no tests here): apps on temporary run folders, waiting for the loop."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings

WAIT = 30.0  # s: generous, the machine is shared; nothing here measures speed


def make_client(runs_dir: Path, **settings: Any) -> TestClient:
    """A TestClient of an app without the viser scene (enter it with ``with`` to run the lifespan)."""
    values: dict[str, Any] = {"viser": False, "runs_dir": runs_dir, **settings}
    return TestClient(create_app(Settings.from_sources(environ={}, **values)))


def wait_for(predicate: Callable[[], Any], what: str, timeout: float = WAIT) -> Any:
    """Poll ``predicate`` until it returns something truthy; fail naming ``what``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def state(client: TestClient) -> dict[str, Any]:
    """GET /api/state, checked."""
    r = client.get("/api/state")
    assert r.status_code == 200, r.text
    return r.json()


def claim(client: TestClient, pilot: str = "pilot", force: bool = True) -> str:
    """The lease token (taking it over if needed)."""
    r = client.post("/api/teleop/claim", json={"pilot": pilot, "force": force})
    assert r.status_code == 200, r.text
    return r.json()["token"]
