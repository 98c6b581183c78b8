"""Scenario runs: a SQLite (WAL) record of every run, and worker processes that execute them.

Each run executes ``uvms.scenario.run_scenario`` in its own spawned process (lowered priority),
so it shares no GIL with the real-time loop and can be stopped by DELETE. The worker writes its
progress and outcome into the same SQLite file (WAL lets it and the server write side by side),
so a record is complete even if the server dies meanwhile. At start the server marks every run
that was queued or running as ``interrupted``: such a run is never silently lost or resumed.
Files live in ``<runs_dir>/<id>/``; only names the worker wrote are ever served from there.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import os
import re
import shutil
import sqlite3
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from server.models import RunInfo
from uvms.scenario import load_scenario, run_scenario

log = logging.getLogger(__name__)

DB_NAME = "runs.sqlite"
RUN_ID = re.compile(r"^[0-9a-f]{32}$")
ACTIVE = ("queued", "running")
POLL = 0.2  # s between the dispatcher's looks at its workers
WORKER_NICENESS = 10  # runs yield the CPU to the real-time loop on a busy machine

SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    id TEXT PRIMARY KEY,
    scenario TEXT NOT NULL,
    overrides TEXT NOT NULL,
    status TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    created REAL NOT NULL,
    started REAL,
    finished REAL,
    metrics TEXT,
    error TEXT,
    files TEXT NOT NULL DEFAULT '[]'
)
"""


class QueueFull(Exception):
    """Too many runs are queued or running."""


@contextmanager
def connect(db: Path) -> Iterator[sqlite3.Connection]:
    """A short-lived connection (one per call: sqlite3 connections do not cross threads)."""
    con = sqlite3.connect(db, timeout=10.0, isolation_level=None)
    try:
        con.execute("PRAGMA journal_mode=WAL")
        con.execute("PRAGMA busy_timeout=10000")
        yield con
    finally:
        con.close()


def update(db: Path, run_id: str, **fields: Any) -> None:
    """Set columns of one run (JSON-encodes ``metrics`` and ``files``)."""
    for key in ("metrics", "files"):
        if key in fields:
            fields[key] = json.dumps(fields[key], allow_nan=False, default=str)
    assignments = ", ".join(f"{k} = ?" for k in fields)
    with connect(db) as con:
        con.execute(f"UPDATE runs SET {assignments} WHERE id = ?", (*fields.values(), run_id))


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats as None (JSON has no NaN) and numpy scalars as Python ones."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and callable(value.item) and getattr(value, "ndim", 1) == 0:
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _info(row: sqlite3.Row) -> RunInfo:
    return RunInfo(
        id=row["id"],
        scenario=row["scenario"],
        overrides=json.loads(row["overrides"]),
        status=row["status"],
        progress=row["progress"],
        created=row["created"],
        started=row["started"],
        finished=row["finished"],
        metrics=json.loads(row["metrics"]) if row["metrics"] else None,
        error=row["error"],
        files=json.loads(row["files"]),
    )


def execute(run_id: str, scenario: str, overrides: dict[str, Any], out_dir: str, db: str) -> None:
    """The worker process: run one scenario, recording progress, outcome and files in the store."""
    os.nice(WORKER_NICENESS)
    db_path = Path(db)
    last = [0.0]

    def progress(fraction: float) -> None:
        now = time.monotonic()
        if now - last[0] > 0.5 or fraction >= 1.0:  # a few writes a second is plenty for a client
            last[0] = now
            update(db_path, run_id, progress=min(max(fraction, 0.0), 1.0))

    try:
        result = run_scenario(load_scenario(scenario, overrides), Path(out_dir), progress=progress)
    except Exception as exc:  # recorded for the client; the process then ends normally
        update(db_path, run_id, status="failed", finished=time.time(), error=f"{type(exc).__name__}: {exc}")
        return
    metrics = json_safe(result.metrics)
    update(
        db_path, run_id, status="done", progress=1.0, finished=time.time(), metrics=metrics,
        files=sorted(p.name for p in result.files),
        error=f"diverged: {metrics.get('reason', '')}" if metrics.get("diverged") else None,
    )  # fmt: skip


class RunManager:
    """Queue, start, watch and stop scenario runs; the SQLite record is the truth.

    Args:
        runs_dir: folder of ``runs.sqlite`` and of one sub-folder per run.
        max_active: runs queued or running at once (beyond it :meth:`submit` raises QueueFull).
        workers: runs executing at once.
    """

    def __init__(self, runs_dir: Path, max_active: int, workers: int) -> None:
        self.dir = runs_dir
        self.dir.mkdir(parents=True, exist_ok=True)
        self.db = self.dir / DB_NAME
        self.max_active = max_active
        self.workers = workers
        self._ctx = multiprocessing.get_context("spawn")
        self._lock = threading.Lock()
        self._procs: dict[str, BaseProcess] = {}
        self._stop = threading.Event()
        self._wake = threading.Event()
        with connect(self.db) as con:
            con.execute(SCHEMA)
            n = con.execute(
                "UPDATE runs SET status = 'interrupted', error = ?, finished = ? WHERE status IN (?, ?)",
                ("the server stopped before the run finished", time.time(), *ACTIVE),
            ).rowcount
        if n:
            log.warning("marked %d unfinished run(s) as interrupted", n)
        self._thread = threading.Thread(target=self._dispatch, name="uvms-run-dispatcher", daemon=True)

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the dispatcher."""
        self._thread.start()

    def stop(self) -> None:
        """Stop the dispatcher and its workers; their runs stay marked as they were (then interrupted)."""
        self._stop.set()
        self._wake.set()
        self._thread.join(5.0)
        with self._lock:
            procs = list(self._procs.items())
            self._procs.clear()
        for run_id, proc in procs:
            proc.terminate()
            proc.join(5.0)
            info = self.get(run_id)
            if info is not None and info.status in ACTIVE:  # a worker that finished just now keeps its outcome
                update(
                    self.db,
                    run_id,
                    status="interrupted",
                    finished=time.time(),
                    error="the server stopped during the run",
                )

    # -- records ----------------------------------------------------------------------------------
    def submit(self, scenario: str, overrides: dict[str, Any]) -> RunInfo:
        """Queue a run (already validated by the caller).

        Raises:
            QueueFull: ``max_active`` runs are already queued or running.
        """
        run_id = uuid.uuid4().hex
        with self._lock, connect(self.db) as con:
            active = con.execute("SELECT COUNT(*) FROM runs WHERE status IN (?, ?)", ACTIVE).fetchone()[0]
            if active >= self.max_active:
                raise QueueFull(f"{active} runs are queued or running (at most {self.max_active}); try again later")
            con.execute(
                "INSERT INTO runs (id, scenario, overrides, status, created) VALUES (?, ?, ?, 'queued', ?)",
                (run_id, scenario, json.dumps(overrides), time.time()),
            )
        self._wake.set()
        info = self.get(run_id)
        assert info is not None  # just inserted
        return info

    def get(self, run_id: str) -> RunInfo | None:
        """One run's record, or None."""
        if not RUN_ID.match(run_id):
            return None
        with connect(self.db) as con:
            con.row_factory = sqlite3.Row
            row = con.execute("SELECT * FROM runs WHERE id = ?", (run_id,)).fetchone()
        return _info(row) if row is not None else None

    def list(self) -> list[RunInfo]:
        """Every run, newest first."""
        with connect(self.db) as con:
            con.row_factory = sqlite3.Row
            rows = con.execute("SELECT * FROM runs ORDER BY created DESC").fetchall()
        return [_info(r) for r in rows]

    def file(self, run_id: str, name: str) -> Path | None:
        """The path of a file the run wrote, or None (unknown run or a name it did not write)."""
        info = self.get(run_id)
        if info is None or name not in info.files:
            return None
        path = (self.dir / run_id / name).resolve()
        if path.parent != (self.dir / run_id).resolve() or not path.is_file():
            return None
        return path

    def delete(self, run_id: str) -> bool:
        """Stop the run if it is executing, then forget it and its files; False if unknown."""
        if self.get(run_id) is None:
            return False
        with self._lock:
            proc = self._procs.pop(run_id, None)
            with connect(self.db) as con:
                con.execute("DELETE FROM runs WHERE id = ?", (run_id,))
        if proc is not None:
            proc.terminate()
            proc.join(5.0)
        shutil.rmtree(self.dir / run_id, ignore_errors=True)
        return True

    # -- the dispatcher ---------------------------------------------------------------------------
    def _dispatch(self) -> None:
        while not self._stop.is_set():
            try:
                self._reap()
                self._launch()
            except Exception:  # a full disk or a locked database must not end the dispatcher
                log.exception("run dispatcher")
            self._wake.wait(POLL)
            self._wake.clear()

    def _reap(self) -> None:
        with self._lock:
            finished = [(i, p) for i, p in self._procs.items() if not p.is_alive()]
            for run_id, _ in finished:
                del self._procs[run_id]
        for run_id, proc in finished:
            proc.join()
            info = self.get(run_id)
            if info is not None and info.status in ACTIVE:  # died without a word: killed or crashed
                update(
                    self.db, run_id, status="failed", finished=time.time(),
                    error=f"the worker process ended with exit code {proc.exitcode}",
                )  # fmt: skip

    def _launch(self) -> None:
        with self._lock:
            free = self.workers - len(self._procs)
            if free <= 0:
                return
            with connect(self.db) as con:
                rows = con.execute(
                    "SELECT id, scenario, overrides FROM runs WHERE status = 'queued' ORDER BY created LIMIT ?",
                    (free,),
                ).fetchall()
            for run_id, scenario, overrides in rows:
                out = self.dir / run_id
                out.mkdir(exist_ok=True)
                proc = self._ctx.Process(
                    target=execute, args=(run_id, scenario, json.loads(overrides), str(out), str(self.db)),
                    name=f"uvms-run-{run_id[:8]}", daemon=True,
                )  # fmt: skip
                # marked before the process starts, so a second launch pass never picks it again
                update(self.db, run_id, status="running", started=time.time())
                proc.start()
                self._procs[run_id] = proc
