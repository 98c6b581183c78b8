"""Issue 11: the e-stop and the pilot are authoritative, nobody else gets in.

Against `uvms serve` as a real process on a loopback port, driven as a user and as an attacker on
the same machine would. Bounds are in ticks and sim time where possible; the wall-time bounds are
generous (a loaded 2-core machine), far below what the defects measured.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx
import numpy as np
import pytest
from test_server_helpers import API_KEY, Served, bearer, served, wait_for
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from server.settings import Settings

LEASE_IDLE = 2.0  # s: short, so that the expiry is seen quickly
DEADMAN = Settings.model_fields["deadman"].default  # s


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    env = {"UVMS_API_KEY": API_KEY, "UVMS_LEASE_IDLE": str(LEASE_IDLE)}
    with served(tmp_path_factory.mktemp("runs"), env=env) as run:
        yield run


@pytest.fixture
def http(server: Served) -> Iterator[httpx.Client]:
    """A script holding the API key; the simulation put back to its start after each test."""
    with httpx.Client(base_url=server.base, timeout=60.0, headers=bearer(API_KEY)) as c:
        yield c
        pilot = claim(c, force=True)
        c.post("/api/teleop/estop", json={"engaged": False}, headers=bearer(pilot))
        c.post("/api/teleop/release", headers=bearer(pilot))
        c.put("/api/sim/speed", json={"factor": 1.0})
        c.post("/api/control/settings/defaults")
        c.post("/api/sim/reset")
        c.post("/api/sim/resume")


def claim(c: httpx.Client, force: bool = False) -> str:
    r = c.post("/api/teleop/claim", json={"pilot": "test", "force": force})
    assert r.status_code == 200, r.text
    return r.json()["token"]


def state(c: httpx.Client) -> dict[str, Any]:
    r = c.get("/api/state")
    assert r.status_code == 200, r.text
    return r.json()


def ws_url(server: Served, path: str) -> str:
    return server.base.replace("http://", "ws://") + path


# -- item 1: a burst of queued commands cannot outlive the deadman --------------------------------
def test_a_burst_of_queued_commands_stops_within_the_deadman(server: Served, http: httpx.Client) -> None:
    token = claim(http, force=True)
    start = state(http)
    acks: list[dict[str, Any]] = []
    message = json.dumps({"twist": [0.3, 0, 0, 0, 0, 0], "frame": "world"})
    with connect(ws_url(server, f"/api/teleop/ws?token={token}")) as ws:

        def read() -> None:
            try:
                for text in ws:
                    acks.append(json.loads(text))
            except ConnectionClosed:
                pass

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        t0 = time.perf_counter()
        for _ in range(20_000):
            ws.send(message)
        sent = time.perf_counter() - t0
        last, t_last = state(http), time.perf_counter()  # just after the last send
        stopped = wait_for(lambda: None if any((s := state(http))["command"]) else s, "the command to stop")
        lasted = time.perf_counter() - t_last
        assert not any(state(http)["command"])
    # the deadman is 0.3 s: the command ends about that long after the last message was received
    # (here ~0.45 s wall, ~0.1 m; before the fix 4.6 s wall, 1.5 s sim, 0.45 m on this machine). In
    # simulated time: the wall time also counts how busy the machine is (the replayed backlog the
    # fix ended is caught by the acknowledgements below, whatever the machine's speed)
    moved_after = np.linalg.norm(np.subtract(stopped["ee_position"], last["ee_position"]))
    assert stopped["t"] - last["t"] < 1.0, (sent, stopped["t"] - last["t"], lasted)
    assert moved_after < 0.25, moved_after
    assert len(acks) < 20_000 and any(a.get("coalesced", 0) > 0 for a in acks)  # coalesced, not replayed
    moved = np.linalg.norm(np.subtract(stopped["ee_position"], start["ee_position"]))
    assert moved < 0.3 * (stopped["t"] - start["t"]) + 0.05


def test_a_command_queued_past_the_deadman_while_the_server_stalled_is_dropped(
    server: Served, http: httpx.Client
) -> None:
    """The server's process stalls (here stopped by SIGSTOP; in the field a swap storm or a debugger)
    with the pilot's last command queued in its socket; the loop, in its own process, stops the
    UVMS at the deadman meanwhile. When the server goes on, that command is older than the deadman
    by its send time and must not set the UVMS moving again (before the fix it did, for 0.3 s)."""
    token = claim(http, force=True)
    move, zero = [0.3, 0, 0, 0, 0, 0], [0.0] * 6

    def frame(twist: list[float], seq: int) -> str:
        return json.dumps({"twist": twist, "frame": "world", "seq": seq, "sent": time.perf_counter()})

    with connect(ws_url(server, f"/api/teleop/ws?token={token}")) as ws:
        for seq in range(1, 11):  # stamped and answered at once: the server learns this clock
            ws.send(frame(move if seq < 10 else zero, seq))
            assert json.loads(ws.recv(timeout=30))["stale"] is False
            time.sleep(0.01)
        server.proc.send_signal(signal.SIGSTOP)
        try:
            ws.send(frame(move, 11))
            time.sleep(3 * DEADMAN)
        finally:
            server.proc.send_signal(signal.SIGCONT)
        ack = json.loads(ws.recv(timeout=30))
        assert ack["seq"] == 11 and ack["stale"] is True, ack
        for _ in range(10):  # the deadman's span: nothing moves
            s = state(http)
            assert not any(s["command"]) and s["command_seq"] != 11, s
            time.sleep(DEADMAN / 5)
        # the next fresh command is applied as ever
        ws.send(frame(move, 12))
        assert json.loads(ws.recv(timeout=30))["stale"] is False
        wait_for(lambda: state(http)["command_seq"] == 12 or None, "the fresh command to be applied")


# -- item 3: the e-stop overtakes queued actions ---------------------------------------------------
def test_estop_takes_effect_at_the_next_tick_whatever_is_queued(http: httpx.Client) -> None:
    token = claim(http, force=True)
    pilot = bearer(token)
    assert http.post("/api/sim/pause", headers=pilot).status_code == 200
    http.post("/api/teleop/command", json={"twist": [0.3, 0, 0, 0, 0, 0], "frame": "world"}, headers=pilot)
    t0 = state(http)["t"]
    with ThreadPoolExecutor(10) as pool:
        steps = [pool.submit(http.post, "/api/sim/step", json={"count": 1000}, headers=pilot) for _ in range(10)]
        wait_for(lambda: state(http)["t"] > t0 + 0.1, "the steps to run")
        before = state(http)
        t_request = time.perf_counter()
        r = httpx.post(http.base_url.join("/api/teleop/estop"), json={}, timeout=60.0)  # no credential: anyone
        answered = time.perf_counter() - t_request
        assert r.status_code == 200 and r.json()["engaged"] is True, r.text
        held = state(http)
        assert held["estop"] is True and not any(held["command"])
        # in effect at once, ahead of the queue: the queued steps ran on after it (below), and it landed
        # within the next two queued steps of 1000 ticks (the issue: after all 10 of them, 4.2 s). The
        # ticks that go by are the server's reply time times the loop's rate, which is as fast as it
        # can: alone 119-145 ticks here, once 1385 in CI beside the other test worker
        assert r.json()["tick"] - before["tick"] < 2000, (r.json()["tick"], before["tick"])
        assert answered < 2.0, answered
        for f in steps:
            assert f.result().status_code == 200
    end = state(http)
    assert end["estop"] is True and end["t"] > held["t"] + 5.0  # the queued steps ran on, held
    # a controlled stop from the measured state, then a hold: the twist ignored, the plant at rest,
    # the commanded pose where the arm stands (the pilot resumes from there)
    assert not any(end["command"]) and end["hold_reason"] == "e-stop"
    assert max(map(abs, end["zeta"][6:12])) < 0.05 and np.linalg.norm(end["zeta"][0:3]) < 0.05, end["zeta"]
    assert np.allclose(end["ee_position_desired"], end["ee_position"], atol=1e-9)
    assert np.allclose(abs(np.dot(end["ee_quaternion_desired"], end["ee_quaternion"])), 1.0, atol=1e-9)


# -- item 4: only the lease holder (or the key) steers; anyone may engage the e-stop ---------------
CHANGES = [
    ("POST", "/api/sim/pause", None),
    ("POST", "/api/sim/resume", None),
    ("POST", "/api/sim/step", {"count": 1}),
    ("POST", "/api/sim/reset", None),
    ("PUT", "/api/sim/speed", {"factor": 2.0}),
    ("PUT", "/api/environment/current", {"velocity": [0.0, 0.0, 0.0]}),
    ("PATCH", "/api/control/settings", {"smc": {"lambda": 5.0}}),
    ("POST", "/api/control/settings/defaults", None),
    ("POST", "/api/runs", {"scenario": "thesis-4.2-smc", "overrides": {"duration": 0.1}}),
    ("DELETE", "/api/runs/" + "0" * 32, None),
    ("POST", "/api/teleop/claim", {"force": True}),
    ("POST", "/api/teleop/estop", {"engaged": False}),
    ("POST", "/api/teleop/command", {"twist": [0.1, 0, 0, 0, 0, 0]}),
]


@pytest.mark.parametrize(("method", "path", "body"), CHANGES)
def test_changes_need_a_credential(server: Served, method: str, path: str, body: Any) -> None:
    with httpx.Client(base_url=server.base, timeout=60.0) as anyone:
        r = anyone.request(method, path, json=body)
        assert r.status_code == 401, r.text
        assert r.headers["www-authenticate"] == "Bearer" and r.json()["detail"][0]["loc"] == ["header", "authorization"]
        r = anyone.request(method, path, json=body, headers=bearer("not-the-token-nor-the-key"))
        assert r.status_code == 403, r.text


def test_the_holder_or_the_key_steers_and_only_the_pilot_releases_the_estop(http: httpx.Client) -> None:
    token = claim(http, force=True)
    anyone = httpx.Client(base_url=http.base_url, timeout=60.0)
    assert anyone.post("/api/sim/pause", headers=bearer(token)).status_code == 200  # the holder
    assert http.post("/api/sim/resume").status_code == 200  # the key
    assert anyone.post("/api/teleop/estop").json()["engaged"] is True  # anyone engages, no body needed
    r = http.post("/api/teleop/estop", json={"engaged": False})  # the key is not the pilot
    assert r.status_code == 403 and "pilot" in r.json()["detail"][0]["msg"]
    assert anyone.post("/api/teleop/estop", json={"engaged": False}, headers=bearer(token)).json()["engaged"] is False
    other = claim(http, force=True)  # a takeover with the key
    r = anyone.post("/api/sim/pause", headers=bearer(token))
    assert r.status_code == 403 and "taken over" in r.json()["detail"][0]["msg"]
    assert anyone.get("/api/teleop/lease", headers=bearer(other)).json()["yours"] is True
    assert anyone.post("/api/teleop/claim").status_code == 401  # this server has a key: claims need it


def test_foreign_pages_and_hosts_are_refused(server: Served, http: httpx.Client) -> None:
    token = claim(http, force=True)
    http.post("/api/sim/pause")
    http.post("/api/sim/step", json={"count": 10})
    t = state(http)["t"]
    evil = {"Origin": "http://evil.example", "content-type": "text/plain"}
    # the attack, even with a stolen token: the origin is checked first
    r = httpx.post(server.base + "/api/sim/reset", headers={**evil, **bearer(token)}, timeout=60.0)
    assert r.status_code == 403 and r.json()["detail"][0]["loc"] == ["header", "origin"], r.text
    r = httpx.post(server.base + "/api/sim/reset", headers={"content-type": "text/plain", **bearer(token)})
    assert r.status_code == 415, r.text
    r = httpx.post(server.base + "/api/teleop/estop", headers={"Origin": "http://evil.example"})
    assert r.status_code == 403  # not even the e-stop: a page elsewhere must not toggle it
    assert state(http)["t"] == t  # nothing was reset
    same = {"Origin": server.base, **bearer(token)}
    assert httpx.post(server.base + "/api/sim/reset", headers=same, timeout=60.0).status_code == 200
    for path in ("/", "/api/state"):  # DNS rebinding: a name that resolves here but is not ours
        r = httpx.get(server.base + path, headers={"Host": "evil.example"}, timeout=60.0)
        assert r.status_code == 400 and r.json()["detail"][0]["loc"] == ["header", "host"]
    with pytest.raises(InvalidStatus) as refused:
        connect(ws_url(server, "/api/state/ws"), origin="http://evil.example")  # type: ignore[arg-type]
    assert refused.value.response.status_code == 403
    with pytest.raises(InvalidStatus):
        connect(ws_url(server, f"/api/teleop/ws?token={token}"), origin="http://evil.example")  # type: ignore[arg-type]
    with connect(ws_url(server, "/api/state/ws"), origin=server.base) as ws:  # type: ignore[arg-type]
        assert "tick" in json.loads(ws.recv(timeout=30))


# -- item 6: at speed > 1 one command cannot run far -----------------------------------------------
def test_one_command_at_speed_100_stops_within_the_deadman_in_sim_time(http: httpx.Client) -> None:
    token = claim(http, force=True)
    assert http.put("/api/sim/speed", json={"factor": 100.0}).status_code == 200
    start = state(http)
    r = http.post("/api/teleop/command", json={"twist": [0.3, 0, 0, 0, 0, 0], "frame": "world", "token": token})
    assert r.status_code == 200
    wait_for(lambda: state(http)["t"] > start["t"] + 3.0, "sim time to pass")  # 10 deadmen of sim time
    end = state(http)
    assert not any(end["command"])
    moved = np.linalg.norm(np.subtract(end["ee_position_desired"], start["ee_position_desired"]))
    assert moved < 0.3 * 0.3 + 0.05, moved  # 0.3 s of 0.3 m/s (the issue: 1.07 m)


# -- item 7: an idle lease expires, the holder is told, a reloaded console gets its lease back ------
def test_an_idle_lease_expires_and_a_socket_keeps_it(server: Served, http: httpx.Client) -> None:
    token = claim(http, force=True)
    anyone = httpx.Client(base_url=server.base, timeout=60.0)
    lease = anyone.get("/api/teleop/lease", headers=bearer(token)).json()
    assert lease["yours"] is True and 0 < lease["expires_in"] <= LEASE_IDLE
    with connect(ws_url(server, f"/api/teleop/ws?token={token}")):
        time.sleep(LEASE_IDLE * 1.5)  # an open teleop socket: never idle
        assert anyone.get("/api/teleop/lease", headers=bearer(token)).json()["yours"] is True
    # the socket closed (a tab died): the lease expires LEASE_IDLE later
    wait_for(lambda: not anyone.get("/api/teleop/lease").json()["held"], "the idle lease to expire", 10 * LEASE_IDLE)
    told = anyone.get("/api/teleop/lease", headers=bearer(token)).json()
    assert told["yours"] is False and "expired" in told["revoked"]
    r = anyone.post("/api/teleop/command", json={"twist": [0.1, 0, 0, 0, 0, 0], "token": token})
    assert r.status_code == 403 and "expired" in r.json()["detail"][0]["msg"]
    assert claim(http) != token  # free again: no force needed


# -- item 9: small ones -----------------------------------------------------------------------------
def test_a_binary_frame_closes_the_teleop_socket_with_1003(server: Served, http: httpx.Client) -> None:
    token = claim(http, force=True)
    with connect(ws_url(server, f"/api/teleop/ws?token={token}")) as ws:
        ws.send(b"\x00\x01binary")
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=30)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1003
    assert wait_for(lambda: http.get("/api/health").json()["loop_alive"], "health")


def test_allow_lists_every_method_bodies_are_bounded_and_no_paths_leak(server: Served, http: httpx.Client) -> None:
    r = http.put("/api/runs", json={})
    assert r.status_code == 405 and r.headers["allow"] == "GET, POST", r.headers
    r = http.request("PUT", "/api/control/settings", json={})
    assert r.status_code == 405 and r.headers["allow"] == "GET, PATCH", r.headers
    big = json.dumps({"scenario": "thesis-4.2-smc", "overrides": {"description": "x" * 300_000}})
    r = http.post("/api/runs", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413, r.text
    r = http.post("/api/sim/step", content=b'{"count": "\xff"}', headers={"content-type": "application/json"})
    assert r.status_code in (400, 422) and r.json()["detail"]
    openapi = http.get("/openapi.json").json()
    assert "400" in openapi["paths"]["/api/sim/step"]["post"]["responses"]
    for overrides in ({"model": "missing.toml"}, {"input": {"kind": "waypoints", "file": "missing.csv"}}):
        r = http.post("/api/runs", json={"scenario": "thesis-4.2-smc", "overrides": overrides})
        assert r.status_code == 422, r.text
        assert "/work" not in r.text and str(server.base) not in r.text and "/scenarios/" not in r.text, r.text


# -- item 10: the README's first line works ----------------------------------------------------------
def test_claim_without_a_body_takes_the_defaults(server: Served, http: httpx.Client) -> None:
    r = http.post("/api/teleop/claim", headers={"content-length": "0"})  # what `curl -X POST` sends
    assert r.status_code == 200 and r.json()["pilot"] == "pilot" and r.json()["token"], r.text
