"""Task records in SQLite: written before a task moves, updated as it runs, kept across restarts.

A task's row is inserted on the request's thread (a task whose row cannot be written never starts). Its
updates go through a writer thread, so that a locked, read-only or full database never holds the
simulator's control loop: the simulator thread only hands the record over. Updates of one task coalesce
(the newest wins), so what waits is one record per task. A write that fails is retried with backoff until
it lands; meanwhile ``failure`` says why (``/health`` reports it), and reads show the waiting final records,
so a task's outcome is never lost from view.
"""

from __future__ import annotations

import json
import logging
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

_log = logging.getLogger(__name__)

SCHEMA = """
CREATE TABLE IF NOT EXISTS tasks (
    id TEXT PRIMARY KEY,
    seq INTEGER NOT NULL,
    kind TEXT NOT NULL,
    status TEXT NOT NULL,
    request TEXT NOT NULL,
    record TEXT NOT NULL,
    created REAL NOT NULL,
    updated REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS tasks_seq ON tasks (seq);
"""
REQUEST_TIMEOUT_S = 2.0  # a request thread waits at most this long on a locked database
WRITE_TIMEOUT_S = 0.2  # the writer's wait on a lock before it backs off and retries
BACKOFF_S = (0.05, 2.0)  # the writer's first and longest wait between failed writes
CLOSE_TIMEOUT_S = 5.0  # at close, how long records still waiting may take to land


class StoreError(Exception):
    """The database refused a write (locked, read-only, full)."""


class _Pending:
    """A record waiting for the writer: the newest of its task."""

    __slots__ = ("final", "record", "status", "updated")

    def __init__(self, status: str, record: str, final: bool) -> None:
        self.status, self.record, self.final, self.updated = status, record, final, time.time()


class TaskStore:
    def __init__(self, path: Path | str) -> None:
        memory = str(path) == ":memory:"
        if not memory:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._db = _connect(path, REQUEST_TIMEOUT_S)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(SCHEMA)
        self._lock = threading.Lock()  # the request connection's
        self._wdb = self._db if memory else _connect(path, WRITE_TIMEOUT_S)  # the writer's own connection
        self._wlock = self._lock if memory else threading.Lock()
        self._cond = threading.Condition()  # guards what follows
        self._pending: dict[str, _Pending] = {}
        self._failure: str | None = None  # why the last write failed, while records wait
        self._closing = False
        self._writer = threading.Thread(target=self._write_loop, name="retinav-store", daemon=True)
        self._writer.start()

    def close(self) -> None:
        """Let waiting records land (``CLOSE_TIMEOUT_S`` at most; any left are logged as lost), then close."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._writer.join(CLOSE_TIMEOUT_S)
        with self._cond:
            lost = sorted(self._pending)
            self._pending.clear()
        if lost:
            _log.error("task records not written at close (%s): %s", self._failure, ", ".join(lost))
        with self._wlock:
            self._wdb.close()
        with self._lock:
            self._db.close()

    @property
    def failure(self) -> str | None:
        """Why records cannot be written now (None while writes land)."""
        return self._failure

    @property
    def pending(self) -> int:
        """Records waiting for the writer."""
        return len(self._pending)

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every record handed over is written; False if some still wait after ``timeout``."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._pending:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))
        return True

    def create(self, task_id: str, kind: str, request: dict[str, Any]) -> None:
        """Insert the task's row now, on the caller's thread; StoreError where the database refuses it."""
        now = time.time()
        try:
            with self._lock:
                seq = self._db.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM tasks").fetchone()[0]
                self._db.execute(
                    "INSERT INTO tasks VALUES (?, ?, ?, 'pending', ?, '{}', ?, ?)",
                    (task_id, seq, kind, json.dumps(request), now, now),
                )
        except sqlite3.Error as e:
            raise StoreError(f"{type(e).__name__}: {e}") from e

    def update(self, task_id: str, status: str, record: dict[str, Any], final: bool = False) -> None:
        """Hand the task's record to the writer (never blocks on the database). ``final``: its last one,
        shown by reads until written. Serialized here: the caller goes on changing the record."""
        text = json.dumps(record)
        with self._cond:
            old = self._pending.get(task_id)
            self._pending[task_id] = _Pending(status, text, final or (old is not None and old.final))
            self._cond.notify_all()

    def get(self, task_id: str) -> dict[str, Any] | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM tasks WHERE id = ?", (task_id,)).fetchone()
        return None if row is None else self._overlay(_row(row))

    def list(self, limit: int = 100) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute("SELECT * FROM tasks ORDER BY seq DESC LIMIT ?", (limit,)).fetchall()
        return [self._overlay(_row(r)) for r in rows]

    def fail_interrupted(self) -> int:
        """At start-up: tasks a crash cut short (pending or running) become failed, their path kept."""
        with self._lock:
            rows = self._db.execute(
                "SELECT id, record FROM tasks WHERE status IN ('pending', 'running')"
            ).fetchall()
            for task_id, rec in rows:
                r = json.loads(rec)
                r.update(
                    status="failed", reason="interrupted: the server stopped mid-task", fault="interrupted"
                )
                self._db.execute(
                    "UPDATE tasks SET status = 'failed', record = ?, updated = ? WHERE id = ?",
                    (json.dumps(r), time.time(), task_id),
                )
        return len(rows)

    def _overlay(self, row: dict[str, Any]) -> dict[str, Any]:
        """A row as the task ended, where its final record still waits for the writer."""
        p = self._pending.get(row["id"])
        if p is not None and p.final:
            row.update(status=p.status, record=json.loads(p.record), updated=p.updated)
        return row

    def _write_loop(self) -> None:
        backoff = BACKOFF_S[0]
        while True:
            with self._cond:
                while not self._pending and not self._closing:
                    self._cond.wait()
                if not self._pending:
                    return
                batch = dict(self._pending)
            try:
                self._write(batch)
            except sqlite3.Error as e:
                why = f"{type(e).__name__}: {e}"
                if why != self._failure:
                    _log.error("task records cannot be written (%d waiting), retrying: %s", len(batch), why)
                self._failure = why
                with self._cond:
                    self._cond.wait(backoff)  # a close wakes it for one more try
                backoff = min(2 * backoff, BACKOFF_S[1])
                continue
            with self._cond:
                for task_id, p in batch.items():
                    if self._pending.get(task_id) is p:  # not superseded meanwhile
                        del self._pending[task_id]
                self._cond.notify_all()
            if self._failure is not None:
                _log.warning("task records are written again (%s)", self._failure)
            self._failure, backoff = None, BACKOFF_S[0]

    def _write(self, batch: dict[str, _Pending]) -> None:
        with self._wlock:
            self._wdb.execute("BEGIN IMMEDIATE")
            try:
                for task_id, p in batch.items():
                    self._wdb.execute(
                        "UPDATE tasks SET status = ?, record = ?, updated = ? WHERE id = ?",
                        (p.status, p.record, p.updated, task_id),
                    )
                self._wdb.execute("COMMIT")
            except sqlite3.Error:
                if self._wdb.in_transaction:
                    self._wdb.execute("ROLLBACK")
                raise


def _connect(path: Path | str, timeout: float) -> sqlite3.Connection:
    return sqlite3.connect(str(path), timeout=timeout, check_same_thread=False, isolation_level=None)


def _row(row: tuple[Any, ...]) -> dict[str, Any]:
    task_id, seq, kind, status, request, record, created, updated = row
    return {
        "id": task_id,
        "seq": seq,
        "kind": kind,
        "status": status,
        "request": json.loads(request),
        "record": json.loads(record),
        "created": created,
        "updated": updated,
    }
