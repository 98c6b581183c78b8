"""Scenario runs over REST: worker processes, the SQLite store across restarts, path safety, the bound."""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

import pytest
from test_server_helpers import make_client, wait_for

SHORT = {"duration": 0.4}  # a few dozen steps: the test is about the plumbing, not the physics
LONG = {"duration": 600.0}


def _wait_status(client, run_id: str, *statuses: str) -> dict:
    def done():
        info = client.get(f"/api/runs/{run_id}").json()
        return info if info["status"] in statuses else None

    return wait_for(done, f"run {run_id} to become {statuses}", timeout=120.0)


def test_run_survives_a_restart_with_its_files(tmp_path: Path) -> None:
    with make_client(tmp_path) as c:
        names = [s["name"] for s in c.get("/api/scenarios").json()["scenarios"]]
        assert "thesis-4.2-smc" in names
        r = c.post("/api/runs", json={"scenario": "thesis-4.2-smc", "overrides": SHORT})
        assert r.status_code == 202, r.text
        run = r.json()
        assert run["status"] in ("queued", "running") and run["overrides"] == SHORT
        done = _wait_status(c, run["id"], "done", "failed")
        assert done["status"] == "done", done["error"]
        assert done["progress"] == 1.0 and done["metrics"] is not None and "metrics.json" in done["files"]
    with make_client(tmp_path) as c:  # a new server on the same runs folder
        again = c.get(f"/api/runs/{run['id']}").json()
        assert again == done
        assert [r["id"] for r in c.get("/api/runs").json()["runs"]] == [run["id"]]
        metrics = c.get(f"/api/runs/{run['id']}/files/metrics.json")
        assert metrics.status_code == 200 and json.loads(metrics.content) == done["metrics"]
        assert c.delete(f"/api/runs/{run['id']}").status_code == 204
        assert c.get(f"/api/runs/{run['id']}").status_code == 404
        assert not (tmp_path / run["id"]).exists()


def test_unfinished_runs_are_marked_interrupted(tmp_path: Path) -> None:
    with make_client(tmp_path, max_queued_runs=2) as c:
        running = c.post("/api/runs", json={"scenario": "thesis-4.2-smc", "overrides": LONG}).json()
        _wait_status(c, running["id"], "running")
    # and one the server never got to report on, as after a crash
    with sqlite3.connect(tmp_path / "runs.sqlite") as con:
        con.execute(
            "INSERT INTO runs (id, scenario, overrides, status, created) VALUES (?, 'x', '{}', 'running', ?)",
            ("f" * 32, time.time()),
        )
    with make_client(tmp_path) as c:
        for run_id in (running["id"], "f" * 32):
            info = c.get(f"/api/runs/{run_id}").json()
            assert info["status"] == "interrupted" and info["error"], info


def test_queue_is_bounded_and_a_running_run_can_be_deleted(tmp_path: Path) -> None:
    with make_client(tmp_path, max_queued_runs=1) as c:
        first = c.post("/api/runs", json={"scenario": "thesis-4.2-smc", "overrides": LONG}).json()
        r = c.post("/api/runs", json={"scenario": "thesis-4.2-smc", "overrides": SHORT})
        assert r.status_code == 429 and "at most 1" in r.json()["detail"]
        _wait_status(c, first["id"], "running")
        assert c.delete(f"/api/runs/{first['id']}").status_code == 204
        assert c.post("/api/runs", json={"scenario": "thesis-4.2-smc", "overrides": SHORT}).status_code == 202
        assert c.get("/api/health").json()["loop_alive"] is True


@pytest.mark.parametrize(
    "path",
    [
        "/api/runs/{id}/files/%2E%2E",
        "/api/runs/{id}/files/.env",
        "/api/runs/{id}/files/runs.sqlite",  # exists in the runs folder, but the run did not write it
        "/api/runs/{id}/files/..%2F..%2Fruns.sqlite",
        "/api/runs/{id}/files/%2Fetc%2Fpasswd",
        "/api/runs/..%2F..%2Fetc/files/passwd",
        "/api/runs/{id}/files/metrics.json%00.png",
    ],
)
def test_file_names_cannot_leave_the_run_folder(tmp_path: Path, path: str) -> None:
    run_id = "a" * 32
    (tmp_path / run_id).mkdir(parents=True)
    (tmp_path / run_id / "metrics.json").write_text("{}")
    with make_client(tmp_path) as c, sqlite3.connect(tmp_path / "runs.sqlite") as con:
        con.execute(
            "INSERT INTO runs (id, scenario, overrides, status, created, files) "
            "VALUES (?, 'x', '{}', 'done', 0, '[\"metrics.json\"]')",
            (run_id,),
        )
        con.commit()
        assert c.get(f"/api/runs/{run_id}/files/metrics.json").status_code == 200
        r = c.get(path.format(id=run_id))
        assert r.status_code in (404, 422), r.text
        assert "root:" not in r.text
