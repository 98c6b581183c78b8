"""The REST and WebSocket API against the app with its lifespan (loop thread running)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect
from test_server_helpers import bearer, claim, make_client, state, wait_for

from uvms.simulation import CUT_REASON

STATE_KEYS = {
    "t", "xi", "zeta", "ee_position", "ee_quaternion", "ee_position_desired", "inside_ws",
    "ws_signed_distance", "linear_mode", "angular_mode", "psi_be", "tau", "tau_saturated",
    "joint_limit_margin", "current", "loop", "paused", "diverged", "reason", "thrust", "thrust_saturated",
}  # fmt: skip
# every gain at the top of its range, no tau limit: the plant soon needs more than the integrator's
# substep budget (the ranges keep the numbers physical, not every combination stable)
DIVERGING = {
    "smc": {
        "Ks": [500.0] * 12, "Kd": [200.0] * 12, "Kq": [100.0] * 6, "lambda": 50.0, "c": 100.0,
        "boundary_layer": 0.01, "tau_limit": None,
    }
}  # fmt: skip


@pytest.fixture(scope="module")
def app_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    # a long deadman: these tests decide when commands stop (the deadman has its own test)
    with make_client(tmp_path_factory.mktemp("runs"), deadman=60.0) as c:
        yield c


@pytest.fixture
def client(app_client: TestClient) -> Iterator[TestClient]:
    """The shared app, put back to its initial state after each test."""
    defaults = app_client.get("/api/control/settings").json()
    yield app_client
    c = app_client
    pilot = claim(c)
    c.post("/api/teleop/estop", json={"engaged": False}, headers=bearer(pilot))
    c.post("/api/teleop/release", json={"token": pilot})
    assert c.post("/api/control/settings/defaults").json() == defaults
    c.put("/api/environment/current", json={"velocity": [0.4, 0.1, 0.0]})
    c.put("/api/sim/speed", json={"factor": 1.0})
    c.post("/api/sim/reset")
    c.post("/api/sim/resume")


def command(c: TestClient, token: str, twist: list[float], frame: str = "world", seq: int | None = None) -> dict:
    r = c.post("/api/teleop/command", json={"token": token, "twist": twist, "frame": frame, "seq": seq})
    assert r.status_code == 200, r.text
    return r.json()


def test_health_state_and_docs(client: TestClient) -> None:
    assert client.get("/api/health").json()["loop_alive"] is True
    s = state(client)
    assert s.keys() >= STATE_KEYS
    assert len(s["xi"]) == 13 and len(s["zeta"]) == 12 and len(s["ee_quaternion"]) == 4
    assert np.isclose(np.linalg.norm(s["ee_quaternion"]), 1.0)
    assert s["inside_ws"] == (s["ws_signed_distance"] > 0)
    assert s["thrust"] == [] and s["thrust_saturated"] == []  # the reference UVMS: the ideal actuator
    t0 = s["t"]
    wait_for(lambda: state(client)["t"] > t0 + 0.1, "sim time to advance")
    assert {"rate", "tick_p50_ms", "tick_p99_ms", "overruns"} <= state(client)["loop"].keys()
    assert "/api/teleop/command" in client.get("/openapi.json").json()["paths"]
    page = client.get("/")
    assert page.status_code == 200 and "/docs" in page.text


def test_lease_second_client_refused_and_force_takeover_notifies(client: TestClient) -> None:
    first = claim(client, "alice")
    r = client.post("/api/teleop/claim", json={"pilot": "bob"})
    assert r.status_code == 409 and "alice" in r.json()["detail"]
    assert client.get("/api/teleop/lease").json()["pilot"] == "alice"
    with client.websocket_connect(f"/api/teleop/ws?token={first}") as ws:
        ws.send_json({"twist": [0.1, 0, 0, 0, 0, 0]})
        assert ws.receive_json()["type"] == "ack"
        r = client.post("/api/teleop/claim", json={"pilot": "bob", "force": True})
        assert r.status_code == 200 and r.json()["took_over_from"] == "alice"
        revoked = ws.receive_json()
        assert revoked["type"] == "revoked" and "bob" in revoked["reason"]
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
        assert closed.value.code == 4409
    r = client.post("/api/teleop/command", json={"token": first, "twist": [0] * 6})
    assert r.status_code == 403 and "taken over" in r.json()["detail"][0]["msg"]
    r = client.post("/api/teleop/command", json={"token": "not-a-token", "twist": [0] * 6})
    assert r.status_code == 403
    with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect("/api/teleop/ws?token=nope"):
        pass
    assert refused.value.code == 4403


def test_release_frees_the_lease(client: TestClient) -> None:
    token = claim(client)
    assert client.post("/api/teleop/release", json={"token": token}).json()["held"] is False
    assert client.post("/api/teleop/claim", json={"pilot": "next"}).status_code == 200


def test_clipping_to_the_configured_maxima(client: TestClient) -> None:
    token = claim(client)
    ack = command(client, token, [2.0, 0, 0, 0, 0, 0.1])
    assert ack["clipped"] is True
    assert math.isclose(np.linalg.norm(ack["twist"][:3]), ack["max_ee_speed"])
    assert ack["twist"][5] == 0.1  # each part is limited on its own
    assert command(client, token, [0.1, 0, 0, 0, 0, 0])["clipped"] is False
    r = client.patch("/api/control/settings", json={"kinematic": {"max_ee_rate": 0.2}})
    assert r.status_code == 200 and r.json()["kinematic"]["max_ee_rate"] == 0.2
    ack = command(client, token, [0, 0, 0, 0, 0.3, 0.4])
    assert ack["clipped"] is True and math.isclose(np.linalg.norm(ack["twist"][3:]), 0.2)


def test_websocket_close_zeroes_the_command_at_once(client: TestClient) -> None:
    token = claim(client)
    with client.websocket_connect(f"/api/teleop/ws?token={token}") as ws:
        ws.send_json({"twist": [0.2, 0, 0, 0, 0, 0], "frame": "world", "seq": 5})
        assert ws.receive_json()["seq"] == 5
        wait_for(lambda: (s := state(client))["command_seq"] == 5 and np.any(s["command"]), "the command to apply")
    # the deadman is 60 s here: only the close can have stopped it
    wait_for(lambda: not np.any(state(client)["command"]), "the command to go to zero")


def _at_rest(s: dict) -> bool:
    return max(map(abs, s["zeta"][6:12])) < 0.05 and float(np.linalg.norm(s["zeta"][0:3])) < 0.05


def _holds_at_the_measured_pose(s: dict) -> bool:
    """Under a hold the commanded pose follows the measured one: the pilot resumes from where the arm stands."""
    return np.allclose(s["ee_position_desired"], s["ee_position"], atol=1e-9) and np.allclose(
        np.abs(np.dot(s["ee_quaternion_desired"], s["ee_quaternion"])), 1.0, atol=1e-9
    )


def test_estop_zeroes_the_command_and_holds(client: TestClient) -> None:
    token = claim(client)
    command(client, token, [0.2, 0, 0, 0, 0, 0], seq=1)
    wait_for(lambda: np.any(state(client)["command"]), "the command to apply")
    assert client.post("/api/teleop/estop", json={}).json()["engaged"] is True
    assert command(client, token, [0.2, 0, 0, 0, 0, 0])["estop"] is True  # the twist is ignored
    engaged = wait_for(lambda: (s := state(client))["estop"] and s, "the e-stop to show")
    assert engaged["hold_reason"] == "e-stop"
    # a controlled stop from the measured state, then a hold: at rest within 5 s of sim time
    rest = wait_for(lambda: (s := state(client))["t"] > engaged["t"] and _at_rest(s) and s, "the plant to come to rest")
    assert rest["t"] - engaged["t"] < 5.0, rest["t"] - engaged["t"]
    later = state(client)
    assert not np.any(later["command"]) and _holds_at_the_measured_pose(later)
    assert client.post("/api/teleop/estop", json={"engaged": False}, headers=bearer(token)).json()["engaged"] is False


def _run_from_reset(c: TestClient, token: str) -> dict:
    assert c.post("/api/sim/pause").json()["paused"] is True
    assert c.post("/api/sim/reset").json()["t"] == 0.0
    for k, twist in enumerate(([0.2, 0, 0, 0, 0, 0], [0, 0.1, 0.05, 0, 0.2, 0], [0, 0, 0, 0.3, 0, 0])):
        command(c, token, twist, frame=("tool", "vehicle", "world")[k], seq=k)
        r = c.post("/api/sim/step", json={"count": 40})
        assert r.status_code == 200 and r.json()["paused"] is True
    return state(c)


def test_pause_step_determinism(client: TestClient) -> None:
    token = claim(client)
    a, b = _run_from_reset(client, token), _run_from_reset(client, token)
    assert math.isclose(a["t"], 120 * 0.008)
    for key in ("xi", "zeta", "xi_d", "tau", "ee_position", "ee_position_desired"):
        assert a[key] == b[key], key  # bit for bit
    client.post("/api/sim/reset")
    assert a["ee_position_desired"] != state(client)["ee_position_desired"]  # the commands did move it


def test_step_refused_while_running(client: TestClient) -> None:
    client.post("/api/sim/resume")
    r = client.post("/api/sim/step")
    assert r.status_code == 409 and "pause" in r.json()["detail"]


def test_a_blow_up_or_a_watchdog_trip_is_published_and_reset_recovers(client: TestClient) -> None:
    # every gain at the top of its range and a full-speed pilot: the closed loop either blows up
    # (paused, diverged) or, first, trips its watchdog (holds): either way with a reason, the loop
    # thread keeps running, and a reset recovers
    defaults = client.get("/api/control/settings").json()
    assert client.patch("/api/control/settings", json=DIVERGING).status_code == 200
    token = claim(client)
    command(client, token, [0.5, 0, 0, 0, 0, 0.5])
    s = wait_for(lambda: (s := state(client))["diverged"] or (s["hold_reason"].startswith("watchdog") and s), "a trip")
    s = state(client) if s is True else s
    command(client, token, [0, 0, 0, 0, 0, 0])  # the long deadman here: the pilot lets go
    if s["diverged"]:
        assert s["paused"] is True and "substeps" in s["reason"]
        assert client.post("/api/sim/step").status_code == 409
    else:
        assert s["hold_reason"].startswith("watchdog: ") and s["paused"] is False, s["hold_reason"]
        held = wait_for(lambda: (h := state(client))["t"] > s["t"] and h, "the hold to go on")
        # the trip's reason stays; a stop that cannot hold the rates cuts the actuators and says so
        assert held["hold_reason"].removesuffix(CUT_REASON) == s["hold_reason"].removesuffix(CUT_REASON)
        assert not np.any(held["command"])  # the twist is ignored
    assert client.get("/api/health").json()["loop_alive"] is True
    client.patch("/api/control/settings", json={"smc": defaults["smc"]})
    r = client.post("/api/sim/reset").json()
    assert r["diverged"] is False and r["reason"] == "" and r["paused"] is False
    wait_for(lambda: (s := state(client))["t"] > 0.1 and s["hold_reason"] == "", "the simulation to run again")


def test_current_and_speed(client: TestClient) -> None:
    r = client.put("/api/environment/current", json={"velocity": [1.0, -0.5, 0.2]})
    assert r.status_code == 200 and r.json()["velocity"] == [1.0, -0.5, 0.2]
    wait_for(lambda: state(client)["current"] == [1.0, -0.5, 0.2], "the current to show")
    client.post("/api/sim/reset")
    assert client.get("/api/environment/current").json()["velocity"] == [1.0, -0.5, 0.2]  # kept across reset
    assert client.put("/api/sim/speed", json={"factor": "max"}).json()["speed"] is None
    t0 = state(client)["t"]
    wait_for(lambda: state(client)["t"] > t0 + 1.0, "fast simulated time")
    assert client.put("/api/sim/speed", json={"factor": 0.1}).json()["speed"] == 0.1
    assert state(client)["loop"]["target_rate"] == pytest.approx(0.1 / 0.008)


def test_settings_patch_is_validated_and_atomic(client: TestClient) -> None:
    before = client.get("/api/control/settings").json()
    assert before["smc"]["lambda"] == 6.0 and before["control_period"] == 0.008
    r = client.patch("/api/control/settings", json={"smc": {"lambda": 3.5, "c": -1.0}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "smc", "c"]
    r = client.patch("/api/control/settings", json={"vehicle_events": {"psi_i_deg": 60.0}})  # psi_i < psi_s
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "vehicle_events", "psi_s_deg"]
    assert client.get("/api/control/settings").json() == before  # nothing of a refused patch applies
    r = client.patch("/api/control/settings", json={"smc": {"lambda": 3.5, "tau_limit": None}})
    assert r.status_code == 200
    assert r.json()["smc"]["lambda"] == 3.5 and r.json()["smc"]["tau_limit"] is None


def test_state_websocket_streams_new_states(client: TestClient) -> None:
    with client.websocket_connect("/api/state/ws?rate=60") as ws:
        first = ws.receive_json()
        second = ws.receive_json()
    assert first.keys() >= STATE_KEYS and second["tick"] > first["tick"]
    with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect("/api/state/ws?rate=500") as ws:
        ws.receive_json()
    assert refused.value.code == 1008


def test_state_stream_sends_news_at_once_and_a_held_state_at_its_slot(client: TestClient) -> None:
    # At 2 Hz a subscriber has a slot every 0.5 s. While paused no tick publishes, so the state of
    # a single step while paused is sent only if the subscription comes back to it when its slot
    # comes (the pacer's timer), not at a next publish that never comes.
    from concurrent.futures import ThreadPoolExecutor

    client.post("/api/sim/resume")
    with ThreadPoolExecutor(1) as pool, client.websocket_connect("/api/state/ws?rate=2") as ws:

        def receive() -> dict:
            return pool.submit(ws.receive_json).result(timeout=30.0)

        first = receive()
        assert first["paused"] is False
        paused = client.post("/api/sim/pause").json()
        got = receive()
        assert got["paused"] is True  # news: out at once on the reserve, not at the next slot
        stepped = client.post("/api/sim/step").json()
        assert stepped["t"] > paused["t"]
        while got["t"] < stepped["t"]:  # a routine state: it waits for a full bucket, at its slot
            got = receive()
        assert got["t"] == stepped["t"] and got["paused"] is True
    client.post("/api/sim/resume")


def test_teleop_websocket_reports_bad_messages_and_stays_open(client: TestClient) -> None:
    token = claim(client)
    with client.websocket_connect(f"/api/teleop/ws?token={token}") as ws:
        for bad in (
            "not json",
            '{"twist": [1, 2]}',
            '{"twist": [NaN, 0, 0, 0, 0, 0]}',
            '{"twist": [0,0,0,0,0,0], "x": 1}',
        ):
            ws.send_text(bad)
            answer = ws.receive_json()
            assert answer["type"] == "error" and answer["status"] == 422 and answer["detail"], bad
        ws.send_json({"twist": [0, 0, 0.1, 0, 0, 0], "seq": 9})
        ack = ws.receive_json()
        assert 0.0 < ack.pop("received") <= ack.pop("answered")  # on the clock of the states' `wall`
        assert ack == {
            "type": "ack", "seq": 9, "twist": [0, 0, 0.1, 0, 0, 0], "frame": "tool", "clipped": False,
            "max_ee_speed": 0.5, "max_ee_rate": 0.5, "estop": False, "stale": False, "coalesced": 0,
        }  # fmt: skip


def test_deadman_zeroes_a_silent_pilot(tmp_path) -> None:
    with make_client(tmp_path, deadman=0.2) as c:
        token = claim(c)
        command(c, token, [0.2, 0, 0, 0, 0, 0], seq=1)
        wait_for(lambda: (s := state(c))["command_seq"] == 1 and np.any(s["command"]), "the command to apply")
        # no more messages: within a few deadman periods the twist is zero, the lease still held
        wait_for(lambda: not np.any(state(c)["command"]), "the deadman")
        assert c.get("/api/teleop/lease").json()["held"] is True
