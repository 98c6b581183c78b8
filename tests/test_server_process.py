"""`uvms serve` as a real process on free loopback ports, driven over HTTP and WebSocket."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parent.parent
STARTUP = 180.0  # s: a cold numba cache compiles for a while on a busy machine


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple]:
    env = {**os.environ, "UVMS_RUNS_DIR": str(tmp_path_factory.mktemp("runs")), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvms.cli", "serve", "--host", "127.0.0.1", "--port", "0", "--viser-port", "0"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    base, viser_port, seen = None, None, []
    end = time.monotonic() + STARTUP
    while (base is None or viser_port is None) and time.monotonic() < end:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        seen.append(line)
        if m := re.search(r"simulator at (http://127\.0\.0\.1:\d+)/", line):
            base = m.group(1)
        if m := re.search(r"3D scene at http://127\.0\.0\.1:(\d+)/", line):
            viser_port = int(m.group(1))
    if base is None or viser_port is None:
        proc.kill()
        pytest.fail("uvms serve did not start:\n" + "".join(seen))
    # keep reading, or a full pipe would block the server on its next log line
    drain = threading.Thread(target=lambda: seen.extend(proc.stdout), daemon=True)
    drain.start()
    yield base, viser_port, proc, seen, drain
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def test_serve_drives_over_http_and_websocket(server: tuple) -> None:
    base, viser_port = server[:2]
    http = httpx.Client(base_url=base, timeout=30.0)
    assert http.get("/api/health").json()["loop_alive"] is True
    assert "/docs" in http.get("/").text
    assert http.get("/docs").status_code == 200
    assert httpx.get(f"http://127.0.0.1:{viser_port}/", timeout=30.0).status_code == 200
    token = http.post("/api/teleop/claim", json={"pilot": "test"}).json()["token"]
    ws_base = base.replace("http://", "ws://")
    with connect(f"{ws_base}/api/teleop/ws?token={token}") as pilot, connect(f"{ws_base}/api/state/ws?rate=60") as sub:
        for seq in range(1, 4):
            pilot.send(json.dumps({"twist": [0.0, 0.0, 0.1, 0.0, 0.0, 0.0], "frame": "world", "seq": seq}))
            assert json.loads(pilot.recv(timeout=30))["seq"] == seq
        end = time.monotonic() + 30
        while time.monotonic() < end:
            s = json.loads(sub.recv(timeout=30))
            if s["command_seq"] == 3:
                break
        assert s["command_seq"] == 3 and any(s["command"])
    r = http.post("/api/teleop/command", json={"token": token, "twist": [float("1e9")] + [0] * 5})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "twist"]


def test_serve_stops_cleanly_on_interrupt(server: tuple) -> None:
    _, _, proc, seen, drain = server
    proc.send_signal(signal.SIGINT)
    # uvicorn shuts the app down (lifespan exit), then re-raises the interrupt: the shell's 130
    assert proc.wait(timeout=60) in (0, 130)
    drain.join(10)
    output = "".join(seen)
    assert "Traceback" not in output, output
