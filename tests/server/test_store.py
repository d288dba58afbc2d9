"""The task store on its own: a database that cannot be opened for writing at start-up (docs/SAFETY.md,
property 31) leaves the store up, saying why, showing what the file holds, and writing once it can."""

from __future__ import annotations

import math
import sqlite3
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import server.store as store_module
from server.store import StoreError, TaskStore


def _until(cond: Callable[[], Any], timeout: float = 10.0) -> None:
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.02)


def _read_only_connect(path: Path | str, timeout: float) -> sqlite3.Connection:
    """What SQLite gives for a read-only file or disk (the tests may run as root, who writes through file
    permissions, so a chmod would not do)."""
    return sqlite3.connect(
        f"file:{path}?mode=ro", uri=True, timeout=timeout, check_same_thread=False, isolation_level=None
    )


def test_a_store_that_writes_keeps_its_records_across_a_restart(tmp_path: Path) -> None:
    db = tmp_path / "tasks.db"
    s = TaskStore(db)
    assert s.failure is None and s.interrupted == 0
    s.create("a", "retract", {"mm": 1.0})
    s.create("b", "retract", {"mm": 2.0})
    s.update("a", "done", {"status": "done"}, final=True)
    assert s.flush(5.0)
    s.close()
    s = TaskStore(db)
    try:
        assert s.interrupted == 1  # b never ended: a crash cut it short
        assert s.get("a")["status"] == "done"
        b = s.get("b")
        assert b["status"] == "failed" and b["record"]["fault"] == "interrupted"
        assert [r["id"] for r in s.list()] == ["b", "a"]
    finally:
        s.close()


def test_a_database_that_cannot_be_made_leaves_the_store_up_saying_why_until_it_can(tmp_path: Path) -> None:
    """The folder for the database cannot be made (a file is in its way): the store starts, refuses to
    create a task with the reason, reads nothing, and once the way is clear opens and writes."""
    blocker = tmp_path / "data"
    blocker.write_text("not a folder")
    s = TaskStore(blocker / "tasks.db")
    try:
        assert s.failure is not None and "cannot be opened for writing" in s.failure
        assert s.list() == [] and s.get("x") is None
        with pytest.raises(StoreError):
            s.create("x", "retract", {"mm": 1.0})
        blocker.unlink()
        _until(lambda: s.failure is None)  # the writer's retry, with backoff of at most 2 s
        s.create("x", "retract", {"mm": 1.0})
        s.update("x", "done", {"status": "done"}, final=True)
        assert s.flush(5.0)
    finally:
        s.close()
    c = sqlite3.connect(blocker / "tasks.db")
    assert c.execute("SELECT status FROM tasks WHERE id = 'x'").fetchone() == ("done",)
    c.close()


def test_a_read_only_database_at_start_up_shows_its_records_and_writes_once_writable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A read-only database file with records (one cut short by a crash): the store starts on it, shows
    the records as they are, says why it cannot write; once the file is writable it fails the cut-short
    task as interrupted and takes new ones."""
    db = tmp_path / "tasks.db"
    s = TaskStore(db)
    s.create("old", "retract", {"mm": 1.0})
    s.update("old", "done", {"status": "done"}, final=True)
    s.create("cut", "navigate", {"u": 1.0, "v": 2.0})
    assert s.flush(5.0)
    s.close()
    c = sqlite3.connect(db)  # as an older version wrote it: a non-finite number, not strict JSON
    c.execute("UPDATE tasks SET record = ? WHERE id = 'old'", ('{"reason": "", "result": {"r": NaN}}',))
    c.execute("PRAGMA user_version = 0")
    c.commit()
    c.close()
    monkeypatch.setattr(store_module, "_connect", _read_only_connect)
    s = TaskStore(db)
    try:
        assert s.failure is not None and "readonly" in s.failure, s.failure
        assert s.interrupted == 0  # nothing can be failed yet
        assert {r["id"]: r["status"] for r in s.list()} == {"old": "done", "cut": "pending"}
        assert math.isnan(s.list()[1]["record"]["result"]["r"])  # summarized in Python (not strict JSON)
        with pytest.raises(StoreError):
            s.create("new", "retract", {"mm": 1.0})
        monkeypatch.undo()  # the file is writable again
        _until(lambda: s.failure is None)
        assert s.interrupted == 1 and s.get("cut")["status"] == "failed"
        assert s.get("old")["record"]["result"] == {"r": None}  # made strict once writable
        s.create("new", "retract", {"mm": 1.0})
        assert s.get("new")["status"] == "pending"
    finally:
        s.close()


def test_a_listing_reads_each_records_summary_only(tmp_path: Path) -> None:
    """A listing (and the count) never decodes a record's path, plans and predictions: each row carries
    its reason, fault and result, less a localization's points and pixels; a final record still waiting
    for the writer is listed the same way."""
    s = TaskStore(tmp_path / "tasks.db")
    try:
        record = {
            "status": "done",
            "reason": "",
            "fault": "",
            "result": {
                "centre": [0.0, 0.0, 0.0],
                "radius": 12.0,
                "points": [[1.0, 2.0, 3.0]],
                "pixels": [[4, 5]],
            },
            "path": [[0.0, 1.0, 2.0, 3.0]] * 1000,
            "plans": [{"N": 10}],
        }
        s.create("a", "localize", {})
        s.update("a", "done", record, final=True)
        assert s.flush(5.0)
        s.create("b", "retract", {"mm": 1.0})
        s.create("c", "retract", {"mm": 2.0})  # not started: its record is empty
        with s._wlock:  # the writer waits on its connection: b's final record waits with it
            s.update(
                "b",
                "refused",
                {"reason": "too far", "fault": "", "result": {}, "path": [[0.0] * 4]},
                final=True,
            )
            rows = {r["id"]: r for r in s.list()}
        assert rows["a"]["record"] == {
            "reason": "",
            "fault": "",
            "result": {"centre": [0.0, 0.0, 0.0], "radius": 12.0},
        }
        assert rows["b"]["status"] == "refused" and rows["b"]["record"] == {
            "reason": "too far",
            "fault": "",
            "result": {},
        }
        assert rows["c"]["status"] == "pending"
        assert rows["c"]["record"] == {"reason": "", "fault": "", "result": None}
        assert s.count() == 3
        assert len(s.get("a")["record"]["path"]) == 1000  # one task is read whole
    finally:
        s.close()


def test_non_finite_numbers_are_stored_as_null_and_old_records_with_them_are_made_strict(
    tmp_path: Path,
) -> None:
    """A record with NaN or infinity (a pixel off the retina has no retina point) is written as strict
    JSON, a null in their place (as clients get it), so that a listing's SQL can read it; a database
    whose records were written with ``NaN`` in them is made strict when it opens."""
    db = tmp_path / "tasks.db"
    s = TaskStore(db)
    s.create("a", "localize", {})
    s.update(
        "a", "done", {"reason": "", "fault": "", "result": {"r": math.inf}, "d": [math.nan, 1.0]}, final=True
    )
    assert s.flush(5.0)
    assert s.get("a")["record"]["d"] == [None, 1.0] and s.list()[0]["record"]["result"] == {"r": None}
    s.close()
    c = sqlite3.connect(db)
    c.execute("UPDATE tasks SET record = ? WHERE id = 'a'", ('{"reason": "old", "result": {"r": NaN}}',))
    c.execute("INSERT INTO tasks VALUES ('b', 2, 'retract', 'done', '{}', 'not json', 0, 0)")
    c.execute("PRAGMA user_version = 0")  # as an older version left it
    c.commit()
    c.close()
    s = TaskStore(db)
    try:
        rows = {r["id"]: r["record"] for r in s.list()}
        assert rows["a"] == {"reason": "old", "fault": "", "result": {"r": None}}
        assert rows["b"] == {"reason": "", "fault": "", "result": None}  # unreadable: listed, no summary
    finally:
        s.close()
