"""Downsampling positions to ``rate_hz``: on a grid, late frames neither bunch nor drift."""

from __future__ import annotations

import itertools
from pathlib import Path

from app.history.recorder import HistoryRecorder
from app.history.store import HistoryStore, PositionRow
from app.zones.runtime import ZoneUpdate
from tracking.zones import Observation

T0 = 1_800_000_000.0


def recorded(tmp_path: Path, times: list[float], rate_hz: float = 5.0,
             tracks: tuple[int, ...] = (1,)) -> list[PositionRow]:
    store = HistoryStore(tmp_path / "h.sqlite3")  # not started: the queue holds the rows
    recorder = HistoryRecorder(store, rate_hz)
    for t in times:
        recorder(ZoneUpdate(T0 + t, (), (), (), tuple(Observation(k, 10.0 * k, 0.0, 5.0)
                                                      for k in tracks)))
    return [store._queue.get_nowait() for _ in range(store._queue.qsize())]


def test_15_hz_frames_are_kept_every_third_at_5_hz(tmp_path: Path) -> None:
    rows = recorded(tmp_path, [k / 15 for k in range(30)])  # 2 s of frames
    assert [round(r.t_s - T0, 3) for r in rows] == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4,
                                                    1.6, 1.8]
    assert all(r.dt_s == 0.2 for r in rows)


def test_late_frames_keep_the_average_rate_without_bunching(tmp_path: Path) -> None:
    # frames every 1/15 s, but the ones due at 0.2 and 0.4 s arrive 50 ms late: samples
    # stay on the 0.2 s grid afterwards and are never closer than half a period (0.1 s)
    times = [k / 15 for k in range(45)]
    times[3] += 0.05
    times[6] += 0.05
    rows = recorded(tmp_path, sorted(times))
    t = [round(r.t_s - T0, 3) for r in rows]
    gaps = [b - a for a, b in itertools.pairwise(t)]
    assert min(gaps) >= 0.1 - 1e-9
    assert len(rows) == 15  # 3 s at 5 Hz


def test_each_track_has_its_own_grid_and_a_gap_restarts_it(tmp_path: Path) -> None:
    rows = recorded(tmp_path, [0.0, 0.1, 0.2, 5.0, 5.1, 5.2], tracks=(1, 2))
    assert [(round(r.t_s - T0, 1), r.track) for r in rows] == [
        (0.0, 1), (0.0, 2), (0.2, 1), (0.2, 2), (5.0, 1), (5.0, 2), (5.2, 1), (5.2, 2)]
