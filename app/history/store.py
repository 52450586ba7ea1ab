"""The history database: one SQLite file in WAL mode, written by one thread in batches.

The event loop only ever calls :meth:`HistoryStore.put_position` / :meth:`put_event`,
which append to a bounded queue and never block: when the queue is full the item is
dropped and counted. The writer thread owns the only writing connection; it inserts in
batches (one transaction per second or per :data:`BATCH_ROWS` rows), enforces retention by
age and by size every :data:`RETENTION_EVERY_S`, and survives its disk:

* a database that cannot be opened or read as SQLite (corrupt, or not a database at all)
  is renamed aside (``history.sqlite3.corrupt-<UTC time>``) with an ERROR log line saying
  so, and a fresh one is started;
* a full disk (or any other write failure) stops history: the rows of the failed batch
  and everything queued while stopped are dropped and counted, the state says why, and a
  new attempt is made every :data:`RETRY_S`. Tracking never waits for any of it.

Readers (:mod:`app.history.queries`) open their own read-only connections; WAL lets them
read while the writer writes.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import sqlite3
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
BATCH_ROWS = 500
FLUSH_S = 1.0
"""Queued rows reach the database within this long."""
QUEUE_ROWS = 20_000
"""Rows the event loop may queue for the writer (minutes of positions at 60 Hz)."""
RETENTION_EVERY_S = 60.0
RETRY_S = 30.0
"""After a failed write, history stays stopped this long before trying again."""
TRIM_TARGET = 0.9
"""A database over its size cap is trimmed to this share of the cap."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS positions (
    t_ms INTEGER NOT NULL,      -- Unix time, ms
    track INTEGER NOT NULL,
    x_mm INTEGER NOT NULL,
    y_mm INTEGER NOT NULL,
    sigma_mm INTEGER,           -- 1-sigma radius, mm (NULL: unknown)
    dt_ms INTEGER NOT NULL,     -- time this sample stands for (one downsampling period)
    PRIMARY KEY (t_ms, track)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY,
    t_ms INTEGER NOT NULL,
    zone TEXT NOT NULL,
    kind TEXT NOT NULL,         -- entered | left | occupied | cleared
    track INTEGER,
    cause TEXT NOT NULL,
    reason TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS events_by_time ON events (t_ms);
CREATE TABLE IF NOT EXISTS zones (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    kind TEXT NOT NULL,
    updated_ms INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""

Connect = Callable[[str], sqlite3.Connection]


def _vacuum(conn: sqlite3.Connection) -> None:
    """Give free pages back to the file system. ``executescript`` runs the pragma to the
    end; ``execute`` would step it once, which frees a single page."""
    conn.executescript("PRAGMA incremental_vacuum;")


def default_connect(path: str) -> sqlite3.Connection:
    """The writer's connection (autocommit off; transactions are explicit)."""
    return sqlite3.connect(path, timeout=5.0, isolation_level=None, check_same_thread=False)


@dataclass(frozen=True)
class PositionRow:
    t_s: float
    track: int
    x_mm: float
    y_mm: float
    sigma_mm: float | None
    dt_s: float


@dataclass(frozen=True)
class EventRow:
    t_s: float
    zone: str
    kind: str
    track: int | None
    cause: str
    reason: str


@dataclass(frozen=True)
class ZoneRow:
    id: str
    name: str
    kind: str


@dataclass(frozen=True)
class HistoryStatus:
    """What ``/api/health`` and the metrics say about history."""

    state: str
    """``starting``, ``ok``, ``stopped`` (a write failed: see ``detail``), ``closed``,
    ``read_only`` (a replay)."""
    detail: str
    path: str
    queued: int
    written_positions: int
    written_events: int
    dropped: int
    """Rows lost: queue full, or the batch of a failed write, or queued while stopped."""
    db_bytes: int | None
    renamed_aside: str | None


def _is_corrupt(exc: sqlite3.Error) -> bool:
    """True for "this file is not (or no longer) a readable SQLite database"."""
    name = getattr(exc, "sqlite_errorname", "") or ""
    text = str(exc).lower()
    return name.startswith(("SQLITE_CORRUPT", "SQLITE_NOTADB")) or "malformed" in text \
        or "not a database" in text


class HistoryStore:
    """The writer side of the history database (see the module docstring)."""

    def __init__(self, path: Path, *, retention_days: float = 30.0, max_mb: float = 200.0,
                 connect: Connect = default_connect, queue_rows: int = QUEUE_ROWS,
                 clock: Callable[[], float] = time.time) -> None:
        self.path = path
        self.retention_s = retention_days * 86_400.0
        self.max_bytes = int(max_mb * 1024 * 1024)
        self.connect = connect
        """Opens the writing connection (the boundary to the disk; tests swap it)."""
        self._clock = clock
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_rows)
        self._thread: threading.Thread | None = None
        self._conn: sqlite3.Connection | None = None
        self._lock = threading.Lock()
        self._state = "starting"
        self._detail = "opening the database"
        self._written_positions = 0
        self._written_events = 0
        self._dropped = 0
        self._db_bytes: int | None = None
        self._renamed: str | None = None
        self._retry_at = 0.0
        self._next_retention = 0.0
        self.on_drop: Callable[[int], None] | None = None

    # -- the event loop's side: never blocks --------------------------------------------

    def put_position(self, row: PositionRow) -> bool:
        return self._put(row)

    def put_event(self, row: EventRow) -> bool:
        return self._put(row)

    def put_zones(self, rows: Sequence[ZoneRow]) -> bool:
        return self._put(tuple(rows))

    def _put(self, item: Any) -> bool:
        try:
            self._queue.put_nowait(item)
            return True
        except queue.Full:
            self._count_dropped(1)
            return False

    def _count_dropped(self, n: int) -> None:
        with self._lock:
            self._dropped += n
        if self.on_drop is not None and n:
            self.on_drop(n)

    def status(self) -> HistoryStatus:
        with self._lock:
            return HistoryStatus(self._state, self._detail, str(self.path), self._queue.qsize(),
                                 self._written_positions, self._written_events, self._dropped,
                                 self._db_bytes, self._renamed)

    def read_only(self, detail: str) -> None:
        """Never write (the writer is not started); the status says why."""
        self._set_state("read_only", detail)

    def _set_state(self, state: str, detail: str) -> None:
        with self._lock:
            self._state, self._detail = state, detail

    # -- life cycle ---------------------------------------------------------------------

    def start(self) -> None:
        """Start the writer thread (it opens or creates the database itself)."""
        self._thread = threading.Thread(target=self._run, name="history-writer", daemon=True)
        self._thread.start()

    def flush(self, timeout_s: float = 10.0) -> bool:
        """Wait until everything queued so far is written (or dropped); False on timeout."""
        if self._thread is None or not self._thread.is_alive():
            return False
        done = threading.Event()
        try:
            self._queue.put(done, timeout=timeout_s)
        except queue.Full:
            return False
        return done.wait(timeout_s)

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, then stop the thread and close the database."""
        if self._thread is None:
            return
        with contextlib.suppress(queue.Full):
            self._queue.put(None, timeout=timeout_s)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.error("history writer did not stop within %.0f s", timeout_s)
        self._thread = None

    # -- the writer thread --------------------------------------------------------------

    def _run(self) -> None:
        self._open_or_replace()
        pending: list[Any] = []
        first_at: float | None = None
        running = True
        while running:
            timeout = FLUSH_S if first_at is None else max(0.0, first_at + FLUSH_S
                                                           - time.monotonic())
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = "tick"
            if item is None:
                running = False
            elif isinstance(item, threading.Event):
                self._write(pending)
                pending, first_at = [], None
                item.set()
                continue
            elif item != "tick":
                pending.append(item)
                if first_at is None:
                    first_at = time.monotonic()
            due = first_at is not None and time.monotonic() - first_at >= FLUSH_S
            if pending and (not running or len(pending) >= BATCH_ROWS or due):
                self._write(pending)
                pending, first_at = [], None
            if running and time.monotonic() >= self._next_retention:
                self._retention()
        self._close_connection()
        self._set_state("closed", "the service stopped")

    def _open_or_replace(self) -> None:
        """Open the database; rename a corrupt one aside and start afresh."""
        try:
            self._open()
        except sqlite3.Error as exc:
            if _is_corrupt(exc):
                self._rename_aside(exc)
                try:
                    self._open()
                except sqlite3.Error as again:
                    self._stop(f"cannot create a fresh database at {self.path}: {again}")
            else:
                self._stop(f"cannot open {self.path}: {exc}")
        except OSError as exc:
            self._stop(f"cannot open {self.path}: {exc.strerror or exc}")

    def _open(self) -> None:
        self._close_connection()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        conn = self.connect(str(self.path))
        try:
            fresh = conn.execute("PRAGMA page_count").fetchone()[0] == 0
            if fresh:
                conn.execute("PRAGMA auto_vacuum = INCREMENTAL")
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA synchronous = NORMAL")
            conn.execute("PRAGMA journal_size_limit = 4194304")
            check = conn.execute("PRAGMA quick_check").fetchone()[0]
            if check != "ok":
                raise sqlite3.DatabaseError(f"database disk image is malformed: {check}")
            conn.executescript(_SCHEMA)
            conn.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)",
                         (str(SCHEMA_VERSION),))
        except BaseException:
            conn.close()
            raise
        self._conn = conn
        self._close_dangling(conn)
        self._db_bytes = self._size(conn)
        self._retry_at = 0.0
        self._set_state("ok", f"writing to {self.path}")
        log.info("history database %s (%s)", self.path, "new" if fresh else "opened")

    def _rename_aside(self, exc: sqlite3.Error) -> None:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(self._clock()))
        aside = self.path.with_name(f"{self.path.name}.corrupt-{stamp}")
        self._close_connection()
        for suffix in ("", "-wal", "-shm"):
            src = Path(str(self.path) + suffix)
            if src.exists():
                with contextlib.suppress(OSError):
                    src.replace(Path(str(aside) + suffix))
        with self._lock:
            self._renamed = str(aside)
        log.error("history database %s is unreadable (%s): renamed it to %s and started a "
                  "fresh one; the old file is kept for inspection", self.path, exc, aside)

    def _stop(self, detail: str) -> None:
        """Stop writing until ``RETRY_S`` has passed (tracking goes on regardless)."""
        if self._state != "stopped":
            log.error("history stopped: %s; tracking continues, history retries every "
                      "%.0f s", detail, RETRY_S)
        self._close_connection()
        self._retry_at = time.monotonic() + RETRY_S
        self._set_state("stopped", detail)

    def _close_connection(self) -> None:
        if self._conn is not None:
            with contextlib.suppress(sqlite3.Error):
                self._conn.close()
            self._conn = None

    def _write(self, items: list[Any]) -> None:
        """Insert one batch in one transaction; a failure drops the batch and stops history."""
        if not items:
            return
        rows = [i for i in items if not isinstance(i, tuple)]
        if self._conn is None:
            if time.monotonic() < self._retry_at:
                self._count_dropped(len(rows))
                return
            self._open_or_replace()
            if self._conn is None:
                self._count_dropped(len(rows))
                return
        positions = [(round(r.t_s * 1000), r.track, round(r.x_mm), round(r.y_mm),
                      None if r.sigma_mm is None else round(r.sigma_mm), round(r.dt_s * 1000))
                     for r in items if isinstance(r, PositionRow)]
        events = [(round(r.t_s * 1000), r.zone, r.kind, r.track, r.cause, r.reason)
                  for r in items if isinstance(r, EventRow)]
        zones = [(z.id, z.name, z.kind, round(self._clock() * 1000))
                 for i in items if isinstance(i, tuple) for z in i]
        conn = self._conn
        try:
            conn.execute("BEGIN")
            conn.executemany("INSERT OR REPLACE INTO positions VALUES (?, ?, ?, ?, ?, ?)",
                             positions)
            conn.executemany("INSERT INTO events (t_ms, zone, kind, track, cause, reason) "
                             "VALUES (?, ?, ?, ?, ?, ?)", events)
            conn.executemany("INSERT OR REPLACE INTO zones VALUES (?, ?, ?, ?)", zones)
            conn.execute("INSERT OR REPLACE INTO meta VALUES ('alive_ms', ?)",
                         (str(round(self._clock() * 1000)),))
            conn.execute("COMMIT")
        except sqlite3.Error as exc:
            with contextlib.suppress(sqlite3.Error):
                conn.execute("ROLLBACK")
            self._count_dropped(len(rows))
            self._on_write_error(exc)
            return
        with self._lock:
            self._written_positions += len(positions)
            self._written_events += len(events)
        if self._state != "ok":
            self._set_state("ok", f"writing to {self.path}")

    def _on_write_error(self, exc: sqlite3.Error) -> None:
        if _is_corrupt(exc):
            self._rename_aside(exc)
            self._open_or_replace()
            return
        text = str(exc)
        if "full" in text.lower():
            text = f"the disk is full ({exc}); free space, history resumes by itself"
        self._stop(f"writing to {self.path} failed: {text}")

    def _close_dangling(self, conn: sqlite3.Connection) -> None:
        """After a crash, close what the last run left open (``left``/``cleared``, cause
        ``restart``) at the last time it wrote, so every interval in the file has an end."""
        row = conn.execute("SELECT value FROM meta WHERE key = 'alive_ms'").fetchone()
        last_ms = int(row[0]) if row else conn.execute(
            "SELECT max(t_ms) FROM events").fetchone()[0]
        if last_ms is None:
            return
        open_members = conn.execute(
            "SELECT zone, track FROM events e WHERE kind IN ('entered', 'left') AND id = "
            "(SELECT max(id) FROM events WHERE zone = e.zone AND track IS e.track AND kind IN "
            "('entered', 'left')) AND kind = 'entered'").fetchall()
        open_zones = conn.execute(
            "SELECT zone, track FROM events e WHERE kind IN ('occupied', 'cleared') AND id = "
            "(SELECT max(id) FROM events WHERE zone = e.zone AND kind IN "
            "('occupied', 'cleared')) AND kind = 'occupied'").fetchall()
        if not open_members and not open_zones:
            return
        text = "the service stopped without closing this (crash or power loss); closed at " \
               "the last time history was written"
        rows = [(last_ms, z, "left", t, "restart", f"track {t} left: {text}")
                for z, t in open_members]
        rows += [(last_ms, z, "cleared", t, "restart", f"cleared: {text}") for z, t in open_zones]
        conn.execute("BEGIN")
        conn.executemany("INSERT INTO events (t_ms, zone, kind, track, cause, reason) VALUES "
                         "(?, ?, ?, ?, ?, ?)", rows)
        conn.execute("COMMIT")
        log.warning("history: closed %d zone interval(s) left open by the previous run",
                    len(open_zones))

    # -- retention ----------------------------------------------------------------------

    @staticmethod
    def _size(conn: sqlite3.Connection) -> int:
        """Bytes the database's pages hold (free pages excluded)."""
        page = conn.execute("PRAGMA page_size").fetchone()[0]
        count = conn.execute("PRAGMA page_count").fetchone()[0]
        free = conn.execute("PRAGMA freelist_count").fetchone()[0]
        return int(page * (count - free))

    def _retention(self) -> None:
        self._next_retention = time.monotonic() + RETENTION_EVERY_S
        if self._conn is None:
            return
        try:
            self.enforce_retention(self._conn)
        except sqlite3.Error as exc:
            self._on_write_error(exc)

    def enforce_retention(self, conn: sqlite3.Connection) -> dict[str, int]:
        """Delete rows older than the retention, then the oldest positions (events only when
        no positions are left) until the data fits in ``TRIM_TARGET`` of the size cap;
        give the freed pages back to the file system. Returns the rows deleted."""
        cutoff_ms = round((self._clock() - self.retention_s) * 1000)
        deleted = {"positions": 0, "events": 0}
        conn.execute("BEGIN")
        deleted["positions"] += conn.execute("DELETE FROM positions WHERE t_ms < ?",
                                             (cutoff_ms,)).rowcount
        deleted["events"] += conn.execute("DELETE FROM events WHERE t_ms < ?",
                                          (cutoff_ms,)).rowcount
        conn.execute("COMMIT")
        for _ in range(20):  # each pass removes the excess share; a few passes converge
            used = self._size(conn)
            if used <= self.max_bytes:
                break
            share = 1.0 - TRIM_TARGET * self.max_bytes / used
            for table in ("positions", "events"):
                n = conn.execute(f"SELECT count(*) FROM {table}").fetchone()[0]
                if n == 0:
                    continue
                k = max(1, int(n * share))
                cut = conn.execute(f"SELECT t_ms FROM {table} ORDER BY t_ms LIMIT 1 OFFSET ?",
                                   (min(k, n - 1),)).fetchone()[0]
                conn.execute("BEGIN")
                gone = conn.execute(f"DELETE FROM {table} WHERE t_ms < ?", (cut,)).rowcount
                if gone == 0:  # every row at one instant: take them all
                    gone = conn.execute(f"DELETE FROM {table}").rowcount
                conn.execute("COMMIT")
                deleted[table] += gone
                break
            _vacuum(conn)
        if deleted["positions"] or deleted["events"]:
            _vacuum(conn)
            conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            log.info("history retention: deleted %d positions and %d events",
                     deleted["positions"], deleted["events"])
        self._db_bytes = self._size(conn)
        return deleted
