"""Helpers of the server tests (no tests here): apps on temporary run folders, waiting for the loop."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings

WAIT = 90.0  # s: generous, the machine is shared (software WebGL loads a page slowly); nothing here measures speed
API_KEY = "test-api-key-0123456789"  # the key of the test servers (at least 16 characters)
STARTUP = 600.0  # s: a cold numba cache compiles for minutes when every worker of the run compiles at once
ROOT = Path(__file__).resolve().parent.parent


@dataclass
class Served:
    """A running ``uvms serve`` process: its URLs, the process, and everything it printed so far."""

    base: str
    viser_port: int
    proc: subprocess.Popen[str]
    output: list[str] = field(default_factory=list)
    drain: threading.Thread | None = None


@contextmanager
def served(
    runs_dir: Path, env: dict[str, str] | None = None, args: tuple[str, ...] = (), ready: bool = True,
    prefix: tuple[str, ...] = (),
) -> Iterator[Served]:  # fmt: skip
    """Start ``uvms serve`` on free loopback ports; stop it (if still running) on exit.

    ``env`` adds environment variables (``UVMS_API_KEY``, ``UVMS_DEADMAN``, ...), ``args`` flags,
    ``prefix`` a command it runs under (``setpriv ...``).
    With ``ready`` it returns once the loop runs (the scene's port is then known too), else as
    soon as the URL is printed (``viser_port`` is then 0).
    """
    import pytest

    environ = {**os.environ, "UVMS_RUNS_DIR": str(runs_dir), "PYTHONUNBUFFERED": "1", **(env or {})}
    cmd = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", "0", "--viser-port", "0"]
    proc = subprocess.Popen(
        [*prefix, *cmd, *args], cwd=ROOT, env=environ, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    base, viser_port, up, seen = None, None, False, []
    end = time.monotonic() + STARTUP
    while not (base is not None and (not ready or (up and viser_port is not None))) and time.monotonic() < end:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        seen.append(line)
        if m := re.search(r"simulator at (http://127\.0\.0\.1:\d+)/", line):
            base = m.group(1)
        if m := re.search(r"3D scene at http://127\.0\.0\.1:(\d+)/", line):
            viser_port = int(m.group(1))
        up = up or "ready, the loop runs" in line
    if not ready and base is not None:
        viser_port = viser_port or 0
    if base is None or viser_port is None:
        proc.kill()
        pytest.fail("uvms serve did not start:\n" + "".join(seen))
    run = Served(base, viser_port, proc, seen)
    # keep reading, or a full pipe would block the server on its next log line
    stdout = proc.stdout
    run.drain = threading.Thread(target=lambda: seen.extend(stdout), daemon=True)
    run.drain.start()
    try:
        yield run
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


class ReadyClient(TestClient):
    """A TestClient whose ``with`` returns once the app's loop runs (the app starts it in the background)."""

    def __enter__(self) -> ReadyClient:
        super().__enter__()
        try:
            wait_for(lambda: self.get("/api/health").json()["status"] != "starting", "the server to start", STARTUP)
            assert self.get("/api/health").json()["status"] == "ok", self.get("/api/health").text
        except BaseException:  # a failed start is stopped too (else its loop process runs on)
            self.__exit__(*sys.exc_info())
            raise
        return self


def make_client(runs_dir: Path, **settings: Any) -> ReadyClient:
    """A TestClient of an app without the viser scene (enter it with ``with`` to run the lifespan).

    It sends the API key as its bearer token, so it may do what a script holding the key may.
    """
    values: dict[str, Any] = {
        "viser": False, "runs_dir": runs_dir, "api_key": API_KEY, "allowed_hosts": ("testserver",),
        "compile_helper": False, **settings,
    }  # fmt: skip
    return ReadyClient(create_app(Settings.from_sources(environ={}, **values)), headers=bearer(API_KEY))


def privileged() -> bool:
    """Whether this machine lets a process take SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit; server.priority)."""
    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


def bearer(credential: str) -> dict[str, str]:
    """The Authorization header carrying ``credential``."""
    return {"Authorization": f"Bearer {credential}"}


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
