"""The loop in its own process: a loop process that dies is reported, never waited for."""

from __future__ import annotations

import os
import signal

from test_server_helpers import make_client, wait_for


def test_a_killed_loop_process_is_reported_and_every_action_fails_at_once(tmp_path) -> None:
    with make_client(tmp_path) as c:
        svc = c.app.state.services  # type: ignore[attr-defined]
        assert svc.loop.pid != os.getpid() and c.get("/api/health").json()["loop_alive"] is True
        os.kill(svc.loop.pid, signal.SIGKILL)
        health = wait_for(lambda: (h := c.get("/api/health").json())["status"] == "degraded" and h, "health to degrade")
        assert health["loop_alive"] is False
        state = c.get("/api/state").json()  # the last state, marked as what it now is
        assert state["diverged"] is True and state["paused"] is True
        assert "loop process ended" in state["reason"] and "-9" in state["reason"], state["reason"]
        # no action waits for a loop that is gone (the action timeout would answer 503 too, after 30 s)
        for path in ("/api/sim/pause", "/api/teleop/estop"):
            r = c.post(path)
            assert r.status_code == 503 and "loop process ended" in r.json()["detail"], (path, r.text)
