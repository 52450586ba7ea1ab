"""Reading the history database: pages of positions and events, heatmap, occupancy, CSV.

Each call opens its own read-only connection (WAL: readers never wait for the writer) and
blocks, so the API runs these in a worker thread. Times in and out are Unix seconds;
the database keeps milliseconds.
"""

from __future__ import annotations

import csv
import io
import math
import sqlite3
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

HOUR_S = 3600


class HistoryUnavailable(Exception):
    """The database cannot be read right now (the message says why)."""


@dataclass(frozen=True)
class Page:
    positions: list[dict[str, object]]
    events: list[dict[str, object]]
    next_since: float | None
    """Pass as ``since`` for the next page; None when this page reaches ``until``."""


@dataclass(frozen=True)
class HeatCell:
    x_mm: int
    y_mm: int
    seconds: float


@dataclass
class ZoneOccupancy:
    id: str
    name: str
    occupied_s: float = 0.0
    span_s: float = 0.0
    hours: list[tuple[int, float, float]] = field(default_factory=list)
    """(hour start in Unix s, occupied s, seconds of that hour inside the range)."""


def _ms(t_s: float) -> int:
    return round(t_s * 1000)


class HistoryReader:
    """Read-only queries on one database file."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def _connect(self) -> sqlite3.Connection | None:
        if not self.path.exists():
            return None
        uri = self.path.resolve().as_uri() + "?mode=ro"
        try:
            conn = sqlite3.connect(uri, uri=True, timeout=5.0, check_same_thread=False)
            conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
        except sqlite3.Error as exc:
            raise HistoryUnavailable(f"cannot read {self.path}: {exc}") from None
        return conn

    def check(self) -> None:
        """Raise :class:`HistoryUnavailable` when the database exists but cannot be read."""
        conn = self._connect()
        if conn is not None:
            conn.close()

    def _query(self, sql: str, args: tuple[Any, ...]) -> list[tuple[Any, ...]]:
        conn = self._connect()
        if conn is None:
            return []
        try:
            return conn.execute(sql, args).fetchall()
        except sqlite3.Error as exc:
            if "no such table" in str(exc):
                return []
            raise HistoryUnavailable(f"cannot read {self.path}: {exc}") from None
        finally:
            conn.close()

    def page(self, since_s: float, until_s: float, limit: int, what: str = "both") -> Page:
        """Positions and events in [since, until), at most ``limit`` of each, oldest first.

        A page ends where either list would exceed ``limit``; both lists cover the same
        time span, so following ``next_since`` yields every row exactly once. ``what``
        (``both``, ``positions``, ``events``) leaves the other list empty.
        """
        lo, hi = _ms(since_s), _ms(until_s)
        pos = [] if what == "events" else self._query(
            "SELECT t_ms, track, x_mm, y_mm, sigma_mm FROM positions WHERE t_ms >= ? AND "
            "t_ms < ? ORDER BY t_ms, track LIMIT ?", (lo, hi, limit + 1))
        ev = [] if what == "positions" else self._query(
            "SELECT t_ms, zone, kind, track, cause, reason FROM events WHERE t_ms >= ? AND "
            "t_ms < ? ORDER BY t_ms, id LIMIT ?", (lo, hi, limit + 1))
        end = hi
        for rows in (pos, ev):
            if len(rows) > limit:
                end = min(end, int(rows[limit][0]))
        if end <= lo:  # more than `limit` rows at one instant: that instant is one page
            end = lo + 1
            pos = [] if what == "events" else self._query(
                "SELECT t_ms, track, x_mm, y_mm, sigma_mm FROM positions WHERE t_ms = ? "
                "ORDER BY track", (lo,))
            ev = [] if what == "positions" else self._query(
                "SELECT t_ms, zone, kind, track, cause, reason FROM events WHERE t_ms = ? "
                "ORDER BY id", (lo,))
        positions = [{"t": int(t) / 1000, "track": k, "x_mm": x, "y_mm": y, "sigma_mm": s}
                     for t, k, x, y, s in pos if int(t) < end]
        events = [{"t": int(t) / 1000, "zone": z, "event": kind, "track": k, "cause": c,
                   "reason": r}
                  for t, z, kind, k, c, r in ev if int(t) < end]
        return Page(positions, events, None if end >= hi else end / 1000)

    def heatmap(self, since_s: float, until_s: float, cell_mm: int) -> list[HeatCell]:
        """Seconds a track spent in each ``cell_mm`` square (lower-left corners, mm)."""
        c = int(cell_mm)
        # floor division that rounds toward minus infinity for negative coordinates too
        rows = self._query(
            "SELECT ix, iy, sum(dt_ms) FROM (SELECT (x_mm - ((x_mm % ?) + ?) % ?) / ? AS ix, "
            "(y_mm - ((y_mm % ?) + ?) % ?) / ? AS iy, dt_ms FROM positions "
            "WHERE t_ms >= ? AND t_ms < ?) GROUP BY ix, iy ORDER BY ix, iy",
            (c, c, c, c, c, c, c, c, _ms(since_s), _ms(until_s)))
        return [HeatCell(int(ix) * c, int(iy) * c, int(ms) / 1000)
                for ix, iy, ms in rows]

    def occupancy(self, since_s: float, until_s: float, names: Mapping[str, str],
                  now_s: float | None = None) -> list[ZoneOccupancy]:
        """Occupied time per zone and per clock hour in [since, until), from the events.

        ``names`` are the running zones (id -> name); zones that only appear in the
        history are added with their stored names. Time after ``now_s`` does not count.
        """
        now_s = time.time() if now_s is None else now_s
        end_s = min(until_s, now_s)
        lo = _ms(since_s)
        before = self._query(
            "SELECT zone, kind FROM events e WHERE kind IN ('occupied', 'cleared') AND id = "
            "(SELECT max(id) FROM events WHERE zone = e.zone AND kind IN ('occupied', "
            "'cleared') AND t_ms < ?)", (lo,))
        during = self._query(
            "SELECT t_ms, zone, kind FROM events WHERE kind IN ('occupied', 'cleared') AND "
            "t_ms >= ? AND t_ms < ? ORDER BY t_ms, id", (lo, _ms(until_s)))
        stored = dict(self._query("SELECT id, name FROM zones", ()))
        ids = list(names) + sorted({str(z) for _, z, _ in during} - set(names))
        ids += sorted({str(z) for z, k in before if k == "occupied"} - set(ids))
        open_at: dict[str, float | None] = {z: None for z in ids}
        for zone, kind in before:
            if kind == "occupied" and str(zone) in open_at:
                open_at[str(zone)] = since_s
        intervals: dict[str, list[tuple[float, float]]] = {z: [] for z in ids}
        for t_ms, zone, kind in during:
            z, t = str(zone), int(t_ms) / 1000
            start = open_at[z]
            if kind == "occupied" and start is None:
                open_at[z] = t
            elif kind == "cleared" and start is not None:
                intervals[z].append((start, t))
                open_at[z] = None
        for z, start in open_at.items():
            if start is not None and start < end_s:
                intervals[z].append((start, end_s))
        out = []
        first_hour = math.floor(since_s / HOUR_S) * HOUR_S
        for z in ids:
            occ = ZoneOccupancy(z, names.get(z) or str(stored.get(z, z)))
            hour = first_hour
            while hour < until_s:
                a, b = max(hour, since_s), min(hour + HOUR_S, until_s, max(now_s, since_s))
                span = max(0.0, b - a)
                busy = sum(max(0.0, min(e, b) - max(s, a)) for s, e in intervals[z])
                occ.hours.append((int(hour), busy, span))
                occ.occupied_s += busy
                occ.span_s += span
                hour += HOUR_S
            out.append(occ)
        return out

    def export_csv(self, since_s: float, until_s: float, what: str) -> Iterator[str]:
        """CSV text in chunks: ``positions`` or ``events`` in [since, until), oldest first."""
        conn = self._connect()
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        if what == "positions":
            writer.writerow(["t", "utc", "track", "x_mm", "y_mm", "sigma_mm"])
            sql = ("SELECT t_ms, track, x_mm, y_mm, sigma_mm FROM positions WHERE t_ms >= ? "
                   "AND t_ms < ? ORDER BY t_ms, track")
        else:
            writer.writerow(["t", "utc", "zone", "event", "track", "cause", "reason"])
            sql = ("SELECT t_ms, zone, kind, track, cause, reason FROM events WHERE t_ms >= ? "
                   "AND t_ms < ? ORDER BY t_ms, id")
        yield out.getvalue()
        if conn is None:
            return
        try:
            cursor = conn.execute(sql, (_ms(since_s), _ms(until_s)))
            while rows := cursor.fetchmany(2000):
                out.seek(0)
                out.truncate()
                for row in rows:
                    t = int(row[0]) / 1000
                    stamp = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + \
                        f".{int(row[0]) % 1000:03d}Z"
                    writer.writerow([f"{t:.3f}", stamp, *row[1:]])
                yield out.getvalue()
        except sqlite3.Error as exc:
            if "no such table" not in str(exc):
                raise HistoryUnavailable(f"cannot read {self.path}: {exc}") from None
        finally:
            conn.close()
