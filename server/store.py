"""Task records in SQLite: written before a task moves, updated as it runs, kept across restarts."""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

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


class TaskStore:
    def __init__(self, path: Path | str) -> None:
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(SCHEMA)
        self._lock = threading.Lock()

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def create(self, task_id: str, kind: str, request: dict[str, Any]) -> None:
        now = time.time()
        with self._lock:
            seq = self._db.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM tasks").fetchone()[0]
            self._db.execute(
                "INSERT INTO tasks VALUES (?, ?, ?, 'pending', ?, '{}', ?, ?)",
                (task_id, seq, kind, json.dumps(request), now, now),
            )

    def update(self, task_id: str, status: str, record: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute(
                "UPDATE tasks SET status = ?, record = ?, updated = ? WHERE id = ?",
                (status, json.dumps(record), time.time(), task_id),
            )

    def get(self, task_id: str) -> dict[str, Any] | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM tasks WHERE id = ?", (task_id,)).fetchone()
        return None if row is None else _row(row)

    def list(self, limit: int = 100) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute("SELECT * FROM tasks ORDER BY seq DESC LIMIT ?", (limit,)).fetchall()
        return [_row(r) for r in rows]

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
