"""`uvms serve` as a real process on free loopback ports, driven over HTTP and WebSocket."""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import os
import signal
import sys
import time
from collections.abc import Iterator

import httpx
import pytest
from test_server_helpers import Served, bearer, privileged, served
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from server.bench import _server_tree


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with served(tmp_path_factory.mktemp("runs")) as run:
        yield run


def test_serve_drives_over_http_and_websocket(server: Served) -> None:
    base, viser_port = server.base, server.viser_port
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
    assert http.post("/api/teleop/release", json={"token": token}).status_code == 200


VISER_PROTOCOL = Subprotocol(f"viser-v{importlib.metadata.version('viser')}")  # what viser's page sends


def _libraries(pid: int) -> set[str]:
    """The shared libraries a process has mapped (Linux: /proc/<pid>/maps)."""
    with open(f"/proc/{pid}/maps") as maps:
        return {line.split()[-1] for line in maps if ".so" in line}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/<pid>/maps")
def test_the_servers_process_runs_no_kernel_and_no_pinocchio(server: Served) -> None:
    """The simulation's compiled parts live in the loop process; the server's holds views of its
    model and W_s (server.views). Flown and viewed as a pilot would, it still maps neither numba's
    LLVM nor pinocchio (which cost it 175 MB and a second of its start, and a first-use stall of
    its event loop while a kernel loaded)."""
    http = httpx.Client(base_url=server.base, timeout=30.0)
    token = http.post("/api/teleop/claim", json={"pilot": "test"}).json()["token"]
    pilot = {"Authorization": f"Bearer {token}"}
    ws_base = server.base.replace("http://", "ws://")
    # a browser on the 3D scene (it draws only for one), the pilot flying, settings changed
    with (
        connect(f"ws://127.0.0.1:{server.viser_port}/", subprotocols=[VISER_PROTOCOL]) as viewer,
        connect(f"{ws_base}/api/teleop/ws?token={token}") as ws,
    ):
        for seq in range(1, 40):
            ws.send(
                json.dumps({"twist": [0.1, 0, 0, 0, 0, 0.2], "frame": "tool", "seq": seq, "sent": time.perf_counter()})
            )
            assert json.loads(ws.recv(timeout=30))["seq"] == seq
            with contextlib.suppress(TimeoutError):
                viewer.recv(timeout=0.02)  # the scene's frames
        assert http.get("/api/state").status_code == 200
        patch = {"vehicle_events": {"wi_radius": 0.2}, "smc": {"Kd": [50.0] * 12}}
        assert http.patch("/api/control/settings", json=patch, headers=pilot).status_code == 200
        assert (
            http.patch("/api/control/settings", json={"vehicle_events": {"wi_radius": 0.9}}, headers=pilot).status_code
            == 422
        )
        assert http.get("/api/control/settings/ranges").status_code == 200
    assert http.post("/api/control/settings/defaults", headers=pilot).status_code == 200
    http.post("/api/teleop/release", headers=pilot)
    mapped = _libraries(server.proc.pid)
    assert not [lib for lib in mapped if "llvmlite" in lib or "/numba/" in lib or "pinocchio" in lib], mapped
    assert any("/numpy/" in lib for lib in mapped)  # the test sees the libraries it looks for
    # nor does the loop process map pinocchio: its period, settings and hard stops need none
    (loop,) = [pid for pid, role in _server_tree(server.proc.pid).items() if role == "loop process"]
    in_loop = _libraries(loop)
    assert any("llvmlite" in lib for lib in in_loop), in_loop  # it runs the kernels
    assert not [lib for lib in in_loop if "pinocchio" in lib], in_loop


def _policies(pid: int) -> set[int]:
    """The scheduling policies of a process's threads (Linux)."""
    return {os.sched_getscheduler(int(tid)) for tid in os.listdir(f"/proc/{pid}/task")}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO and /proc are Linux's")
def test_serve_runs_its_loop_and_itself_at_a_real_time_priority_unless_faster(server: Served) -> None:
    http = httpx.Client(base_url=server.base, timeout=30.0)
    (loop,) = [pid for pid, role in _server_tree(server.proc.pid).items() if role == "loop process"]
    said = http.get("/api/health").json()["priority"]
    if not privileged():
        assert said.startswith("loop process normal; realtime refused") and "; server normal; realtime refused" in said
        return
    assert said == "loop process realtime (SCHED_FIFO 10); server realtime (SCHED_FIFO 10)"
    assert "scheduling priority: loop process realtime (SCHED_FIFO 10); this process realtime" in "".join(server.output)
    assert _policies(loop) == _policies(server.proc.pid) == {os.SCHED_FIFO}
    pilot = bearer(http.post("/api/teleop/claim", json={"pilot": "test"}).json()["token"])
    try:
        # faster than real time the loop may never sleep: it yields the priority, and takes it back at 1
        for factor, policy, words in (("max", os.SCHED_OTHER, "normal"), (4.0, os.SCHED_OTHER, "normal"),
                                      (1.0, os.SCHED_FIFO, "realtime (SCHED_FIFO 10)")):  # fmt: skip
            assert http.put("/api/sim/speed", json={"factor": factor}, headers=pilot).status_code == 200
            assert _policies(loop) == {policy}, factor
            assert http.get("/api/health").json()["priority"].startswith(f"loop process {words}; server realtime")
    finally:
        http.put("/api/sim/speed", json={"factor": 1.0}, headers=pilot)
        http.post("/api/teleop/release", headers=pilot)


def test_serve_stops_cleanly_on_interrupt(server: Served) -> None:
    proc, seen, drain = server.proc, server.output, server.drain
    assert drain is not None
    proc.send_signal(signal.SIGINT)
    # uvicorn shuts the app down (lifespan exit), then re-raises the interrupt: the shell's 130
    assert proc.wait(timeout=60) in (0, 130)
    drain.join(10)
    output = "".join(seen)
    assert "Traceback" not in output, output
