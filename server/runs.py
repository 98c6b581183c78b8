"""Scenario runs: a SQLite (WAL) record of every run, and worker processes that execute them.

Each run executes ``uvms.scenario.run_scenario`` in its own spawned process (lowered priority),
so it shares no GIL with the real-time loop and can be stopped by DELETE. The worker writes its
progress and outcome into the same SQLite file (WAL lets it and the server write side by side),
so a record is complete even if the server dies meanwhile.

Workers die with the server, however it ends: on Linux the kernel kills a worker whose parent
died (``PR_SET_PDEATHSIG``), and every worker also watches its parent and exits when it is gone.
A worker writes only while the record is still ``running`` under the server instance that
started it (``owner``), so a late write can never flip a run that a restarted server already
marked. At start the server reconciles what it finds: a worker of a previous instance still
alive (recognised by its process name ``uvms-run-<id>``) is killed, and every run that was
queued or running is marked ``interrupted``: such a run is never silently lost or resumed.

Files live in ``<runs_dir>/<id>/``; only names the worker wrote are ever served from there.
A stored record that cannot be read back is listed as ``failed`` with the reason, never breaks
the listing.
"""

from __future__ import annotations

import ctypes
import json
import logging
import math
import multiprocessing
import os
import re
import shutil
import signal
import sqlite3
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from server.models import RunInfo
from server.priority import drop
from uvms.scenario import load_scenario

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
    files TEXT NOT NULL DEFAULT '[]',
    owner TEXT,
    pid INTEGER
)
"""
COLUMNS_ADDED = {"owner": "TEXT", "pid": "INTEGER"}  # to stores made before they existed
PROC_NAME = "uvms-run-{}"  # + the first 6 hex digits of the run id: 15 characters, Linux's limit
PARENT_POLL = 1.0  # s between a worker's looks at its parent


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


def update(db: Path, run_id: str, worker: str | None = None, **fields: Any) -> bool:
    """Set columns of one run (JSON-encodes ``metrics`` and ``files``); returns whether a row changed.

    Args:
        db: the store.
        run_id: which record.
        worker: a worker's ``owner``: then only while the run is ``running`` under that server instance.
        fields: the columns.
    """
    for key in ("metrics", "files"):
        if key in fields:
            fields[key] = json.dumps(fields[key], allow_nan=False, default=str)
    assignments = ", ".join(f"{k} = ?" for k in fields)
    where, args = "id = ?", [run_id]
    if worker is not None:
        where += " AND owner = ? AND status = 'running'"
        args.append(worker)
    with connect(db) as con:
        return con.execute(f"UPDATE runs SET {assignments} WHERE {where}", (*fields.values(), *args)).rowcount > 0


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
    """The record of a row; one that cannot be read back (or sent as JSON) comes as ``failed``, saying why."""
    try:
        info = RunInfo(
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
        info.model_dump_json()  # what the client gets must be encodable (no lone surrogates)
        return info
    except Exception as exc:  # a hand-edited or corrupt row: shown, never breaks the listing
        log.warning("run %r: unreadable record: %s", row["id"], exc)
        return RunInfo(
            id=_printable(row["id"]), scenario=_printable(row["scenario"]), overrides={}, status="failed",
            progress=0.0, created=row["created"] if isinstance(row["created"], float | int) else 0.0,
            started=None, finished=None, metrics=None, files=[],
            error=f"the stored record is unreadable ({type(exc).__name__}); delete it",
        )  # fmt: skip


def _printable(value: Any) -> str:
    return str(value).encode("utf-8", "replace").decode("utf-8")


def _name_process(run_id: str) -> None:
    """Name this process ``uvms-run-<id>`` (Linux), so a restarted server can recognise an orphan."""
    if sys.platform != "linux":
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_NAME, PR_SET_PDEATHSIG = 15, 1
        libc.prctl(PR_SET_NAME, PROC_NAME.format(run_id[:6]).encode(), 0, 0, 0)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)  # die with the parent, even on kill -9
    except (OSError, AttributeError):  # no prctl: the parent watch below still ends an orphan
        pass


def _watch_parent(parent: int) -> None:
    """End this worker when ``parent`` (the server) is gone: an orphan must not run on."""

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(PARENT_POLL)

    threading.Thread(target=watch, name="uvms-run-parent-watch", daemon=True).start()


def _is_our_worker(pid: int, run_id: str) -> bool:
    """Process ``pid`` is alive and is the worker of ``run_id`` (by its name; Linux)."""
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip() == PROC_NAME.format(run_id[:6])
    except OSError:
        return False


def execute(
    run_id: str, scenario: str, overrides: dict[str, Any], out_dir: str, db: str, owner: str = "", parent: int = 0
) -> None:
    """The worker process: run one scenario, recording progress, outcome and files in the store.

    Args:
        run_id: the record it reports in.
        scenario: the shipped scenario's name or file.
        overrides: merged over it.
        out_dir: where its files go.
        db: the store.
        owner: the server instance that started it (its writes count only while it owns the run).
        parent: the server's pid (the worker ends when it is gone).
    """
    _name_process(run_id)
    if parent:
        if os.getppid() != parent:  # the server died before we got here
            return
        _watch_parent(parent)
    drop()  # the server's real-time priority (server.priority) is not a run's
    os.nice(WORKER_NICENESS)
    db_path = Path(db)
    last = [0.0]

    def progress(fraction: float) -> None:
        now = time.monotonic()
        if now - last[0] > 0.5 or fraction >= 1.0:  # a few writes a second is plenty for a client
            last[0] = now
            update(db_path, run_id, owner, progress=min(max(fraction, 0.0), 1.0))

    from uvms.scenario.runner import run_scenario  # in the worker only: the server starts without scipy

    try:
        result = run_scenario(load_scenario(scenario, overrides), Path(out_dir), progress=progress)
    except Exception as exc:  # recorded for the client; the process then ends normally
        update(db_path, run_id, owner, status="failed", finished=time.time(), error=f"{type(exc).__name__}: {exc}")
        return
    metrics = json_safe(result.metrics)
    update(
        db_path, run_id, owner, status="done", progress=1.0, finished=time.time(), metrics=metrics,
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
        self.owner = uuid.uuid4().hex  # this server instance: only its workers may write their runs
        with connect(self.db) as con:
            con.execute(SCHEMA)
            have = {r[1] for r in con.execute("PRAGMA table_info(runs)")}
            for column, kind in COLUMNS_ADDED.items():
                if column not in have:
                    con.execute(f"ALTER TABLE runs ADD COLUMN {column} {kind}")
            active = con.execute("SELECT id, pid FROM runs WHERE status IN (?, ?)", ACTIVE).fetchall()
        for run_id, pid in active:  # a previous instance's worker that outlived it: ended now
            if isinstance(pid, int) and pid > 0 and _is_our_worker(pid, run_id):
                log.warning("killing orphaned worker %d of run %s", pid, run_id)
                os.kill(pid, signal.SIGKILL)
        with connect(self.db) as con:
            n = con.execute(
                "UPDATE runs SET status = 'interrupted', error = ?, finished = ?, owner = NULL WHERE status IN (?, ?)",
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
        created = time.time()
        # what will be stored must read back and go out as JSON: checked before anything is written
        text = json.dumps(overrides, allow_nan=False)
        RunInfo(
            id=run_id, scenario=scenario, overrides=json.loads(text), status="queued", progress=0.0,
            created=created, started=None, finished=None, metrics=None, error=None, files=[],
        ).model_dump_json()  # fmt: skip
        with self._lock, connect(self.db) as con:
            active = con.execute("SELECT COUNT(*) FROM runs WHERE status IN (?, ?)", ACTIVE).fetchone()[0]
            if active >= self.max_active:
                raise QueueFull(f"{active} runs are queued or running (at most {self.max_active}); try again later")
            con.execute(
                "INSERT INTO runs (id, scenario, overrides, status, created) VALUES (?, ?, ?, 'queued', ?)",
                (run_id, scenario, text, created),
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
                    target=execute,
                    args=(run_id, scenario, json.loads(overrides), str(out), str(self.db), self.owner, os.getpid()),
                    name=f"uvms-run-{run_id[:8]}", daemon=True,
                )  # fmt: skip
                # marked before the process starts, so a second launch pass never picks it again
                update(self.db, run_id, status="running", started=time.time(), owner=self.owner)
                proc.start()
                update(self.db, run_id, pid=proc.pid)
                self._procs[run_id] = proc
