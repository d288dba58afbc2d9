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
import math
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
BULKY_RESULT = ("points", "pixels")  # a result's fields a listing leaves out (a localization's points)
# A record's summary, read in SQL where the record is strict JSON (its reason, fault and result without
# the bulky fields); any other record comes whole, for Python to summarize
SUMMARY = (
    "CASE WHEN json_valid(record) THEN json_object("
    "'reason', coalesce(json_extract(record, '$.reason'), ''), "
    "'fault', coalesce(json_extract(record, '$.fault'), ''), "
    "'result', CASE json_type(record, '$.result') WHEN 'object' THEN "
    "json(json_remove(json_extract(record, '$.result'), "
    + ", ".join(f"'$.{k}'" for k in BULKY_RESULT)
    + ")) END) ELSE record END"
)
STRICT_VERSION = 1  # the schema's user_version from which every record is strict JSON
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
    """Task records in SQLite. A database that cannot be opened for writing at start-up (a read-only file
    or disk, a folder that cannot be made) does not stop the service: ``failure`` says why (``/health``
    is not ok and no task starts), reads show what the file holds, and the writer tries to open it again
    with backoff until it can."""

    def __init__(self, path: Path | str) -> None:
        self._path = path
        self._memory = str(path) == ":memory:"
        self._lock = threading.Lock()  # the request connection's
        self._wlock = threading.Lock()  # the writer connection's (the same lock in memory)
        self._cond = threading.Condition()  # guards what follows
        self._pending: dict[str, _Pending] = {}
        self._failure: str | None = None  # why the last write failed, while records wait
        self._closing = False
        self.interrupted = 0  # tasks a crash cut short, failed when the database opened for writing
        self._wdb: sqlite3.Connection | None = None  # None until the database opens for writing
        try:
            self._db, self._wdb = self._open()
        except (sqlite3.Error, OSError, ValueError) as e:
            self._failure = f"the database cannot be opened for writing: {type(e).__name__}: {e}"
            _log.error("%s; the service runs without starting tasks until it can", self._failure)
            self._db = self._read_only()
        if self._memory:
            self._wlock = self._lock
        self._writer = threading.Thread(target=self._write_loop, name="retinav-store", daemon=True)
        self._writer.start()

    def _open(self) -> tuple[sqlite3.Connection, sqlite3.Connection]:
        """The request and writer connections, the schema in place and writing proven, in one transaction:
        records made strict JSON once (``STRICT_VERSION``), tasks a crash cut short failed
        (``interrupted``)."""
        if not self._memory:
            Path(self._path).parent.mkdir(parents=True, exist_ok=True)
        db = _connect(self._path, REQUEST_TIMEOUT_S)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(SCHEMA)  # idempotent (and it commits: before the transaction)
            db.execute("BEGIN IMMEDIATE")
            version = int(db.execute("PRAGMA user_version").fetchone()[0])
            if version < STRICT_VERSION:
                _strict_records(db)
            db.execute(f"PRAGMA user_version = {max(version, STRICT_VERSION)}")  # a read-only file fails here
            interrupted = _fail_interrupted(db)
            db.execute("COMMIT")
            wdb = db if self._memory else _connect(self._path, WRITE_TIMEOUT_S)
        except BaseException:
            db.close()
            raise
        self.interrupted = interrupted
        return db, wdb

    def _read_only(self) -> sqlite3.Connection:
        """For reads while the database cannot be written: the file opened read-only, or (no file, or none
        of ours) an empty table in memory."""
        # read-only; on a read-only disk, where WAL's shared-memory file cannot be made, as immutable
        for query in ("mode=ro", "mode=ro&immutable=1"):
            db: sqlite3.Connection | None = None
            try:
                db = sqlite3.connect(
                    f"{Path(self._path).resolve().as_uri()}?{query}",
                    uri=True,
                    timeout=REQUEST_TIMEOUT_S,
                    check_same_thread=False,
                    isolation_level=None,
                )
                db.execute("SELECT 1 FROM tasks LIMIT 1")
                return db
            except (sqlite3.Error, OSError, ValueError):
                if db is not None:
                    db.close()
        db = _connect(":memory:", REQUEST_TIMEOUT_S)
        db.executescript(SCHEMA)
        return db

    def _reopen(self) -> bool:
        """The writer's retry of a database that could not be opened for writing."""
        try:
            db, wdb = self._open()
        except Exception:  # noqa: BLE001 — whatever the reason, the writer tries again later
            return False
        if self._closing:  # close() has given up waiting for the writer: nobody would close these
            db.close()
            wdb.close()
            return False
        with self._lock:
            old, self._db = self._db, db
        with self._wlock:
            self._wdb = wdb
        old.close()
        _log.warning("the database is open for writing (%s)", self._failure)
        self._failure = None
        return True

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
            if self._wdb is not None:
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
        if self._wdb is None:
            raise StoreError(self._failure or "the database is not open for writing")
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
        """The latest tasks, newest first, each with its record's summary only (``SUMMARY``): a listing
        never decodes the paths, plans and predictions it does not show."""
        with self._lock:
            rows = self._db.execute(
                f"SELECT id, seq, kind, status, request, {SUMMARY}, created, updated, json_valid(record) "
                "FROM tasks ORDER BY seq DESC LIMIT ?",
                (limit,),
            ).fetchall()
        out = []
        for *row, valid in rows:
            if not valid:
                row[5] = json.dumps(_summary(row[5]))
            out.append(self._overlay(_row(tuple(row)), summary=True))
        return out

    def count(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM tasks").fetchone()[0])

    def _overlay(self, row: dict[str, Any], summary: bool = False) -> dict[str, Any]:
        """A row as the task ended, where its final record still waits for the writer."""
        p = self._pending.get(row["id"])
        if p is not None and p.final:
            rec = _summary(p.record) if summary else json.loads(p.record)
            row.update(status=p.status, record=rec, updated=p.updated)
        return row

    def _write_loop(self) -> None:
        backoff = BACKOFF_S[0]
        while True:
            with self._cond:
                while not self._pending and not self._closing and self._wdb is not None:
                    self._cond.wait()
                if self._closing and (not self._pending or self._wdb is None):
                    return
                batch = dict(self._pending)
            if self._wdb is None:  # not open for writing yet (no task has started, so nothing waits)
                if not self._reopen():
                    with self._cond:
                        self._cond.wait(backoff)
                    backoff = min(2 * backoff, BACKOFF_S[1])
                    continue
                backoff = BACKOFF_S[0]
                if not batch:
                    continue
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
            assert self._wdb is not None
            self._wdb.execute("BEGIN IMMEDIATE")
            try:
                for task_id, p in batch.items():
                    self._wdb.execute(
                        "UPDATE tasks SET status = ?, record = ?, updated = ? WHERE id = ?",
                        (p.status, _strict(p.record), p.updated, task_id),
                    )
                self._wdb.execute("COMMIT")
            except sqlite3.Error:
                if self._wdb.in_transaction:
                    self._wdb.execute("ROLLBACK")
                raise


def _strict(text: str) -> str:
    """A record's JSON made strict, a non-finite number as null (as clients get it): SQLite's JSON
    functions, which read a listing's summaries, take nothing else (the writer's work, off the loop)."""
    return json.dumps(_finite(json.loads(text))) if "NaN" in text or "Infinity" in text else text


def _summary(text: str) -> dict[str, Any]:
    """``SUMMARY`` in Python, for a record SQLite cannot read (one waiting for the writer, or not strict:
    a read-only database's older records); empty for one that is not JSON at all."""
    try:
        rec = json.loads(text)
    except ValueError:
        rec = {}
    result = rec.get("result")
    if isinstance(result, dict):
        result = {k: v for k, v in result.items() if k not in BULKY_RESULT}
    return {"reason": rec.get("reason") or "", "fault": rec.get("fault") or "", "result": result}


def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def _strict_records(db: sqlite3.Connection) -> None:
    """Records written with non-finite numbers in them (``NaN``, not JSON) rewritten strict."""
    for task_id, rec in db.execute("SELECT id, record FROM tasks WHERE NOT json_valid(record)").fetchall():
        try:
            text = _strict(rec)
        except ValueError:  # not even Python's JSON: listed without a summary (``_summary``)
            continue
        db.execute("UPDATE tasks SET record = ? WHERE id = ?", (text, task_id))


def _fail_interrupted(db: sqlite3.Connection) -> int:
    """Tasks a crash cut short (pending or running) become failed, their path kept."""
    rows = db.execute("SELECT id, record FROM tasks WHERE status IN ('pending', 'running')").fetchall()
    for task_id, rec in rows:
        try:
            r = json.loads(rec)
        except ValueError:  # unreadable: its outcome is still told
            r = {}
        r.update(status="failed", reason="interrupted: the server stopped mid-task", fault="interrupted")
        db.execute(
            "UPDATE tasks SET status = 'failed', record = ?, updated = ? WHERE id = ?",
            (_strict(json.dumps(r)), time.time(), task_id),
        )
    return len(rows)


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
