"""History: the write cost per frame at the full chip rate, and how fast the file grows.

* ``enqueue_per_frame_us``: what the event loop pays per frame (the recorder decides
  whether to keep the position and puts it on the writer's queue), storing every frame of
  a 60 Hz chip (``rate_hz = 60``).
* ``writer_us_per_row``: the writer thread's time per stored row, batched as in service
  (500 rows a transaction), and the share of one core that 60 rows a second cost.
* ``growth``: bytes per stored row in the file, and megabytes per day at the default
  5 Hz for a day with someone in view all the time (an upper bound: nothing is stored for
  an empty room), plus the zone events of a busy day; days until the 200 MB cap.
"""

from __future__ import annotations

import sqlite3
import tempfile
import time
from pathlib import Path

import numpy as np

from app.benchmarks.framework import BenchOptions, Figures, benchmark, time_call
from app.history.recorder import HistoryRecorder
from app.history.store import EventRow, HistoryStore, PositionRow
from app.zones.runtime import ZoneUpdate
from tracking.zones import Observation

DAY_S = 86_400
DEFAULT_RATE_HZ = 5.0


def _walk(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0, 12, (n, 2)), axis=0) % 900 + 30


@benchmark("history")
def history(options: BenchOptions) -> Figures:
    """History enqueue per frame at 60 Hz, writer cost per row, database growth per day."""
    repeats = 200 if options.quick else 5000
    rows = 6_000 if options.quick else 60_000
    with tempfile.TemporaryDirectory() as tmp:
        return {"enqueue_per_frame_us": _enqueue(Path(tmp) / "q.sqlite3", repeats),
                "writer": _writer(Path(tmp) / "w.sqlite3", rows),
                "growth": _growth(Path(tmp) / "g.sqlite3", rows)}


def _enqueue(path: Path, repeats: int) -> Figures:
    store = HistoryStore(path, queue_rows=repeats + 1000)  # not started: measure the put
    recorder = HistoryRecorder(store, rate_hz=60.0)
    xy = _walk(repeats + 100)
    clock = iter(range(10**9))

    def frame() -> None:
        k = next(clock)
        x, y = xy[k % len(xy)]
        recorder(ZoneUpdate(1.8e9 + k / 60.0, (), (), (), (Observation(1, x, y, 5.0),)))

    return time_call(frame, repeats=repeats, warmup=50)


def _fill(store: HistoryStore, n: int, rate_hz: float) -> float:
    """Queue ``n`` positions (a walk at ``rate_hz``) and wait until written; seconds."""
    xy = _walk(n)
    sigma = np.random.default_rng(4).uniform(3, 20, n)
    start = time.perf_counter()
    for k in range(n):
        store.put_position(PositionRow(1.8e9 + k / rate_hz, 1, float(xy[k, 0]),
                                       float(xy[k, 1]), float(sigma[k]), 1 / rate_hz))
    store.flush(timeout_s=120)
    return time.perf_counter() - start


def _writer(path: Path, n: int) -> Figures:
    store = HistoryStore(path, queue_rows=n + 10)
    store.start()
    cpu0 = time.thread_time()  # this thread's queueing, to subtract from the wall time
    wall = _fill(store, n, 60.0)
    queued_cpu = time.thread_time() - cpu0
    store.close()
    us_per_row = max(0.0, wall - queued_cpu) / n * 1e6
    return {"rows": n, "writer_us_per_row": round(us_per_row, 2),
            "core_share_at_60hz_pct": round(us_per_row * 60 / 1e4, 3)}


def _growth(path: Path, n: int) -> Figures:
    store = HistoryStore(path, queue_rows=n + 10)
    store.start()
    _fill(store, n, DEFAULT_RATE_HZ)
    events = 400  # a busy day: 100 visits to zones, four events each
    for k in range(events):
        store.put_event(EventRow(1.8e9 + k * 200, f"zone-{k % 5}", "entered", 1, "inside",
                                 "track 1 entered: 100% of its 1σ disc (σ 6 mm) inside"))
    store.flush(timeout_s=60)
    store.close()
    with sqlite3.connect(path) as conn:
        page = conn.execute("PRAGMA page_size").fetchone()[0]
        used = page * (conn.execute("PRAGMA page_count").fetchone()[0]
                       - conn.execute("PRAGMA freelist_count").fetchone()[0])
    per_row = used / (n + events)
    rows_per_day = DEFAULT_RATE_HZ * DAY_S
    mb_per_day = (rows_per_day + events) * per_row / 1e6
    return {"bytes_per_row": round(per_row, 1), "rate_hz": DEFAULT_RATE_HZ,
            "mb_per_day_always_present": round(mb_per_day, 2),
            "days_to_200_mb_always_present": round(200 * 1.048576 / mb_per_day, 1)}
