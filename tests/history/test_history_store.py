"""The history writer: WAL, batches, retention by age and size, a corrupt file, a full disk."""

from __future__ import annotations

import logging
import sqlite3
import time
from pathlib import Path

import pytest

from app.history import store as store_mod
from app.history.queries import HistoryReader
from app.history.store import EventRow, HistoryStore, PositionRow

T0 = 1_800_000_000.0  # a Unix time (2027-01-15), to keep the numbers readable


def rows(n: int, t0: float = T0, dt: float = 0.2) -> list[PositionRow]:
    return [PositionRow(t0 + k * dt, 1, 100.0 + k % 10, 200.0, 5.0, dt) for k in range(n)]


def started(path: Path, **kw: object) -> HistoryStore:
    store = HistoryStore(path, **kw)  # type: ignore[arg-type]
    store.start()
    return store


def test_rows_are_written_in_wal_mode_and_survive_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "h.sqlite3"
    store = started(path, clock=lambda: T0 + 100)
    for row in rows(250):
        assert store.put_position(row)
    store.put_event(EventRow(T0 + 1, "desk", "entered", 1, "inside", "track 1 entered"))
    assert store.flush()
    status = store.status()
    assert status.state == "ok" and status.written_positions == 250
    assert status.written_events == 1 and status.dropped == 0
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    store.close()
    assert store.status().state == "closed"
    again = started(path, clock=lambda: T0 + 100)
    again.flush()
    page = HistoryReader(path).page(T0, T0 + 1000, 1000)
    assert len(page.positions) == 250 and page.events[0]["reason"] == "track 1 entered"
    again.close()


def test_a_batch_is_one_transaction(tmp_path: Path) -> None:
    # 1200 queued rows at once reach the database in ceil(1200 / 500) = 3 commits
    path = tmp_path / "h.sqlite3"
    commits: list[int] = []
    inserted = [0]

    def trace(sql: str) -> None:
        if sql.startswith("INSERT OR REPLACE INTO positions"):
            inserted[0] += 1
        elif sql == "COMMIT" and inserted[0]:  # a commit of a transaction with positions
            commits.append(inserted[0])
            inserted[0] = 0

    def counting(p: str) -> sqlite3.Connection:
        conn = store_mod.default_connect(p)
        conn.set_trace_callback(trace)
        return conn

    store = HistoryStore(path, connect=counting, clock=lambda: T0)
    for row in rows(1200):
        store.put_position(row)
    store.start()
    assert store.flush()
    assert store.status().written_positions == 1200
    assert commits == [500, 500, 200]
    store.close()


def test_a_full_queue_drops_and_counts(tmp_path: Path) -> None:
    store = HistoryStore(tmp_path / "h.sqlite3", queue_rows=10)  # not started: nothing drains
    dropped: list[int] = []
    store.on_drop = dropped.append
    accepted = [store.put_position(r) for r in rows(15)]
    assert accepted == [True] * 10 + [False] * 5
    assert store.status().dropped == 5 and sum(dropped) == 5


def test_retention_deletes_rows_older_than_the_retention(tmp_path: Path) -> None:
    path = tmp_path / "h.sqlite3"
    now = T0 + 40 * 86_400
    store = started(path, retention_days=30, clock=lambda: now)
    for day in (0, 5, 15, 25, 35):  # days after T0: 40, 35, 25, 15 and 5 days old
        store.put_position(PositionRow(T0 + day * 86_400, 1, 0, 0, None, 0.2))
        store.put_event(EventRow(T0 + day * 86_400, "z", "entered", 1, "inside", "r"))
    store.flush()
    store.close()
    conn = sqlite3.connect(path, isolation_level=None)
    deleted = HistoryStore(path, retention_days=30, clock=lambda: now).enforce_retention(conn)
    assert deleted == {"positions": 2, "events": 2}
    left = [r[0] for r in conn.execute("SELECT t_ms FROM positions ORDER BY t_ms")]
    assert left == [round((T0 + d * 86_400) * 1000) for d in (15, 25, 35)]


def test_retention_trims_the_oldest_positions_to_fit_the_size_cap(tmp_path: Path) -> None:
    path = tmp_path / "h.sqlite3"
    store = started(path, clock=lambda: T0 + 86_400, queue_rows=100_000)
    for row in rows(60_000):  # about 0.8 MB of rows (13 bytes a row)
        store.put_position(row)
    store.put_event(EventRow(T0, "z", "entered", 1, "inside", "the oldest event stays"))
    store.flush()
    store.close()
    before = path.stat().st_size
    conn = sqlite3.connect(path, isolation_level=None)
    cap_mb = 0.5
    trimmer = HistoryStore(path, max_mb=cap_mb, clock=lambda: T0 + 86_400)
    deleted = trimmer.enforce_retention(conn)
    assert deleted["events"] == 0 and deleted["positions"] > 0
    size = trimmer._size(conn)
    assert size <= cap_mb * 1024 * 1024
    conn.close()
    # the freed pages went back to the file system: the file itself fits under the cap
    assert path.stat().st_size <= cap_mb * 1024 * 1024 < before
    oldest, newest = sqlite3.connect(path).execute(
        "SELECT min(t_ms), max(t_ms) FROM positions").fetchone()
    assert newest == round(rows(60_000)[-1].t_s * 1000)  # the newest are kept
    assert oldest > round(T0 * 1000)


def test_a_corrupt_database_is_renamed_aside_and_a_fresh_one_started(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "history.sqlite3"
    path.write_bytes(b"this is not a database, it is a text file " * 200)
    with caplog.at_level(logging.ERROR, logger="app.history.store"):
        store = started(path, clock=lambda: T0)
        store.put_position(rows(1)[0])
        assert store.flush()
    status = store.status()
    assert status.state == "ok" and status.written_positions == 1
    assert status.renamed_aside == str(tmp_path / "history.sqlite3.corrupt-20270115T080000Z")
    assert Path(status.renamed_aside).read_bytes().startswith(b"this is not a database")
    assert any("unreadable" in r.message and "renamed it to" in r.message
               for r in caplog.records)
    store.close()


def full_disk_after(pages: int) -> store_mod.Connect:
    """Connections whose database cannot grow past ``pages`` pages of 512 bytes: SQLite
    then fails exactly as on a full disk (SQLITE_FULL, "database or disk is full")."""

    def connect(path: str) -> sqlite3.Connection:
        conn = store_mod.default_connect(path)
        conn.execute("PRAGMA page_size = 512")
        conn.execute(f"PRAGMA max_page_count = {pages}")
        return conn

    return connect


def test_a_full_disk_stops_history_and_counts_what_is_lost(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    store = started(tmp_path / "h.sqlite3", connect=full_disk_after(24), clock=lambda: T0)
    with caplog.at_level(logging.ERROR, logger="app.history.store"):
        for batch in range(10):
            for row in rows(100, T0 + batch * 100):
                store.put_position(row)
            store.flush()
    status = store.status()
    assert status.state == "stopped"
    assert "the disk is full" in status.detail
    assert 0 < status.written_positions < 1000
    assert status.written_positions + status.dropped == 1000
    assert sum("history stopped" in r.message for r in caplog.records) == 1  # said once
    store.close()


def test_history_resumes_after_the_disk_has_room_again(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(store_mod, "RETRY_S", 0.0)
    limit = {"pages": 24}

    def connect(path: str) -> sqlite3.Connection:
        return full_disk_after(limit["pages"])(path)

    store = started(tmp_path / "h.sqlite3", connect=connect, clock=lambda: T0)
    for row in rows(1000):
        store.put_position(row)
    store.flush()
    assert store.status().state == "stopped"
    limit["pages"] = 10_000  # space freed
    for row in rows(10, T0 + 5000):
        store.put_position(row)
    store.flush()
    status = store.status()
    assert status.state == "ok", status.detail
    page = HistoryReader(tmp_path / "h.sqlite3").page(T0 + 5000, T0 + 6000, 100)
    assert len(page.positions) == 10
    store.close()


def test_intervals_left_open_by_a_crash_are_closed_at_the_next_start(tmp_path: Path) -> None:
    path = tmp_path / "h.sqlite3"
    store = started(path, clock=lambda: T0 + 10)
    store.put_event(EventRow(T0 + 5, "desk", "entered", 3, "inside", "r"))
    store.put_event(EventRow(T0 + 5, "desk", "occupied", 3, "inside", "r"))
    store.close()  # a crash: nothing cleared the zone before the process ended
    again = started(path, clock=lambda: T0 + 100)
    again.flush()
    events = HistoryReader(path).page(T0, T0 + 200, 100).events
    assert [(e["event"], e["cause"]) for e in events] == [
        ("entered", "inside"), ("occupied", "inside"), ("left", "restart"),
        ("cleared", "restart")]
    assert events[-1]["t"] == T0 + 10  # the last time the crashed run wrote
    again.close()


def test_the_writer_enforces_retention_by_itself(tmp_path: Path) -> None:
    # rows 40 days old, then a store with a 30-day retention started on that file: its
    # writer thread trims at start (and every minute), without anyone asking
    path = tmp_path / "h.sqlite3"
    old = started(path, clock=lambda: T0)
    for row in rows(10):
        old.put_position(row)
    old.flush()
    old.close()
    later = started(path, retention_days=30, clock=lambda: T0 + 40 * 86_400)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and HistoryReader(path).page(T0, T0 + 100, 100).positions:
        time.sleep(0.05)
    assert HistoryReader(path).page(T0, T0 + 100, 100).positions == []
    later.close()
