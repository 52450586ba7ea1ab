"""History queries on a database filled by hand: paging, heatmap, occupancy, CSV."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.history.queries import HistoryReader
from app.history.store import EventRow, HistoryStore, PositionRow, ZoneRow

T0 = 1_800_000_000.0  # 2027-01-15 08:00:00 UTC, a whole hour (1 800 000 000 / 3600 = 500 000)


def write(path: Path, positions: list[PositionRow] = (), events: list[EventRow] = (),
          zones: list[ZoneRow] = ()) -> None:  # type: ignore[assignment]
    store = HistoryStore(path, clock=lambda: T0 + 10 * 3600, queue_rows=100_000)
    store.start()
    for p in positions:
        store.put_position(p)
    for e in events:
        store.put_event(e)
    if zones:
        store.put_zones(zones)
    assert store.flush()
    store.close()


@pytest.fixture
def db(tmp_path: Path) -> Iterator[Path]:
    yield tmp_path / "h.sqlite3"


def test_paging_returns_every_row_once_in_order(db: Path) -> None:
    # 25 positions 0.2 s apart and 7 events, pages of 10: follow next_since to the end
    positions = [PositionRow(T0 + k * 0.2, 1, k, 0, 3, 0.2) for k in range(25)]
    events = [EventRow(T0 + k * 0.7, "z", "entered" if k % 2 == 0 else "left", 1, "inside",
                       f"e{k}") for k in range(7)]
    write(db, positions, events)
    reader = HistoryReader(db)
    since, seen_pos, seen_ev, pages = T0, [], [], 0
    while since is not None:
        page = reader.page(since, T0 + 100, 10)
        assert len(page.positions) <= 10 and len(page.events) <= 10
        seen_pos += [p["x_mm"] for p in page.positions]
        seen_ev += [e["reason"] for e in page.events]
        since = page.next_since
        pages += 1
    assert seen_pos == list(range(25)) and seen_ev == [f"e{k}" for k in range(7)]
    assert pages == 3


def test_more_rows_at_one_instant_than_a_page_still_come_through(db: Path) -> None:
    write(db, [PositionRow(T0, track, 0, 0, None, 0.2) for track in range(1, 4)])
    page = HistoryReader(db).page(T0, T0 + 10, 2)
    assert [p["track"] for p in page.positions] == [1, 2, 3] and page.next_since == T0 + 0.001


def test_heatmap_adds_up_the_time_per_cell(db: Path) -> None:
    # 10 samples of 0.2 s at (150, 250) -> 2 s in cell (100, 200); 5 at (-20, 30) -> 1 s in
    # cell (-100, 0) (floor, not truncation, for negative x); one sample before `since`
    samples = [PositionRow(T0 + 1 + k * 0.2, 1, 150, 250, 4, 0.2) for k in range(10)]
    samples += [PositionRow(T0 + 5 + k * 0.2, 1, -20, 30, 4, 0.2) for k in range(5)]
    samples.append(PositionRow(T0 - 1, 1, 150, 250, 4, 0.2))
    write(db, samples)
    cells = HistoryReader(db).heatmap(T0, T0 + 60, 100)
    assert [(c.x_mm, c.y_mm, c.seconds) for c in cells] == [(-100, 0, 1.0), (100, 200, 2.0)]
    coarse = HistoryReader(db).heatmap(T0, T0 + 60, 500)
    assert [(c.x_mm, c.y_mm, c.seconds) for c in coarse] == [(-500, 0, 1.0), (0, 0, 2.0)]


def ev(t: float, zone: str, kind: str) -> EventRow:
    return EventRow(t, zone, kind, 1, "inside", kind)


def test_occupancy_per_zone_and_hour(db: Path) -> None:
    # desk: occupied 08:15-08:45 and 09:30-10:10; sofa: occupied since before the range
    # (07:50) and cleared at 08:06; ask for 08:00-10:00 (two whole hours)
    write(db, events=[ev(T0 - 600, "sofa", "occupied"), ev(T0 + 360, "sofa", "cleared"),
                      ev(T0 + 900, "desk", "occupied"), ev(T0 + 2700, "desk", "cleared"),
                      ev(T0 + 5400, "desk", "occupied"), ev(T0 + 7800, "desk", "cleared")],
          zones=[ZoneRow("sofa", "Sofa", "presence")])
    zones = HistoryReader(db).occupancy(T0, T0 + 7200, {"desk": "Desk"}, now_s=T0 + 10 * 3600)
    by_id = {z.id: z for z in zones}
    desk, sofa = by_id["desk"], by_id["sofa"]
    assert desk.name == "Desk" and sofa.name == "Sofa"  # sofa's name from the zones table
    # desk: 30 min in hour 8, 30 min in hour 9 (09:30-10:00, the rest is beyond until)
    assert desk.hours == [(int(T0), 1800.0, 3600.0), (int(T0) + 3600, 1800.0, 3600.0)]
    assert desk.occupied_s == 3600.0 and desk.span_s == 7200.0
    assert sofa.hours == [(int(T0), 360.0, 3600.0), (int(T0) + 3600, 0.0, 3600.0)]


def test_occupancy_of_a_zone_still_occupied_counts_up_to_now(db: Path) -> None:
    write(db, events=[ev(T0 + 600, "desk", "occupied")])
    (desk,) = HistoryReader(db).occupancy(T0, T0 + 3600, {"desk": "Desk"}, now_s=T0 + 1200)
    # occupied from 08:10 to now (08:20); the hour counts only its first 20 minutes
    assert desk.hours == [(int(T0), 600.0, 1200.0)]


def test_csv_export_of_positions_and_events(db: Path) -> None:
    write(db, [PositionRow(T0 + 0.25, 2, 470, 500, 12, 0.2)],
          [EventRow(T0 + 0.5, "desk", "entered", 2, "inside", "track 2 entered: 100%, said")])
    reader = HistoryReader(db)
    pos = list(csv.reader(io.StringIO("".join(reader.export_csv(T0, T0 + 1, "positions")))))
    assert pos == [["t", "utc", "track", "x_mm", "y_mm", "sigma_mm"],
                   ["1800000000.250", "2027-01-15T08:00:00.250Z", "2", "470", "500", "12"]]
    evs = list(csv.reader(io.StringIO("".join(reader.export_csv(T0, T0 + 1, "events")))))
    assert evs[1] == ["1800000000.500", "2027-01-15T08:00:00.500Z", "desk", "entered", "2",
                      "inside", "track 2 entered: 100%, said"]


def test_a_missing_database_reads_as_empty(tmp_path: Path) -> None:
    reader = HistoryReader(tmp_path / "none.sqlite3")
    assert reader.page(T0, T0 + 1, 10).positions == []
    assert reader.heatmap(T0, T0 + 1, 100) == []
    assert "".join(reader.export_csv(T0, T0 + 1, "events")).startswith("t,utc,zone")


def test_a_page_of_events_only(db: Path) -> None:
    write(db, [PositionRow(T0 + k, 1, k, 0, 3, 0.2) for k in range(5)],
          [EventRow(T0 + 2.5, "z", "entered", 1, "inside", "e")])
    page = HistoryReader(db).page(T0, T0 + 10, 2, "events")
    assert page.positions == [] and [e["reason"] for e in page.events] == ["e"]
    assert page.next_since is None  # positions left out do not cut the page
